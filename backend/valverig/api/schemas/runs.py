"""Run schemas: queueing and the archive."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from .common import PublicModel, StrictModel, UtcDatetime

RunStatus = Literal["queued", "running", "finished", "aborted", "cancelled"]
Verdict = Literal["pass", "marginal", "fail"]


class RunCreate(StrictModel):
    rig: str | None = Field(None, description="rig name; default: the only registered rig")


class CriterionResultOut(PublicModel):
    name: str
    limit: Any
    value: float | None
    outcome: Verdict
    description: str | None = None


class RunSummary(PublicModel):
    id: int
    job_id: int
    profile_id: int
    device_id: int
    rig: str
    status: RunStatus
    verdict: Verdict | None
    strategy: str
    cancel_requested: bool
    queued_at: UtcDatetime
    started_at: UtcDatetime | None
    finished_at: UtcDatetime | None
    operator: str | None
    software_version: str
    expected_duration_s: float
    metrics: dict[str, Any] | None
    criteria_results: list[CriterionResultOut] | None
    abort_reason: str | None
    loop_timing: dict[str, Any] | None


class RunPublic(RunSummary):
    snapshot: dict[str, Any]
