"""Test-job schemas; the sequence uses the physics package's vocabulary."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field

from valverig.criteria import Criteria
from valverig.physics.parameters import Strategy
from valverig.physics.sequence import Step, default_sequence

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
    revision: int
    retired: bool
    created_at: UtcDatetime
    updated_at: UtcDatetime
