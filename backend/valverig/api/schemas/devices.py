"""Device-under-test schemas."""

from __future__ import annotations

from pydantic import Field, field_validator, model_validator

from valverig.db import devices
from valverig.physics.parameters import PositionerParameters

from .common import PublicModel, StrictModel, UtcDatetime
from .runs import UnitRuns


class DeviceCreate(StrictModel):
    serial: str = Field(
        min_length=1, max_length=100,
        description="stored as typed (trimmed); unique ignoring case and Unicode "
        "compatibility forms (\"ABC-1\", \"abc-1\" and fullwidth \"ＡＢＣ-1\" are one "
        "serial: 409 naming the device that has it); control characters and invisible "
        "format characters (U+200B, U+FEFF, ...) are refused")
    model: str = Field(min_length=1, max_length=200)
    manufacturer: str = Field(min_length=1, max_length=200)
    actuator_type: str = Field(min_length=1, max_length=64,
                               description="e.g. scotch_yoke, rack_and_pinion, electric")
    description: str = Field("", max_length=2000)
    rated_torque_nm: float = Field(gt=0.0, le=1e6)
    max_allowable_torque_nm: float = Field(gt=0.0, le=1e6)
    supply_pressure_bar: float = Field(gt=0.0, le=1000.0)
    simulation: PositionerParameters | None = Field(
        None, description="positioner model parameters for simulated rigs (defaults fill gaps)"
    )

    @field_validator("serial")
    @classmethod
    def _check_serial(cls, serial: str) -> str:
        problem = devices.serial_problem(serial)
        if problem:
            raise ValueError(problem)
        return serial

    @model_validator(mode="after")
    def _check_torques(self) -> DeviceCreate:
        if self.max_allowable_torque_nm < self.rated_torque_nm:
            raise ValueError(
                f"max_allowable_torque_nm ({self.max_allowable_torque_nm:g}) must not be below "
                f"rated_torque_nm ({self.rated_torque_nm:g})"
            )
        return self


class DeviceUpdate(DeviceCreate):
    """PUT replaces the device's fields."""


class DevicePublic(PublicModel):
    id: int
    serial: str
    model: str
    manufacturer: str
    actuator_type: str
    description: str
    rated_torque_nm: float
    max_allowable_torque_nm: float
    supply_pressure_bar: float
    simulation: dict | None
    revision: int
    retired: bool
    created_at: UtcDatetime
    updated_at: UtcDatetime


class DeviceDetail(DevicePublic):
    """One unit with its history (`GET /devices/{id}`)."""

    runs: UnitRuns = Field(description="the unit's runs, newest first (`runs_limit` of them)")
