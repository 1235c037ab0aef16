"""Test-job schemas; the sequence uses the physics package's vocabulary."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from valverig.criteria import Criteria
from valverig.physics.parameters import Strategy
from valverig.physics.sequence import Step, default_sequence
from valverig.physics.sizing import DEFAULT_SAFETY_FACTOR

from .common import DbId, PublicModel, StrictModel, UtcDatetime

Number = Annotated[float, Field(allow_inf_nan=False)]


class JobCreate(StrictModel):
    name: str = Field(min_length=1, max_length=200)
    description: str = Field("", max_length=2000)
    profile_id: DbId = Field(description="a profile version")
    device_model_id: DbId | None = Field(
        None, description="the device model the job tests (GET /device-models); may be left "
        "out when device_id is given: the job then tests that unit's model")
    device_id: DbId | None = Field(
        None, description="optional: a unit of the model that the job pins, the unit a run "
        "tests when it is queued without a serial")
    strategy: Strategy
    sequence: list[Step] = Field(default_factory=default_sequence, min_length=1,
                                 max_length=1000)
    criteria: Criteria = Field(default_factory=Criteria)
    controller_overrides: dict[str, Number] = Field(
        default_factory=dict, description="partial ControllerSettings; the rest are defaults"
    )
    safety_factor: float = Field(
        DEFAULT_SAFETY_FACTOR, ge=1.0, le=5.0, allow_inf_nan=False,
        description="sizing check: each of the profile's six torque points times this factor "
                    "must not exceed the device model's rated torque")


class JobUpdate(JobCreate):
    """PUT replaces the job's fields."""


class SequenceSummary(PublicModel):
    """The size of a job's sequence, computed once when the job was stored."""

    steps: int = Field(description="steps as written, top level (a `cycles` step counts once)")
    segments: int | None = Field(description="primitive segments of its expansion for the "
                                 "job's profile (null: see `duration_s`)")
    duration_s: float | None = Field(description="duration of the expansion (null: a job "
                                     "stored before limits its sequence does not meet; it "
                                     "cannot be queued until its sequence is replaced)")


class JobListItem(PublicModel):
    """A job in `GET /jobs`: everything but the sequence's steps, which can be megabytes;
    `sequence_summary` says how big it is (`GET /jobs/{id}` has the steps)."""

    id: int
    name: str
    description: str
    profile_id: int
    device_model_id: int
    device_id: int | None = Field(description="the unit the job pins (null: none; a run is "
                                  "then queued with a serial)")
    strategy: str
    sequence_duration_s: float | None = Field(description="= sequence_summary.duration_s")
    sequence_summary: SequenceSummary
    criteria: dict[str, Any]
    criteria_text: list[str]
    controller_overrides: dict[str, Any]
    safety_factor: float
    revision: int
    retired: bool
    created_at: UtcDatetime
    updated_at: UtcDatetime
    golden_run_id: int | None = Field(
        None, description="the job's golden run (`POST /runs/{id}/golden`): runs queued "
        "while it is set report `signature_deviation_pct` against it; null: none")


class JobPublic(JobListItem):
    """One job, with its sequence as written."""

    sequence: list[dict[str, Any]]


class SequencePreviewRequest(StrictModel):
    profile_id: DbId = Field(description="the profile whose run the targets refer to")
    sequence: list[Step] = Field(min_length=1, max_length=1000)


class SegmentOut(PublicModel):
    kind: Literal["hold", "ramp", "step"]
    t0_s: float
    t1_s: float
    from_deg: float
    to_deg: float
    role: Literal["plain", "step", "loop"]


class PromptPointOut(PublicModel):
    t_s: float = Field(description="the sequence time the run waits at (a prompt takes none)")
    step: int = Field(description="top-level index of the prompt step")
    message: str
    timeout_s: float


class SequencePreview(PublicModel):
    duration_s: float
    n_segments: int
    segments: list[SegmentOut] = Field(description="at most the first 2000 segments")
    prompts: list[PromptPointOut] = Field(
        default_factory=list, description="the operator prompts, in order: the run waits at "
        "each for a confirmation (zero sequence time)")


class JobChecks(PublicModel):
    """The checks a run of the job passes when it is queued on ``rig``."""

    rig: str
    reach: dict[str, Any] = Field(description="`{ok, reasons, pressure_needed_bar, "
                                  "pressure_limit_bar}`: the rig reaches the profile within "
                                  "its pressure limit (needed null: no pressure reaches it)")
    runnable: dict[str, Any] = Field(
        description="`{ok, reasons, fields}`: whether the model can run the job at all (the "
        "profile's maximum torque at least what the rig resolves and emulates, parameters the "
        "model can start with); `fields` names what to change: `profile_id.torque_nm`, "
        "`device_model_id.simulation.NAME`, `controller_overrides.NAME` or `rig.parameters.NAME`")
    sizing: dict[str, Any]
    stability: dict[str, Any]
    calibration: dict[str, Any]
    refused: list[str] = Field(description="what would refuse the run: `reach` and "
                               "`runnable` (always), `sizing` and `stability` (unless "
                               "overridden)")
