"""Rig schemas."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from valverig.physics.parameters import RigParameters

from .common import PublicModel, StrictModel, UtcDatetime

RIG_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"


class RigPut(StrictModel):
    """Creates the rig, or updates the fields given; an omitted field keeps its value
    (on creation: the defaults, RigParameters from the paper)."""

    description: str | None = Field(None, max_length=2000)
    simulated: bool | None = None
    parameters: RigParameters | None = None
    status: Literal["offline", "maintenance"] | None = Field(
        None, description="what an admin may set; idle/running/fault are kept by the worker"
    )


class RigPublic(PublicModel):
    id: int
    name: str
    description: str
    simulated: bool
    status: str
    current_run_id: int | None
    last_heartbeat_at: UtcDatetime | None
    parameters: dict[str, Any]
    pressure_limit_bar: float
    revision: int
    created_at: UtcDatetime
    updated_at: UtcDatetime
