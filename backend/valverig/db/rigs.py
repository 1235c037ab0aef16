"""Rigs: their parameters (RigParameters) and their live state."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from valverig.errors import Issue
from valverig.physics.parameters import RigParameters
from valverig.validity import ValidityLimits

from .common import check_revision
from .errors import ConflictError, NotFoundError
from .models import Rig, utcnow

# what an admin may set; idle/running/fault belong to the rig's worker
ADMIN_STATUSES = ("offline", "maintenance")


def get_by_name(session: Session, name: str) -> Rig:
    row = session.scalar(select(Rig).where(Rig.name == name))
    if row is None:
        raise NotFoundError([Issue(("name",), f"rig {name!r} does not exist")], where="path")
    return row


def names(session: Session) -> list[str]:
    return list(session.scalars(select(Rig.name).order_by(Rig.name)))


def list_(session: Session, *, limit: int = 50, offset: int = 0) -> tuple[list[Rig], int]:
    total = session.scalar(select(func.count()).select_from(Rig)) or 0
    rows = session.scalars(select(Rig).order_by(Rig.name).limit(limit).offset(offset))
    return list(rows), total


def put(session: Session, name: str, *, description: str | None = None,
        simulated: bool | None = None, parameters: RigParameters | None = None,
        validity_limits: ValidityLimits | None = None, status: str | None = None,
        if_match: int | None = None) -> tuple[Rig, bool]:
    """Create the rig or update the fields given (None keeps a field); (row, created)."""
    row = session.scalar(select(Rig).where(Rig.name == name))
    created = row is None
    if row is None:
        row = Rig(name=name, description=description or "", simulated=bool(simulated),
                  parameters=(parameters or RigParameters()).model_dump(mode="json"),
                  status=status or "offline", revision=1,
                  validity_limits=_limits_json(validity_limits))
        session.add(row)
        session.flush()
        return row, created
    check_revision(f"rig {name!r}", row.revision, if_match)
    if status is not None and status != row.status:
        if row.current_run_id is not None:
            raise ConflictError([Issue(("status",), f"rig {name!r} is running run "
                                       f"{row.current_run_id}; cancel it first")])
        row.status = status
    if description is not None:
        row.description = description
    if simulated is not None:
        row.simulated = simulated
    if parameters is not None:
        row.parameters = parameters.model_dump(mode="json")
    if validity_limits is not None:
        row.validity_limits = _limits_json(validity_limits)
    row.revision += 1
    row.updated_at = utcnow()
    session.flush()
    return row, created


def _limits_json(limits: ValidityLimits | None) -> dict | None:
    # only what was set: a default changed in a later release applies to rigs that kept it
    return None if limits is None else limits.model_dump(mode="json", exclude_unset=True)


def validity_limits_of(row: Rig) -> ValidityLimits:
    """The rig's validity limits in force (the defaults where none were set)."""
    return ValidityLimits.model_validate(row.validity_limits or {})


def parameters_of(row: Rig) -> RigParameters:
    return RigParameters.model_validate(row.parameters)
