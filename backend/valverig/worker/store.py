"""The worker's side of the database: rig registration, claiming runs, leases, results.

One :class:`RunStore` per worker process. Every lease is set and judged on the database's
clock (:mod:`valverig.db.leases`), never on the worker's. The life of a worker::

    register_rig(rig)                      rig online (idle), rig lease, RigBusyError if taken
    loop: heartbeat(rig) every second      renews the rig lease
          claim_next(rig) -> ClaimedRun    oldest queued run of the rig -> running, run lease
              renew(run) every second      -> Renewal(ok, cancel_requested)
              await_operator(run, ...)     -> waiting_for_operator (an operator prompt);
              prompt_confirmed(run)           the operator's confirmation (-> running);
              prompt_unanswered(run)          or the timeout (-> running, then aborted)
              trace_writer(run, ...)       the trace, chunk by chunk, from a thread
              store_artifact(run, "can.blf", ...)
              finish(run, status=...)      finished | aborted | cancelled; frees the rig
    release_rig(rig)                       rig offline on a clean exit

Claiming, per backend (both in one writing transaction):

* PostgreSQL: the rig row is locked ``FOR UPDATE`` (claims for one rig are serialised, so a
  rig never gets two running runs), then the oldest queued run is selected
  ``FOR UPDATE SKIP LOCKED`` and updated with the condition ``status = 'queued'``.
* SQLite: the transaction begins ``IMMEDIATE`` (the one write lock), then the same
  statements (SQLite ignores ``FOR UPDATE``); no other writer can interleave.

A run waiting at an operator prompt (status ``waiting_for_operator``) is held like a running
one: its worker renews its lease, the reaper aborts it when the lease expires.

A rig with a running run (``current_run_id`` set) gets no second one: :meth:`claim_next`
answers None until that run is finished, or reaped after its lease expired.

A renewal that cannot reach the database (locked past the busy timeout, connection lost)
raises the database's error: the caller keeps the run and tries again. Only an answer that
the run is not this worker's any more (``Renewal.ok`` False) means the lease was lost. Every
write of the store is timed (:class:`~valverig.worker.reaper.WriteStalls`): after its own
writes were delayed or refused, :meth:`reap_expired` judges no lease for a while, since the
other workers' renewals were delayed just the same.

Errors::

    RuntimeError
     ├── RigBusyError       another live worker serves the rig
     └── LeaseLostError     this worker no longer holds the rig or the run
    LookupError
     └── UnknownRigError    no rig of that name is registered
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import Engine, and_, case, exists, select
from sqlalchemy.orm import Session

from valverig.db import artifacts, golden, leases, traces
from valverig.db.models import ACTIVE_STATUSES, TERMINAL_STATUSES, VERDICTS, Rig, Run
from valverig.db.rundata import unit_from_name
from valverig.db.session import make_sessionmaker
from valverig.validity import ValidityLimits, judge

from .reaper import WriteStalls, reap_pass
from .tracewriter import TraceWriter

DEFAULT_LEASE_S = 10.0
_NO_PROMPT = {"prompt_message": None, "prompt_step": None, "prompt_since": None,
              "prompt_timeout_s": None}
RUN_STOPPED_WITH_WORKER = "worker stopped before the run ended"


class RigBusyError(RuntimeError):
    """Another worker holds a live lease on the rig."""


class LeaseLostError(RuntimeError):
    """This worker no longer holds the lease (it expired and was reaped, or was taken)."""


class UnknownRigError(LookupError):
    """No rig of that name is registered."""


@dataclass(frozen=True)
class ClaimedRun:
    run_id: int
    rig: str
    snapshot: dict[str, Any]  # exactly the run's stored snapshot
    operator: str | None


@dataclass(frozen=True)
class Renewal:
    ok: bool  # False: the lease was lost (expired and reaped, or taken)
    cancel_requested: bool


def _finite_json(value: Any) -> Any:
    """``value`` with non-finite floats (NaN, inf) replaced by None: JSON has no such
    numbers and PostgreSQL refuses them."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_json(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return _finite_json(value.item())
    return value


def _judge(session: Session, run_id: int, loop_stats: dict | None
           ) -> tuple[str | None, list[str] | None]:
    """The run's validity by the limits and calibration state of its snapshot; (None,
    None) for an outcome without the loop's statistics (a run that never started)."""
    if not loop_stats:
        return None, None
    snap = session.execute(select(Run.snapshot).where(Run.id == run_id)).scalar()
    snap = snap if isinstance(snap, dict) else {}
    try:
        limits = ValidityLimits.model_validate((snap.get("rig") or {}).get("validity_limits")
                                               or {})
    except ValueError:
        limits = ValidityLimits()
    state, reasons = judge(loop_stats, snap.get("calibration"), limits,
                           simulated_rig=bool((snap.get("rig") or {}).get("simulated")))
    return state, reasons


class RunStore:
    """The database side of one worker (``worker_id``); thread-safe (a Session per call)."""

    def __init__(self, engine: Engine, *, worker_id: str, lease_s: float = DEFAULT_LEASE_S
                 ) -> None:
        if not worker_id or len(worker_id) > 200:
            raise ValueError(f"worker_id must have 1 to 200 characters, got {worker_id!r}")
        if not lease_s > 0:
            raise ValueError(f"lease_s must be positive, got {lease_s}")
        self.engine = engine
        self.worker_id = worker_id
        self.lease_s = float(lease_s)
        self._factory = make_sessionmaker(engine)
        self._dialect = engine.dialect.name
        self.stalls = WriteStalls()

    # -- the rig -------------------------------------------------------------------------

    def _lock_rig(self, session: Session, rig_name: str) -> Any:
        row = session.execute(
            select(Rig.id, Rig.status, Rig.worker_id, Rig.current_run_id,
                   leases.rig_lease_live(self._dialect).label("live"))
            .where(Rig.name == rig_name).with_for_update()
        ).one_or_none()
        if row is None:
            known = ", ".join(session.scalars(select(Rig.name).order_by(Rig.name))) or "(none)"
            raise UnknownRigError(f"rig {rig_name!r} is not registered (registered: {known}); "
                                  "PUT /api/v1/rigs/{name} registers one")
        return row

    def register_rig(self, rig_name: str) -> None:
        """Take the rig for this worker: its lease, a heartbeat, status idle (maintenance and
        a running run's status are kept). RigBusyError while another worker's lease is
        live; UnknownRigError for an unknown rig."""
        with self.stalls.write(self._factory) as session:
            rig = self._lock_rig(session, rig_name)
            if rig.live and rig.worker_id != self.worker_id:
                raise RigBusyError(f"rig {rig_name!r} is served by worker {rig.worker_id!r}, "
                                   "whose lease is live; stop that worker first or wait until "
                                   f"its lease (at most {self.lease_s:g} s) expires")
            session.execute(
                Rig.__table__.update().where(Rig.id == rig.id).values(
                    worker_id=self.worker_id, last_heartbeat_at=leases.db_now(self._dialect),
                    lease_expires_at=leases.db_now(self._dialect, self.lease_s),
                    status=case((Rig.status == "maintenance", Rig.status),
                                (Rig.current_run_id.is_not(None), Rig.status),
                                else_="idle"))
            )

    def heartbeat(self, rig_name: str, io_status: dict | None = None) -> None:
        """Renew the rig lease (call it every second), with the rig's latest status frame
        (``io_status``, for the rig and run pages). A lease that expired and was cleared by
        the reaper is taken again; LeaseLostError when another worker has the rig now."""
        d = self._dialect
        values: dict[str, Any] = {}
        if io_status is not None:
            values["io_status"] = io_status
        with self.stalls.write(self._factory) as session:
            done = session.execute(
                Rig.__table__.update()
                .where(Rig.name == rig_name,
                       (Rig.worker_id == self.worker_id) | Rig.worker_id.is_(None))
                .values(worker_id=self.worker_id, last_heartbeat_at=leases.db_now(d),
                        lease_expires_at=leases.db_now(d, self.lease_s),
                        status=case((Rig.status == "offline", "idle"), else_=Rig.status),
                        **values)
            ).rowcount
            if not done:
                rig = self._lock_rig(session, rig_name)
                raise LeaseLostError(f"rig {rig_name!r} is now served by worker "
                                     f"{rig.worker_id!r}; this worker ({self.worker_id!r}) "
                                     "lost its lease")

    def release_rig(self, rig_name: str) -> None:
        """Give the rig up on a clean exit: status offline (maintenance kept), lease
        cleared. A run of this worker still running on it is aborted ("worker stopped before
        the run ended"). Does nothing when another worker has the rig."""
        d = self._dialect
        with self.stalls.write(self._factory) as session:
            rig_id = session.scalar(select(Rig.id).where(Rig.name == rig_name))
            if rig_id is None:
                raise UnknownRigError(f"rig {rig_name!r} is not registered")
            # the run first, then the rig (the lock order of db.leases)
            mine = list(session.scalars(
                select(Run.id).where(Run.rig_id == rig_id, Run.status.in_(ACTIVE_STATUSES),
                                     Run.lease_owner == self.worker_id).with_for_update()
            ))
            if mine:
                session.execute(
                    Run.__table__.update()
                    .where(Run.id.in_(mine), Run.status.in_(ACTIVE_STATUSES))
                    .values(status="aborted", abort_reason=RUN_STOPPED_WITH_WORKER,
                            finished_at=leases.db_now(d), lease_expires_at=None, **_NO_PROMPT)
                )
                session.execute(Rig.__table__.update()
                                .where(Rig.id == rig_id, Rig.current_run_id.in_(mine))
                                .values(current_run_id=None))
            session.execute(
                Rig.__table__.update()
                .where(Rig.id == rig_id, Rig.worker_id == self.worker_id)
                .values(worker_id=None, lease_expires_at=None, io_status=None,
                        status=case((Rig.status == "maintenance", Rig.status),
                                    (Rig.current_run_id.is_not(None), Rig.status),
                                    else_="offline"))
            )

    # -- runs ----------------------------------------------------------------------------

    def claim_next(self, rig_name: str) -> ClaimedRun | None:
        """Take the oldest queued run of the rig: status running, started_at, run lease (on
        the database clock), rig.current_run set. None when nothing is queued, the rig is
        under maintenance or still has a running run. Never gives one run to two claims.
        LeaseLostError when this worker does not hold the rig."""
        d = self._dialect
        with self.stalls.write(self._factory) as session:
            rig = self._lock_rig(session, rig_name)
            if rig.worker_id != self.worker_id:
                raise LeaseLostError(f"rig {rig_name!r} is not registered to this worker "
                                     f"({self.worker_id!r}): call register_rig first")
            if rig.status == "maintenance" or rig.current_run_id is not None:
                return None
            running = session.scalar(select(exists().where(Run.rig_id == rig.id,
                                                           Run.status.in_(ACTIVE_STATUSES))))
            if running:
                return None
            run_id = session.scalar(
                select(Run.id).where(Run.rig_id == rig.id, Run.status == "queued")
                .order_by(Run.queued_at, Run.id).limit(1)
                .with_for_update(skip_locked=True)
            )
            if run_id is None:
                return None
            done = session.execute(
                Run.__table__.update().where(Run.id == run_id, Run.status == "queued")
                .values(status="running", started_at=leases.db_now(d),
                        lease_owner=self.worker_id,
                        lease_expires_at=leases.db_now(d, self.lease_s))
            ).rowcount
            if done != 1:  # cannot happen under the locks above; refuse rather than guess
                return None
            session.execute(Rig.__table__.update().where(Rig.id == rig.id)
                            .values(current_run_id=run_id, status="running"))
            snapshot, operator = session.execute(
                select(Run.__table__.c.snapshot, Run.operator).where(Run.id == run_id)
            ).one()
        return ClaimedRun(run_id=run_id, rig=rig_name, snapshot=snapshot, operator=operator)

    def renew(self, run_id: int) -> Renewal:
        """Extend the run lease by ``lease_s`` from now (call it every second); reports the
        operator's cancel request. ``ok`` False: the database answered that the run is no
        longer this worker's (its lease expired and it was reaped, or it ended). A lease that
        expired but was not reaped yet is renewed. A database that does not answer (locked
        past the busy timeout, away) raises its error: that is no lost lease, try again."""
        d = self._dialect
        with self.stalls.write(self._factory) as session:
            cancel = session.execute(
                Run.__table__.update()
                .where(Run.id == run_id, Run.status.in_(ACTIVE_STATUSES),
                       Run.lease_owner == self.worker_id)
                .values(lease_expires_at=leases.db_now(d, self.lease_s))
                .returning(Run.__table__.c.cancel_requested)
            ).scalar_one_or_none()
            if cancel is None:
                cancel = session.scalar(select(Run.cancel_requested).where(Run.id == run_id))
                return Renewal(ok=False, cancel_requested=bool(cancel))
        return Renewal(ok=True, cancel_requested=bool(cancel))

    def _require_lease(self, session: Session, run_id: int) -> None:
        row = session.execute(select(Run.status, Run.lease_owner, Run.abort_reason)
                              .where(Run.id == run_id)).one_or_none()
        if row is None:
            raise LeaseLostError(f"run {run_id} does not exist")
        if row.status not in ACTIVE_STATUSES or row.lease_owner != self.worker_id:
            why = f": {row.abort_reason}" if row.abort_reason else ""
            raise LeaseLostError(f"run {run_id} is {row.status}{why} (lease owner "
                                 f"{row.lease_owner!r}); worker {self.worker_id!r} no longer "
                                 "holds it")

    def trace_writer(self, run_id: int, channels: list[str], units: dict[str, str],
                     **options: Any) -> TraceWriter:
        """A started :class:`TraceWriter` for the run; the channel list and units (a missing
        unit is taken from the name's suffix: ``_deg`` -> deg) are stored with the run. A
        trace already begun (a restarted writer) continues after its last chunk. ``options``
        go to TraceWriter (chunk_span_s, flush_after_s, ...). LeaseLostError when the run
        is not this worker's."""
        names = list(channels)
        if "time_s" not in names or len(set(names)) != len(names):
            raise ValueError(f"channels must be unique and include 'time_s', got {names}")
        unknown = sorted(set(units) - set(names))
        if unknown:
            raise ValueError(f"units given for channels not in the trace: {unknown}")
        full_units = {c: str(units.get(c) or unit_from_name(c)) for c in names}
        with self.stalls.write(self._factory) as session:
            self._require_lease(session, run_id)
            session.execute(Run.__table__.update().where(Run.id == run_id)
                            .values(trace_channels=names, trace_units=full_units))
            first = traces.last_seq(session, run_id=run_id) + 1
        return TraceWriter(self._factory, run_id, names, first_seq=first, **options)

    def finish(self, run_id: int, *, status: str, metrics: dict | None,
               criteria_results: list[dict], verdict: str | None, abort_reason: str | None,
               loop_stats: dict | None) -> None:
        """Record the run's end (status finished | aborted | cancelled, finished_at on the
        database clock, results) and free the rig. Non-finite numbers in the results are
        stored as null. LeaseLostError when this worker no longer holds the run."""
        if status not in TERMINAL_STATUSES:
            raise ValueError(f"status must be one of {', '.join(TERMINAL_STATUSES)}, got "
                             f"{status!r}")
        if verdict is not None and verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {', '.join(VERDICTS)} or None, got "
                             f"{verdict!r}")
        d = self._dialect
        with self.stalls.write(self._factory) as session:
            validity, reasons = _judge(session, run_id, loop_stats)
            done = session.execute(
                Run.__table__.update()
                .where(Run.id == run_id, Run.status.in_(ACTIVE_STATUSES),
                       Run.lease_owner == self.worker_id)
                .values(status=status, finished_at=leases.db_now(d), lease_expires_at=None,
                        metrics=_finite_json(metrics),
                        criteria_results=_finite_json(list(criteria_results or [])),
                        verdict=verdict, abort_reason=abort_reason,
                        loop_timing=_finite_json(loop_stats), validity=validity,
                        validity_reasons=reasons, **_NO_PROMPT)
            ).rowcount
            if not done:
                self._require_lease(session, run_id)
            session.execute(
                Rig.__table__.update().where(Rig.current_run_id == run_id)
                .values(current_run_id=None,
                        status=case((Rig.status == "running",
                                     case((and_(Rig.worker_id == self.worker_id,
                                                leases.rig_lease_live(d)), "idle"),
                                          else_="offline")),
                                    else_=Rig.status))
            )

    # -- operator prompts (issue 17) ------------------------------------------------------

    def await_operator(self, run_id: int, *, step: int, message: str, timeout_s: float
                       ) -> None:
        """The run waits at the prompt of top-level ``step``: status waiting_for_operator,
        the prompt and since when (database clock) stored. LeaseLostError when this worker
        no longer holds the run."""
        d = self._dialect
        with self.stalls.write(self._factory) as session:
            done = session.execute(
                Run.__table__.update()
                .where(Run.id == run_id, Run.status == "running",
                       Run.lease_owner == self.worker_id)
                .values(status="waiting_for_operator", prompt_message=message,
                        prompt_step=step, prompt_since=leases.db_now(d),
                        prompt_timeout_s=float(timeout_s))
            ).rowcount
            if not done:
                self._require_lease(session, run_id)

    def prompt_confirmed(self, run_id: int) -> bool:
        """Whether the operator confirmed the prompt the run waits at (``POST
        /runs/{id}/confirm`` set it running again). LeaseLostError when the run is no
        longer this worker's."""
        with self._factory() as session:
            row = session.execute(select(Run.status, Run.lease_owner)
                                  .where(Run.id == run_id)).one_or_none()
            if row is None or row.status not in ACTIVE_STATUSES or \
                    row.lease_owner != self.worker_id:
                self._require_lease(session, run_id)
            return row.status == "running"

    def prompt_unanswered(self, run_id: int) -> bool:
        """The prompt's time is up: the run leaves ``waiting_for_operator`` (the worker then
        aborts it). False when the operator's confirmation came first (the run goes on)."""
        with self.stalls.write(self._factory) as session:
            done = session.execute(
                Run.__table__.update()
                .where(Run.id == run_id, Run.status == "waiting_for_operator",
                       Run.lease_owner == self.worker_id)
                .values(status="running", **_NO_PROMPT)
            ).rowcount
            if not done:
                self._require_lease(session, run_id)
            return bool(done)

    def store_artifact(self, run_id: int, kind: str, data: bytes, media_type: str) -> None:
        """Store (or replace) a file of the run, e.g. kind ``can.blf``; allowed after
        :meth:`finish` too (the CAN log is closed when the run has ended)."""
        with self.stalls.write(self._factory) as session:
            artifacts.put(session, run_id=run_id, kind=kind, data=data, media_type=media_type)

    def golden_trace(self, run_id: int) -> dict[str, np.ndarray] | str:
        """The signature channels of a golden run (angle, torque, setpoint), or why they
        cannot be had (:func:`valverig.db.golden.signature_trace`)."""
        with self._factory() as session:
            return golden.signature_trace(session, run_id)

    def reap_expired(self) -> list[int]:
        """Abort runs whose lease expired ("worker lost"), free their rigs, take rigs with an
        expired lease offline; the ids of the runs aborted. Safe from many processes. Judges
        nothing shortly after this store's writes were delayed or refused (the workers whose
        leases expired then were kept from renewing, not lost)."""
        return reap_pass(self._factory, self.stalls)
