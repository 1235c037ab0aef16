"""Device-model and device (unit) schemas."""

from __future__ import annotations

from pydantic import Field, field_validator, model_validator

from valverig.physics.parameters import PositionerParameters

from .common import DbId, PublicModel, StrictModel, UtcDatetime
from .runs import UnitRuns
from .serials import SERIAL_DESCRIPTION, check_serial


def _check_torques(rated: float | None, maximum: float | None) -> None:
    if rated is not None and maximum is not None and maximum < rated:
        raise ValueError(f"max_allowable_torque_nm ({maximum:g}) must not be below "
                         f"rated_torque_nm ({rated:g})")


class DeviceModelCreate(StrictModel):
    """A device model: the type data every unit of it shares."""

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

    @model_validator(mode="after")
    def _torques(self) -> DeviceModelCreate:
        _check_torques(self.rated_torque_nm, self.max_allowable_torque_nm)
        return self


class DeviceModelUpdate(DeviceModelCreate):
    """PUT replaces the model's fields (its units read them; archived runs keep theirs)."""


class DeviceModelPublic(PublicModel):
    id: int
    model: str
    manufacturer: str
    actuator_type: str
    description: str
    rated_torque_nm: float
    max_allowable_torque_nm: float
    supply_pressure_bar: float
    simulation: dict | None
    units: int = Field(description="units of the model that are not retired")
    revision: int
    retired: bool
    created_at: UtcDatetime
    updated_at: UtcDatetime


class DeviceCreate(StrictModel):
    """A unit: a serial of a device model. Give ``device_model_id``; or, as clients written
    before device models do, the type fields instead (no ``device_model_id``): the unit is
    then of the model (not retired) that has exactly those fields, or of a new one."""

    serial: str = Field(min_length=1, max_length=100, description=SERIAL_DESCRIPTION)
    device_model_id: DbId | None = Field(None, description="the model this unit is of")
    model: str | None = Field(None, min_length=1, max_length=200,
                              description="type field (without device_model_id)")
    manufacturer: str | None = Field(None, min_length=1, max_length=200,
                                     description="type field (without device_model_id)")
    actuator_type: str | None = Field(None, min_length=1, max_length=64,
                                      description="type field (without device_model_id)")
    description: str | None = Field(None, max_length=2000,
                                    description="type field (without device_model_id)")
    rated_torque_nm: float | None = Field(None, gt=0.0, le=1e6,
                                          description="type field (without device_model_id)")
    max_allowable_torque_nm: float | None = Field(
        None, gt=0.0, le=1e6, description="type field (without device_model_id)")
    supply_pressure_bar: float | None = Field(
        None, gt=0.0, le=1000.0, description="type field (without device_model_id)")
    simulation: PositionerParameters | None = Field(
        None, description="type field (without device_model_id): positioner model "
        "parameters for simulated rigs")

    _serial = field_validator("serial")(check_serial)

    @model_validator(mode="after")
    def _torques(self) -> DeviceCreate:
        _check_torques(self.rated_torque_nm, self.max_allowable_torque_nm)
        return self


class DeviceUpdate(DeviceCreate):
    """PUT replaces the unit's serial and model (type fields instead of ``device_model_id``:
    the unit keeps its model when it has exactly them, else moves to the model that has them,
    or a new one; no model is changed by it)."""


class DevicePublic(PublicModel):
    """A unit, with its model's type fields read through (as devices had them)."""

    id: int
    serial: str
    device_model_id: int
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
