"""The audit trail: one append-only row per write (who, when, what, target, from where).

Rows are only ever inserted (database triggers refuse UPDATE and DELETE, migration 0002).
A write and its audit row commit in the same transaction: there is no change without its
record, and no record of a change that was rolled back.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import ColumnElement, func, select
from sqlalchemy.orm import Session

from valverig.auth.principal import Principal

from .models import AuditEntry


def _add(session: Session, *, user_id: int | None, actor: str, via: str, action: str,
         target_type: str, target_id: str | int | None, client_address: str | None,
         at: datetime, details: dict[str, Any] | None) -> AuditEntry:
    row = AuditEntry(at=at, user_id=user_id, actor=actor[:200], via=via[:16],
                     action=action[:64], target_type=target_type[:64],
                     target_id=None if target_id is None else str(target_id)[:64],
                     client_address=None if client_address is None else client_address[:64],
                     details=details or None)
    session.add(row)
    return row


def record(session: Session, *, actor: Principal, action: str, target_type: str,
           target_id: str | int | None, client_address: str | None, at: datetime,
           details: dict[str, Any] | None = None) -> AuditEntry:
    """Add one audit row to ``session``'s transaction. ``details`` must hold no secret."""
    return _add(session, user_id=actor.user_id, actor=actor.name, via=actor.via,
                action=action, target_type=target_type, target_id=target_id,
                client_address=client_address, at=at, details=details)


# the actor of a row that no authenticated user caused (a sign-in refused before any password
# was checked): nobody proved who they are, so the name they tried goes in the details. The
# parentheses keep it apart from every user name (USER_NAME_PATTERN has none), as "cli:" does
ANONYMOUS = "(anonymous)"
ANONYMOUS_VIA = "anonymous"


def record_anonymous(session: Session, *, action: str, target_type: str,
                     target_id: str | int | None, client_address: str | None, at: datetime,
                     details: dict[str, Any]) -> AuditEntry:
    """Add one audit row of an unauthenticated request (actor :data:`ANONYMOUS`, ``via``
    :data:`ANONYMOUS_VIA`, no user id). ``details`` must hold no secret."""
    return _add(session, user_id=None, actor=ANONYMOUS, via=ANONYMOUS_VIA, action=action,
                target_type=target_type, target_id=target_id,
                client_address=client_address, at=at, details=details)


@dataclass(frozen=True)
class AuditFilter:
    user: str | None = None
    action: str | None = None
    target_type: str | None = None
    target_id: str | None = None
    since: datetime | None = None
    until: datetime | None = None


def list_(session: Session, *, filters: AuditFilter, limit: int, offset: int
          ) -> tuple[list[AuditEntry], int]:
    """Newest first."""
    f = filters
    conds: list[ColumnElement[bool]] = []
    if f.user is not None:
        conds.append(AuditEntry.actor == f.user)
    if f.action is not None:
        conds.append(AuditEntry.action == f.action)
    if f.target_type is not None:
        conds.append(AuditEntry.target_type == f.target_type)
    if f.target_id is not None:
        conds.append(AuditEntry.target_id == f.target_id)
    if f.since is not None:
        conds.append(AuditEntry.at >= f.since)
    if f.until is not None:
        conds.append(AuditEntry.at < f.until)
    total = session.scalar(select(func.count(AuditEntry.id)).where(*conds)) or 0
    rows = session.scalars(select(AuditEntry).where(*conds)
                           .order_by(AuditEntry.at.desc(), AuditEntry.id.desc())
                           .limit(limit).offset(offset))
    return list(rows), total
