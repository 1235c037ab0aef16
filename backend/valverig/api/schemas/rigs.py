"""Rig schemas."""

from __future__ import annotations

import math
from datetime import date
from typing import Any, Literal

from pydantic import Field, field_validator

from valverig.physics.parameters import RigParameters
from valverig.physics.profiles import MIN_RUN_DEG, dead_centre_deg
from valverig.validity import ValidityLimits

from .common import PublicModel, StrictModel, UtcDatetime

RIG_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"


class RigPut(StrictModel):
    """Creates the rig, or updates the fields given; an omitted field keeps its value
    (on creation: the defaults, RigParameters from the paper)."""

    description: str | None = Field(None, max_length=2000)
    simulated: bool | None = None
    parameters: RigParameters | None = None
    validity_limits: ValidityLimits | None = Field(
        None, description="the limits its runs' validity is judged by (a partial object: "
        "the rest are the defaults); copied into each run's snapshot when it is queued")
    status: Literal["offline", "maintenance"] | None = Field(
        None, description="what an admin may set; idle/running/fault are kept by the worker"
    )

    @field_validator("parameters")
    @classmethod
    def _drivable(cls, p: RigParameters | None) -> RigParameters | None:
        # a geometry whose transmission ratio τ (eq. (1b)) vanishes inside even the shortest
        # run could drive no profile at all; one whose dead centre lies beyond it is kept,
        # and queueing refuses (rig_cannot_reach) the profiles whose run reaches it
        if p is None or dead_centre_deg(p, MIN_RUN_DEG) is None:
            return p
        half = 0.5 * MIN_RUN_DEG
        bound = (f"; |pivot_y_m| must stay below pivot_x_m / tan({half:g} deg) = "
                 f"{p.pivot_x_m / math.tan(math.radians(half)):.3g} m" if p.pivot_x_m > 0 else "")
        raise ValueError(
            f"pivot_y_m {p.pivot_y_m:g} with pivot_x_m {p.pivot_x_m:g}: the transmission ratio "
            f"τ vanishes (a dead centre, where the cylinder cannot drive the valve) within "
            f"±{half:g} deg of mid-run, inside even the shortest run ({MIN_RUN_DEG:g} deg) a "
            f"profile may have{bound}")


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


class IoStatus(PublicModel):
    """The rig's latest status frame as its worker received it (``RigStatus`` of rig.dbc):
    the hardware interlocks and the I/O node's own state."""

    estop: bool
    guard_door_open: bool
    relief_active: bool
    watchdog_tripped: bool
    sensor_fault: bool
    over_pressure_fault: bool
    armed: bool
    mode: Literal["run", "safe", "depressurise"]
    protocol_fault: bool = False
    at: UtcDatetime = Field(description="when the worker received it")


class RigPublic(PublicModel):
    id: int
    name: str
    description: str
    simulated: bool
    status: str
    current_run_id: int | None
    last_heartbeat_at: UtcDatetime | None
    io_status: IoStatus | None = Field(
        None, description="the rig's interlocks and I/O state from its latest status frame "
        "(null: no worker reports one)")
    parameters: dict[str, Any]
    validity_limits: ValidityLimits = Field(description="the limits in force (defaults "
                                            "where none were set)")
    pressure_limit_bar: float
    calibration: CalibrationState
    revision: int
    created_at: UtcDatetime
    updated_at: UtcDatetime
