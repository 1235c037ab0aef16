"""Device models: the type data that every unit of a model shares (actuator and positioner,
rated and maximum allowable torque, supply pressure, simulation parameters).

A device (:mod:`valverig.db.devices`) is one unit, a serial of a model; a job targets a model.
Models are edited in place (``revision``, If-Match) and retired, never deleted; a run keeps
what its model said in its snapshot.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from valverig.errors import Issue
from valverig.physics.parameters import PositionerParameters

from .common import check_revision, set_retired_row
from .errors import InvalidError, NotFoundError
from .models import Device, DeviceModel, utcnow

# the type fields but the simulation parameters, which are given as PositionerParameters
FIELDS = ("model", "manufacturer", "actuator_type", "description", "rated_torque_nm",
          "max_allowable_torque_nm", "supply_pressure_bar")


def _simulation(simulation: PositionerParameters | dict[str, Any] | None
                ) -> dict[str, Any] | None:
    if simulation is None:
        return None
    if isinstance(simulation, PositionerParameters):
        return simulation.model_dump(mode="json")
    return dict(simulation)


def create(session: Session, *, model: str, manufacturer: str, actuator_type: str,
           rated_torque_nm: float, max_allowable_torque_nm: float, supply_pressure_bar: float,
           description: str = "",
           simulation: PositionerParameters | dict[str, Any] | None = None) -> DeviceModel:
    row = DeviceModel(model=model, manufacturer=manufacturer, actuator_type=actuator_type,
                      description=description, rated_torque_nm=rated_torque_nm,
                      max_allowable_torque_nm=max_allowable_torque_nm,
                      supply_pressure_bar=supply_pressure_bar,
                      simulation=_simulation(simulation), revision=1)
    session.add(row)
    session.flush()
    return row


def find_or_create(session: Session, *, simulation: PositionerParameters | None = None,
                   **fields: Any) -> tuple[DeviceModel, bool]:
    """The model (not retired) with exactly these type fields, else a new one; and whether it
    was created. For clients that still create a device with its type fields."""
    sim = _simulation(simulation)
    candidates = session.scalars(
        select(DeviceModel).where(DeviceModel.retired.is_(False),
                                  *(getattr(DeviceModel, k) == fields[k] for k in FIELDS))
        .order_by(DeviceModel.id))
    for row in candidates:
        if row.simulation == sim:  # JSON is compared here, not in SQL (PostgreSQL's json)
            return row, False
    return create(session, simulation=simulation, **fields), True


def replace(session: Session, model_id: int, *, if_match: int | None = None,
            simulation: PositionerParameters | None, **fields: Any) -> DeviceModel:
    row = get(session, model_id)
    check_revision(f"device model {model_id}", row.revision, if_match)
    for k in FIELDS:
        setattr(row, k, fields[k])
    row.simulation = _simulation(simulation)
    row.revision += 1
    row.updated_at = utcnow()
    session.flush()
    return row


def get(session: Session, model_id: int) -> DeviceModel:
    row = session.get(DeviceModel, model_id)
    if row is None:
        raise NotFoundError([Issue(("device_model_id",),
                                   f"device model {model_id} does not exist")], where="path")
    return row


def referenced(session: Session, model_id: int, field: str = "device_model_id") -> DeviceModel:
    """The model a request names in ``field``: 422 when it does not exist or is retired."""
    row = session.get(DeviceModel, model_id)
    if row is None:
        raise InvalidError([Issue((field,), f"device model {model_id} does not exist")])
    if row.retired:
        raise InvalidError([Issue((field,), f"device model {model_id} is retired")])
    return row


def list_(session: Session, *, include_retired: bool = False, limit: int = 50,
          offset: int = 0) -> tuple[list[DeviceModel], int]:
    stmt = select(DeviceModel)
    if not include_retired:
        stmt = stmt.where(DeviceModel.retired.is_(False))
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = session.scalars(stmt.order_by(DeviceModel.id).limit(limit).offset(offset))
    return list(rows), total


def unit_counts(session: Session, model_ids: list[int]) -> dict[int, int]:
    """How many units (not retired) each model has."""
    if not model_ids:
        return {}
    return dict(session.execute(
        select(Device.device_model_id, func.count()).where(
            Device.device_model_id.in_(model_ids), Device.retired.is_(False))
        .group_by(Device.device_model_id)).all())


def set_retired(session: Session, model_id: int, retired: bool) -> DeviceModel:
    return set_retired_row(session, get(session, model_id), retired)
