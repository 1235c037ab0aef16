"""Devices under test."""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from valverig.physics.errors import Issue
from valverig.physics.parameters import PositionerParameters

from .common import check_revision
from .errors import ConflictError, NotFoundError
from .models import Device, utcnow

FIELDS = ("serial", "model", "manufacturer", "actuator_type", "description", "rated_torque_nm",
          "max_allowable_torque_nm", "supply_pressure_bar")


def _duplicate(serial: str) -> ConflictError:
    return ConflictError([Issue(("serial",), f"a device with serial {serial!r} exists")],
                         type="duplicate")


def _flush(session: Session, row: Device) -> None:
    try:
        with session.begin_nested():
            session.flush()
    except IntegrityError as err:
        raise _duplicate(row.serial) from err


def _serial_taken(session: Session, serial: str, but: int | None = None) -> bool:
    stmt = select(Device.id).where(Device.serial == serial)
    if but is not None:
        stmt = stmt.where(Device.id != but)
    return session.scalar(stmt) is not None


def create(session: Session, *, serial: str, model: str, manufacturer: str, actuator_type: str,
           rated_torque_nm: float, max_allowable_torque_nm: float, supply_pressure_bar: float,
           description: str = "", simulation: PositionerParameters | None = None) -> Device:
    if _serial_taken(session, serial):
        raise _duplicate(serial)
    row = Device(serial=serial, model=model, manufacturer=manufacturer,
                 actuator_type=actuator_type, description=description,
                 rated_torque_nm=rated_torque_nm, max_allowable_torque_nm=max_allowable_torque_nm,
                 supply_pressure_bar=supply_pressure_bar,
                 simulation=None if simulation is None else simulation.model_dump(mode="json"))
    session.add(row)
    _flush(session, row)
    return row


def replace(session: Session, device_id: int, *, if_match: int | None = None,
            simulation: PositionerParameters | None, **fields: Any) -> Device:
    row = get(session, device_id)
    check_revision(f"device {device_id}", row.revision, if_match)
    if _serial_taken(session, fields["serial"], but=device_id):
        raise _duplicate(fields["serial"])
    for k in FIELDS:
        setattr(row, k, fields[k])
    row.simulation = None if simulation is None else simulation.model_dump(mode="json")
    row.revision += 1
    row.updated_at = utcnow()
    _flush(session, row)
    return row


def get(session: Session, device_id: int) -> Device:
    row = session.get(Device, device_id)
    if row is None:
        raise NotFoundError([Issue(("device_id",), f"device {device_id} does not exist")],
                            where="path")
    return row


def list_(session: Session, *, include_retired: bool = False, limit: int = 50,
          offset: int = 0) -> tuple[list[Device], int]:
    stmt = select(Device)
    if not include_retired:
        stmt = stmt.where(Device.retired.is_(False))
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    return list(session.scalars(stmt.order_by(Device.id).limit(limit).offset(offset))), total


def set_retired(session: Session, device_id: int, retired: bool) -> Device:
    row = get(session, device_id)
    row.retired = retired
    row.updated_at = utcnow()
    session.flush()
    return row
