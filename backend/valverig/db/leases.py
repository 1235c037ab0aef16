"""Leases judged on the database's clock, and the reaper of expired ones.

A worker holds two leases, each a ``*_expires_at`` timestamp that only the database's clock
sets and compares (so workers on machines with skewed clocks agree):

* the rig lease (``rigs.worker_id``, ``rigs.lease_expires_at``): which worker serves the rig;
* the run lease (``runs.lease_owner``, ``runs.lease_expires_at``): which worker runs the run.

:func:`reap_expired` aborts running runs whose lease expired (``abort_reason`` "worker lost"),
frees their rigs, and takes rigs whose lease expired offline. It is safe to call from many
processes at once: on PostgreSQL the expired runs are locked ``FOR UPDATE SKIP LOCKED`` and
every update is conditional; on SQLite the transaction begins ``IMMEDIATE`` (one writer).

Lock order (PostgreSQL): whoever locks both a run and a rig locks the run first; only a claim
locks the rig first, and it locks its queued run with ``SKIP LOCKED``, so it never waits on
a run lock and no cycle (deadlock) can form.
"""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import (
    ColumnElement,
    Interval,
    and_,
    case,
    func,
    literal,
    select,
    true,
    type_coerce,
)
from sqlalchemy.orm import Session

from .models import ACTIVE_STATUSES, Rig, Run, UTCDateTime

WORKER_LOST = "worker lost"
REAP_GRACE_S = 10.0  # the default lease: after a database restart, every worker renews first
# how SQLAlchemy stores a datetime in SQLite (text, microseconds), so that stored values and
# the database's clock compare as strings; %f gives milliseconds, the literal 000 pads them
_SQLITE_NOW_FORMAT = "%Y-%m-%d %H:%M:%f000"


def dialect_of(session: Session) -> str:
    return session.get_bind().dialect.name


def db_now(dialect: str, plus_s: float = 0.0) -> ColumnElement[datetime]:
    """The database's current time (UTC), plus ``plus_s`` seconds, as a SQL expression.

    PostgreSQL: ``statement_timestamp()`` (+ an interval). SQLite: ``strftime(..., 'now')``
    in SQLAlchemy's storage format, comparable with the stored text timestamps.
    """
    if dialect == "sqlite":
        args: list[Any] = [_SQLITE_NOW_FORMAT, "now"]
        if plus_s:
            args.append(f"{plus_s:+.3f} seconds")
        return type_coerce(func.strftime(*args), UTCDateTime())
    expr: ColumnElement[Any] = func.statement_timestamp()
    if plus_s:
        expr = expr + literal(timedelta(seconds=plus_s), Interval())
    return type_coerce(expr, UTCDateTime())


def read_db_now(session: Session) -> datetime:
    """The database's clock, read (for logs and tests)."""
    value = session.scalar(select(db_now(dialect_of(session))))
    assert value is not None
    return value


def rig_lease_live(dialect: str) -> ColumnElement[bool]:
    """SQL: the rig is served by a worker whose lease has not expired."""
    return and_(Rig.worker_id.is_not(None), Rig.lease_expires_at.is_not(None),
                Rig.lease_expires_at > db_now(dialect))


def settled_since_restart(dialect: str, grace_s: float) -> ColumnElement[bool]:
    """SQL: the database has been up for ``grace_s`` at least. A worker cannot renew a lease
    while the database is down, so leases that ran out during an outage are not judged until
    every live worker had one lease period to renew (PostgreSQL's pg_postmaster_start_time();
    an SQLite file has no server to restart)."""
    if dialect != "postgresql":
        return true()
    return func.statement_timestamp() > func.pg_postmaster_start_time() + literal(
        timedelta(seconds=grace_s), Interval())


def reap_expired(session: Session, *, grace_s: float = REAP_GRACE_S) -> list[int]:
    """Abort the running runs (those waiting at an operator prompt too) whose lease expired
    ("worker lost") and free their rigs; take rigs whose lease expired offline. Returns the
    ids of the runs aborted by this call. The caller commits (use a writing transaction:
    ``transaction(factory)``)."""
    d = dialect_of(session)
    now = db_now(d)
    settled = settled_since_restart(d, grace_s)
    ids = list(session.scalars(
        select(Run.id)
        .where(Run.status.in_(ACTIVE_STATUSES), Run.lease_expires_at.is_not(None),
               Run.lease_expires_at < now, settled)
        .order_by(Run.id)
        .with_for_update(skip_locked=True)
    ))
    if ids:
        session.execute(
            Run.__table__.update()
            .where(Run.id.in_(ids), Run.status.in_(ACTIVE_STATUSES))
            .values(status="aborted", abort_reason=WORKER_LOST, finished_at=now,
                    lease_expires_at=None, prompt_message=None, prompt_step=None,
                    prompt_since=None, prompt_timeout_s=None)
        )
        session.execute(
            Rig.__table__.update()
            .where(Rig.current_run_id.in_(ids))
            .values(current_run_id=None,
                    status=case((Rig.status == "maintenance", Rig.status),
                                (rig_lease_live(d), "idle"), else_="offline"))
        )
    session.execute(
        Rig.__table__.update()
        .where(Rig.worker_id.is_not(None), Rig.lease_expires_at < now, settled)
        .values(worker_id=None, lease_expires_at=None,
                status=case((Rig.status == "maintenance", Rig.status), else_="offline"))
    )
    return ids
