"""Run schemas: queueing and the archive."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, Field, model_validator

from .common import PublicModel, StrictModel, UtcDatetime
from .serials import SERIAL_DESCRIPTION, check_serial

RunStatus = Literal["queued", "running", "waiting_for_operator", "finished", "aborted",
                    "cancelled"]
Verdict = Literal["pass", "marginal", "fail"]


Serial = Annotated[str, Field(min_length=1, max_length=100), AfterValidator(check_serial)]
MAX_LOT_SIZE = 1000


class _Overrides(StrictModel):
    """Queueing options shared by a run and a lot."""

    rig: str | None = Field(None, description="rig name; default: the only registered rig")
    override_sizing: bool = Field(
        False, description="queue although the sizing check finds the device undersized "
                           "(audited; needs override_reason)")
    override_stability: bool = Field(
        False, description="queue although the stability check predicts the job unstable "
                           "(audited; needs override_reason)")
    override_reason: str | None = Field(None, min_length=3, max_length=500,
                                        description="why the check is overridden")

    @model_validator(mode="after")
    def _reason(self) -> _Overrides:
        if (self.override_sizing or self.override_stability) and not self.override_reason:
            raise ValueError("override_reason is required with override_sizing or "
                             "override_stability")
        return self


class PromptConfirm(StrictModel):
    step: int | None = Field(
        None, ge=0, le=1000, description="the top-level step index of the prompt confirmed "
        "(`prompt.step` of the run): 409 when the run waits at another prompt, so a second "
        "click never confirms the next prompt unread")


class PromptOut(PublicModel):
    """The operator prompt a run waits at (status ``waiting_for_operator``)."""

    message: str
    step: int = Field(description="top-level index of the prompt step in the sequence")
    since: UtcDatetime = Field(description="when the run began to wait")
    timeout_s: float = Field(description="the run is aborted when no confirmation came "
                             "within this time after `since`")


class RunCreate(_Overrides):
    serial: Serial | None = Field(
        None, description="the unit under test: found among the units of the job's device "
        "model (" + SERIAL_DESCRIPTION + "), or registered on the fly (unless the lab "
        "forbids it); may be left out only when the job pins a unit")


class LotCreate(_Overrides):
    serials: list[Serial] = Field(
        min_length=1, max_length=MAX_LOT_SIZE,
        description="one run per serial, queued in this order; no serial twice (compared "
        "as for a run)")
    name: str | None = Field(None, min_length=1, max_length=200,
                             description="default: the job's name and the lot's size")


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
    device_id: int = Field(description="the unit tested")
    serial: str = Field(description="the unit's serial")
    device_model_id: int = Field(description="the unit's device model")
    lot_id: int | None = Field(description="the lot the run was queued in (null: none)")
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
    validity: Literal["valid", "degraded", "invalid"] | None = Field(
        None, description="how valid the measurement behind the verdict is (null: not "
        "judged: recorded before validity was, or the run never started)")
    validity_reasons: list[str] | None = Field(
        None, description="why the run is degraded or invalid, worst first")
    verdict_label: str | None = Field(
        None, description="the verdict as it is shown and reported: `PASS`, or `PASS — "
        "degraded: <reasons>` (never a bare PASS for a run that is not valid)")
    prompt: PromptOut | None = Field(
        None, description="the operator prompt the run waits at (status "
                          "`waiting_for_operator`; `POST /runs/{id}/confirm` answers it); null "
                          "otherwise")
    golden: bool = Field(False, description="the golden run of its job now: later runs of "
                         "the job report signature_deviation_pct against it")


class RunPublic(RunSummary):
    snapshot: dict[str, Any]
    calibration_state: str | None = Field(
        None, description="the rig's sensor calibration state when the run was queued: "
                          "valid | expired | incomplete | none (null: queued before issue 7)")
    calibration_expired: bool = Field(
        False, description="the run was made on an expired sensor calibration")
    checks_overridden: list[str] = Field(
        default_factory=list, description="checks (sizing, stability) overridden at queueing")


class UnitRun(PublicModel):
    """A run in a unit's history (`GET /devices/{id}`): its outcome and scalar metrics."""

    id: int
    job_id: int
    profile_id: int
    rig: str
    status: RunStatus
    verdict: Verdict | None
    queued_at: UtcDatetime
    started_at: UtcDatetime | None
    finished_at: UtcDatetime | None
    operator: str | None
    golden: bool = Field(description="the golden run of its job now")
    metrics: dict[str, float | None] = Field(
        description="the run's scalar metrics that criteria can limit (e.g. "
        "torque_rms_error_pct, signature_deviation_pct); null: not measured")


class UnitRuns(PublicModel):
    """A unit's runs, newest first: at most `limit` of `total`."""

    items: list[UnitRun]
    total: int
    limit: int


class LotCounts(PublicModel):
    pass_: int = Field(alias="pass", serialization_alias="pass")
    marginal: int
    fail: int
    no_verdict: int = Field(description="ended without a verdict (aborted, cancelled, or no "
                            "criteria)")
    pending: int = Field(description="not ended yet (queued, running)")


class LotSummary(PublicModel):
    id: int
    name: str
    job_id: int
    rig: str
    size: int
    created_by: str | None
    created_at: UtcDatetime
    counts: LotCounts
    yield_pct: float | None = Field(description="passed runs in percent of the runs with a "
                                    "verdict (null: none yet)")


class LotPublic(LotSummary):
    runs: list[RunSummary] = Field(description="the lot's runs, in the order of its serials")
