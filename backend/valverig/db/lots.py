"""Lots: runs of one job queued together, one per serial (queueing one:
:func:`valverig.services.run_queue.queue_lot`); here, reading them with their counts."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from valverig.errors import Issue

from .errors import NotFoundError
from .models import TERMINAL_STATUSES, Lot, LotRun, Run


@dataclass(frozen=True)
class Counts:
    """A lot's runs by outcome: verdicts of the finished ones; ended without a verdict;
    not ended yet."""

    pass_: int = 0
    marginal: int = 0
    fail: int = 0
    no_verdict: int = 0
    pending: int = 0

    @property
    def yield_pct(self) -> float | None:
        """Passed runs in percent of the runs with a verdict (None: none yet)."""
        judged = self.pass_ + self.marginal + self.fail
        return None if not judged else round(100.0 * self.pass_ / judged, 2)

    @classmethod
    def of(cls, runs: list[Run]) -> Counts:
        c: dict[str, int] = {}
        for r in runs:
            key = outcome(r.status, r.verdict)
            c[key] = c.get(key, 0) + 1
        return cls(**c)

    def as_dict(self) -> dict[str, int]:
        return {"pass": self.pass_, "marginal": self.marginal, "fail": self.fail,
                "no_verdict": self.no_verdict, "pending": self.pending}


def outcome(status: str, verdict: str | None) -> str:
    """Which of :class:`Counts` a run counts in."""
    if status not in TERMINAL_STATUSES:
        return "pending"
    if status == "finished" and verdict is not None:
        return "pass_" if verdict == "pass" else verdict
    return "no_verdict"


def get(session: Session, lot_id: int) -> Lot:
    row = session.get(Lot, lot_id)
    if row is None:
        raise NotFoundError([Issue(("lot_id",), f"lot {lot_id} does not exist")], where="path")
    return row


def runs_of(session: Session, lot_id: int) -> list[Run]:
    """The lot's runs in the order of its serials."""
    return list(session.scalars(select(Run).join(LotRun, LotRun.run_id == Run.id)
                                .where(LotRun.lot_id == lot_id).order_by(LotRun.position)))


def counts(session: Session, lot_ids: list[int]) -> dict[int, Counts]:
    """Each lot's counts, in one query."""
    if not lot_ids:
        return {}
    rows = session.execute(
        select(LotRun.lot_id, Run.status, Run.verdict, func.count())
        .join(Run, Run.id == LotRun.run_id).where(LotRun.lot_id.in_(lot_ids))
        .group_by(LotRun.lot_id, Run.status, Run.verdict)).all()
    acc: dict[int, dict[str, int]] = {i: {} for i in lot_ids}
    for lot_id, status, verdict, n in rows:
        key = outcome(status, verdict)
        acc[lot_id][key] = acc[lot_id].get(key, 0) + n
    return {i: Counts(**c) for i, c in acc.items()}


def list_(session: Session, *, job_id: int | None = None, limit: int = 50, offset: int = 0
          ) -> tuple[list[Lot], int]:
    """A page of lots, newest first."""
    stmt = select(Lot)
    if job_id is not None:
        stmt = stmt.where(Lot.job_id == job_id)
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = session.scalars(stmt.order_by(Lot.id.desc()).limit(limit).offset(offset))
    return list(rows), total
