"""Sensor calibration records of the rigs (issue 7) and the calibration state a run is
queued with.

Each record is one certificate of one sensor (``CALIBRATED_SENSORS``); records are appended,
never edited or deleted: the latest per sensor (by calibration date, then id) is in force.
A sensor is ``valid`` until its due date (inclusive), ``due_soon`` within 30 days of it,
``expired`` after it; a rig's state is ``expired`` if any sensor in force is expired,
``incomplete`` if a sensor has no record, ``none`` without any record, else ``valid``.
"""

from __future__ import annotations

from datetime import UTC, date, datetime, timedelta
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from valverig.errors import Issue

from . import rigs as rigs_svc
from .errors import InvalidError
from .models import CALIBRATED_SENSORS, Rig, RigCalibration

DUE_SOON = timedelta(days=30)


def add(session: Session, rig_name: str, *, sensor: str, certificate_id: str,
        calibrated_on: date, due_on: date, notes: str = "",
        created_by: str | None = None) -> RigCalibration:
    rig = rigs_svc.get_by_name(session, rig_name)
    if sensor not in CALIBRATED_SENSORS:
        raise InvalidError([Issue(("sensor",), "unknown sensor; choose one of "
                                  + ", ".join(CALIBRATED_SENSORS))])
    if due_on <= calibrated_on:
        raise InvalidError([Issue(("due_on",), f"due date {due_on} must be after the "
                                  f"calibration date {calibrated_on}")])
    row = RigCalibration(rig_id=rig.id, sensor=sensor, certificate_id=certificate_id,
                         calibrated_on=calibrated_on, due_on=due_on, notes=notes,
                         created_by=created_by)
    session.add(row)
    session.flush()
    return row


def list_for(session: Session, rig: Rig) -> list[RigCalibration]:
    return list(session.scalars(select(RigCalibration).where(RigCalibration.rig_id == rig.id)
                                .order_by(RigCalibration.calibrated_on, RigCalibration.id)))


def sensor_status(due_on: date, today: date) -> str:
    if today > due_on:
        return "expired"
    if due_on - today <= DUE_SOON:
        return "due_soon"
    return "valid"


def record_dict(row: RigCalibration, today: date) -> dict[str, Any]:
    return {"id": row.id, "sensor": row.sensor, "certificate_id": row.certificate_id,
            "calibrated_on": row.calibrated_on.isoformat(), "due_on": row.due_on.isoformat(),
            "notes": row.notes, "created_by": row.created_by,
            "status": sensor_status(row.due_on, today)}


def state(session: Session, rig: Rig, today: date | None = None) -> dict[str, Any]:
    """The calibration state of ``rig`` on ``today`` (UTC): the records in force per sensor,
    the overall state and the sensors that are expired or missing."""
    today = today or datetime.now(UTC).date()
    in_force: dict[str, RigCalibration] = {}
    for row in list_for(session, rig):
        in_force[row.sensor] = row  # ordered by date: the last one wins
    sensors = [record_dict(r, today) for _, r in sorted(in_force.items())]
    expired = [s["sensor"] for s in sensors if s["status"] == "expired"]
    missing = [s for s in CALIBRATED_SENSORS if s not in in_force]
    if not in_force:
        overall = "none"
    elif expired:
        overall = "expired"
    elif missing:
        overall = "incomplete"
    else:
        overall = "valid"
    return {"state": overall, "on": today.isoformat(), "sensors": sensors,
            "expired_sensors": expired, "missing_sensors": missing,
            "expired": bool(expired)}
