"""Golden runs (issue 17, item 5): a finished run of a job that later runs of the job are
compared with (``signature_deviation_pct``, :mod:`valverig.physics.signature`).

A job has at most one golden run (``jobs.golden_run_id``); marking another replaces it. Only
a finished run with a torque-angle trace can be golden: anything else is refused (409)
naming the reason, and nothing is stored. A run queued while the job has a golden run
records that run's id in its snapshot, so a later change of the golden run never changes
what an archived run was compared with.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from valverig.errors import Issue

from . import rundata
from . import runs as runs_db
from .errors import ConflictError
from .models import Job, Run

# what the signature compares: the valve's angle and torque, and the setpoint (its
# direction tells the opening stroke from the closing one)
SIGNATURE_CHANNELS = ("angle_deg", "torque_nm", "setpoint_deg")


@dataclass(frozen=True)
class GoldenChange:
    run: Run
    job_id: int
    previous_run_id: int | None  # the job's golden run before (None: it had none)


def _job_locked(session: Session, job_id: int) -> Job:
    # the job row locked (PostgreSQL; SQLite has one writer anyway): two technicians marking
    # two runs of one job at once end with one of them, not with a unique-index error
    return session.scalars(select(Job).where(Job.id == job_id).with_for_update()).one()


def _refusal(run: Run, session: Session) -> str | None:
    """Why ``run`` cannot be golden, or None."""
    if run.status != "finished":
        why = f" ({run.abort_reason})" if run.abort_reason else ""
        return (f"run {run.id} is {run.status}{why}; only a finished run can be the golden "
                "run of its job")
    info = rundata.trace_info(session, run.id)
    missing = [c for c in SIGNATURE_CHANNELS if c not in info.channels]
    if not info.samples or missing:
        what = ", ".join(missing) if missing else "any sample"
        return (f"run {run.id} finished without a torque-angle trace (it has no {what}); "
                "its signature cannot be compared with")
    return None


def mark(session: Session, run_id: int) -> GoldenChange:
    """Make run ``run_id`` its job's golden run (replacing the one before). 404 for an
    unknown run, 409 (type ``not_finished``) for a run that did not finish or has no
    torque-angle trace."""
    run = runs_db.get(session, run_id)
    job = _job_locked(session, run.job_id)
    reason = _refusal(run, session)
    if reason is not None:
        raise ConflictError([Issue(("run_id",), reason)], where="path", type="not_finished")
    previous = job.golden_run_id
    job.golden_run_id = run.id
    session.flush()
    return GoldenChange(run, job.id, previous)


def unmark(session: Session, run_id: int) -> GoldenChange:
    """Run ``run_id`` is no longer its job's golden run (409 when it is not it)."""
    run = runs_db.get(session, run_id)
    job = _job_locked(session, run.job_id)
    if job.golden_run_id != run.id:
        now = (f"its golden run is run {job.golden_run_id}" if job.golden_run_id is not None
               else "it has none")
        raise ConflictError([Issue(("run_id",), f"run {run.id} is not the golden run of job "
                                   f"{job.id} ({now})")], where="path", type="not_golden")
    job.golden_run_id = None
    session.flush()
    return GoldenChange(run, job.id, run.id)


def golden_of(session: Session, run_ids: Iterable[int]) -> set[int]:
    """Which of ``run_ids`` are the golden run of their job now."""
    ids = list(run_ids)
    if not ids:
        return set()
    return set(session.scalars(select(Job.golden_run_id).where(Job.golden_run_id.in_(ids))))


def is_golden(session: Session, run_id: int) -> bool:
    return run_id in golden_of(session, [run_id])


def current(session: Session, job_id: int) -> int | None:
    """The job's golden run now (None: none)."""
    return session.scalar(select(Job.golden_run_id).where(Job.id == job_id))


def signature_trace(session: Session, run_id: int) -> dict[str, np.ndarray] | str:
    """The golden run's :data:`SIGNATURE_CHANNELS`, or why they cannot be had (a run that
    does not exist, or whose trace lacks them)."""
    row = session.execute(select(Run.id, Run.status).where(Run.id == run_id)).one_or_none()
    if row is None:
        return f"the golden run {run_id} does not exist"
    info = rundata.trace_info(session, run_id)
    missing = [c for c in SIGNATURE_CHANNELS if c not in info.channels]
    if not info.samples or missing:
        return (f"the golden run {run_id} has no torque-angle trace"
                + (f" (missing {', '.join(missing)})" if missing and info.samples else ""))
    return rundata.read_window(session, run_id, channels=["time_s", *SIGNATURE_CHANNELS])
