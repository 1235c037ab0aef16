"""Rigs: their parameters (RigParameters) and their live state."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from valverig.errors import Issue
from valverig.physics.parameters import RigParameters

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
        status: str | None = None, if_match: int | None = None) -> tuple[Rig, bool]:
    """Create the rig or update the fields given (None keeps a field); (row, created)."""
    row = session.scalar(select(Rig).where(Rig.name == name))
    created = row is None
    if row is None:
        row = Rig(name=name, description=description or "", simulated=bool(simulated),
                  parameters=(parameters or RigParameters()).model_dump(mode="json"),
                  status=status or "offline", revision=1)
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
    row.revision += 1
    row.updated_at = utcnow()
    session.flush()
    return row, created


def parameters_of(row: Rig) -> RigParameters:
    return RigParameters.model_validate(row.parameters)
