"""Statistics schemas: ``GET /stats/runs``."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .common import PublicModel, UtcDatetime


class StatusCounts(PublicModel):
    queued: int
    running: int
    waiting_for_operator: int = Field(description="stopped at an operator prompt")
    finished: int
    aborted: int
    cancelled: int


class VerdictCounts(PublicModel):
    pass_: int = Field(alias="pass", serialization_alias="pass")
    marginal: int
    fail: int


class RunStatsItem(PublicModel):
    group: str | None = Field(description="the group's label: device model, profile name, job "
                              "name, rig name, operator or serial; null without group_by (and "
                              "for runs without an operator)")
    group_id: int | None = Field(description="the job's, rig's or device's id (group_by job, "
                                 "rig, serial); null otherwise")
    bucket_start: UtcDatetime = Field(description="the bucket's start: local midnight of tz "
                                      "(weeks from Monday, months from the 1st); without "
                                      "bucket, since")
    bucket_end: UtcDatetime = Field(description="the next bucket's start; without bucket, "
                                    "until")
    runs: int = Field(description="every run of the group queued in the bucket (and in "
                      "[since, until)), whatever its status")
    by_status: StatusCounts
    by_verdict: VerdictCounts = Field(description="finished runs with criteria, by verdict")
    unjudged: int = Field(description="finished runs without a verdict (no criteria)")
    pass_rate: float | None = Field(description="pass / (pass + marginal + fail): a fraction "
                                    "0-1 of the judged runs (aborted and cancelled runs are "
                                    "not judged); null when none was judged")
    rms_error_n: int = Field(description="finished runs with a torque RMS error")
    rms_error_mean_pct: float | None = Field(description="mean torque-tracking RMS error of "
                                             "the finished runs [% of max torque]")
    rms_error_p95_pct: float | None = Field(description="its 95th percentile (linear "
                                            "interpolation between the nearest ranks) [%]")
    rms_error_max_pct: float | None = Field(description="its maximum [%]")


class RunStatsPublic(PublicModel):
    group_by: Literal["device_model", "profile", "job", "rig", "operator", "serial"] | None
    bucket: Literal["day", "week", "month"] | None
    tz: str = Field(description="the IANA time zone of the bucket boundaries")
    since: UtcDatetime = Field(description="start of the period (given, or the first run)")
    until: UtcDatetime = Field(description="end of the period, exclusive (given, or now)")
    items: list[RunStatsItem] = Field(description="one per group and bucket that has runs, "
                                      "by group label, then time")
