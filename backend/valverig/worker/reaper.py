"""The service-side reaper: every few seconds, runs whose worker's lease expired are aborted
("worker lost") and their rigs freed; rigs whose lease expired go offline.

``valverig serve`` starts one (:func:`start_reaper`); any number of processes may run one
(the SQL is safe to run concurrently, :mod:`valverig.db.leases`).
"""

from __future__ import annotations

import logging
import threading

from sqlalchemy import Engine

from valverig.db import leases
from valverig.db.session import make_sessionmaker, transaction

log = logging.getLogger("valverig.reaper")

DEFAULT_INTERVAL_S = 2.0


def reap_expired(engine: Engine) -> list[int]:
    """One pass: the ids of the runs aborted because their lease expired."""
    with transaction(make_sessionmaker(engine)) as session:
        return leases.reap_expired(session)


class Reaper:
    """A daemon thread calling :func:`reap_expired` every ``interval_s``; :meth:`stop` ends
    it. A failed pass (the database away) is logged and the next one tried."""

    def __init__(self, engine: Engine, interval_s: float = DEFAULT_INTERVAL_S) -> None:
        if not interval_s > 0:
            raise ValueError(f"interval_s must be positive, got {interval_s}")
        self.engine = engine
        self.interval_s = float(interval_s)
        self.passes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="valverig-reaper", daemon=True)

    def start(self) -> Reaper:
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ids = reap_expired(self.engine)
                if ids:
                    log.warning("runs %s aborted: %s (their lease expired)", ids,
                                leases.WORKER_LOST)
            except Exception as err:
                # the one catch-all of this thread (a process boundary of sorts): the reaper
                # must survive a database outage and try again
                log.error("reaper pass failed: %s: %s", type(err).__name__, err)
            self.passes += 1
            self._stop.wait(self.interval_s)


def start_reaper(engine: Engine, interval_s: float = DEFAULT_INTERVAL_S) -> Reaper:
    """A started :class:`Reaper`."""
    return Reaper(engine, interval_s).start()
