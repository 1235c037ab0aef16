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
    device_id: DbId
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
                    "must not exceed the device's rated torque")


class JobUpdate(JobCreate):
    """PUT replaces the job's fields."""


class JobPublic(PublicModel):
    id: int
    name: str
    description: str
    profile_id: int
    device_id: int
    strategy: str
    sequence: list[dict[str, Any]]
    sequence_duration_s: float
    criteria: dict[str, Any]
    criteria_text: list[str]
    controller_overrides: dict[str, Any]
    safety_factor: float
    revision: int
    retired: bool
    created_at: UtcDatetime
    updated_at: UtcDatetime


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


class SequencePreview(PublicModel):
    duration_s: float
    n_segments: int
    segments: list[SegmentOut] = Field(description="at most the first 2000 segments")


class JobChecks(PublicModel):
    """The checks a run of the job passes when it is queued on ``rig``."""

    rig: str
    reach: dict[str, Any] = Field(description="`{ok, reasons, pressure_needed_bar, "
                                  "pressure_limit_bar}`: the rig reaches the profile within "
                                  "its pressure limit (needed null: no pressure reaches it)")
    sizing: dict[str, Any]
    stability: dict[str, Any]
    calibration: dict[str, Any]
    refused: list[str] = Field(description="what would refuse the run: `reach` (always), "
                               "`sizing` and `stability` (unless overridden)")
