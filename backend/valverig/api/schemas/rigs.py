"""Rig schemas."""

from __future__ import annotations

from datetime import date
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


Sensor = Literal["torque_transducer", "angle_encoder", "pressure_transducer_cap",
                 "pressure_transducer_annulus", "pressure_transducer_source"]


class CalibrationCreate(StrictModel):
    """One calibration certificate of one sensor of the rig."""

    sensor: Sensor
    certificate_id: str = Field(min_length=1, max_length=200)
    calibrated_on: date = Field(description="date of the calibration (ISO 8601)")
    due_on: date = Field(description="date the next calibration is due (ISO 8601)")
    notes: str = Field("", max_length=2000)


class CalibrationPublic(PublicModel):
    id: int
    sensor: str
    certificate_id: str
    calibrated_on: date
    due_on: date
    notes: str
    created_by: str | None
    status: Literal["valid", "due_soon", "expired"]


class CalibrationState(PublicModel):
    state: Literal["valid", "expired", "incomplete", "none"]
    on: date
    sensors: list[CalibrationPublic]
    expired_sensors: list[str]
    missing_sensors: list[str]
    expired: bool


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
    calibration: CalibrationState
    revision: int
    created_at: UtcDatetime
    updated_at: UtcDatetime
