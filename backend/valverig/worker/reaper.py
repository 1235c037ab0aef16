"""The service-side reaper: every few seconds, runs whose worker's lease expired are aborted
("worker lost") and their rigs freed; rigs whose lease expired go offline.

``valverig serve`` starts one (:func:`start_reaper`); any number of processes may run one
(the SQL is safe to run concurrently, :mod:`valverig.db.leases`).

A lease that ran out while the database was locked (SQLite: a long writer holds the one
write lock) or unreachable says nothing about its worker: the worker's renewals waited like
every other write. Each reaper therefore keeps :class:`WriteStalls`: a write of its own that
waited more than :data:`STALL_S` for the database, or failed with a database error, marks a
stall, and no lease is judged until :data:`STALL_GRACE_S` after it, time for every live
worker to renew (the next renewal then succeeds: an expired lease not reaped is renewed).
Only a renewal the database answers with "not yours" loses a run. PostgreSQL's restarts are
covered on the database clock as well (:func:`valverig.db.leases.settled_since_restart`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

from sqlalchemy import Engine
from sqlalchemy.exc import InterfaceError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from valverig.db import leases
from valverig.db.session import make_sessionmaker, transaction

from .periodic import Periodic

log = logging.getLogger("valverig.reaper")

DEFAULT_INTERVAL_S = 2.0
# a write transaction waits for the database's write lock no longer than a few milliseconds
# when every writer keeps its transactions short; one second means a writer held it long
STALL_S = 1.0
# after a stall, every live worker renews within a renewal period (1 s) once its waiting
# write gets through; a few periods more for a loaded machine
STALL_GRACE_S = 5.0


class WriteStalls:
    """When this process last saw the database delay or refuse one of its writes; while that
    is recent, leases are not judged (a lease that expired meanwhile is no evidence that its
    worker died). Thread-safe; one per reaper or store."""

    def __init__(self, *, stall_s: float = STALL_S, grace_s: float = STALL_GRACE_S) -> None:
        if not (stall_s > 0 and grace_s >= 0):
            raise ValueError(f"stall_s must be positive and grace_s not negative, got "
                             f"{stall_s}, {grace_s}")
        self.stall_s = float(stall_s)
        self.grace_s = float(grace_s)
        self._last: float | None = None  # time.monotonic() of the latest stall
        self._lock = threading.Lock()

    def note(self) -> None:
        with self._lock:
            self._last = time.monotonic()

    def recent(self) -> bool:
        """A stall ended less than ``grace_s`` ago."""
        with self._lock:
            last = self._last
        return last is not None and time.monotonic() - last < self.grace_s

    @contextmanager
    def write(self, factory: sessionmaker[Session]) -> Iterator[Session]:
        """:func:`valverig.db.session.transaction`, timed: a write lock that took more than
        ``stall_s`` to get (SQLite takes it when the transaction begins), or a database
        error, is noted as a stall."""
        start = time.monotonic()
        try:
            with transaction(factory) as session:
                if time.monotonic() - start > self.stall_s:
                    self.note()
                yield session
        except (OperationalError, InterfaceError):
            # "database is locked" after the busy timeout, or the database away
            self.note()
            raise


def reap_pass(factory: sessionmaker[Session], stalls: WriteStalls | None) -> list[int]:
    """One pass: the ids of the runs aborted because their lease expired. With ``stalls``,
    nothing is judged while a stall it saw (this pass's own wait included) is recent."""
    if stalls is None:
        with transaction(factory) as session:
            return leases.reap_expired(session)
    if stalls.recent():
        return []
    with stalls.write(factory) as session:
        if stalls.recent():  # this pass waited for the lock: others' renewals did too
            return []
        return leases.reap_expired(session)


def reap_expired(engine: Engine, stalls: WriteStalls | None = None) -> list[int]:
    """:func:`reap_pass` on ``engine`` (without ``stalls``: judged now, whatever came
    before; a one-off pass)."""
    return reap_pass(make_sessionmaker(engine), stalls)


class Reaper(Periodic):
    """A daemon thread calling :func:`reap_expired` every ``interval_s``; :meth:`stop` ends
    it. A failed pass (the database away) is logged and the next one tried."""

    what = "reaper pass"

    def __init__(self, engine: Engine, interval_s: float = DEFAULT_INTERVAL_S,
                 stalls: WriteStalls | None = None) -> None:
        super().__init__(interval_s, name="valverig-reaper", at_once=True)
        self.engine = engine
        self.stalls = stalls or WriteStalls()

    def run_pass(self) -> None:
        ids = reap_expired(self.engine, self.stalls)
        if ids:
            log.warning("runs %s aborted: %s (their lease expired)", ids, leases.WORKER_LOST)


def start_reaper(engine: Engine, interval_s: float = DEFAULT_INTERVAL_S,
                 stalls: WriteStalls | None = None) -> Reaper:
    """A started :class:`Reaper`."""
    return Reaper(engine, interval_s, stalls).start()
