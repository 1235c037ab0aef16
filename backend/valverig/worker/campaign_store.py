"""The compute worker's side of the database: claiming campaign chunks under leases, renewing
them, storing their results exactly once.

Leases work as for runs (:mod:`valverig.db.leases`): ``campaign_chunks.lease_owner`` and
``lease_expires_at``, set and judged on the database's clock. A chunk row is made when the
chunk is first claimed: a campaign is stored as one row, and its plan (``total_units`` in
ranges of ``chunk_size``, :func:`valverig.physics.campaign.chunk_plan`) says which chunks
are still to make; ``max(seq) + 1`` of its rows is the next. A stored chunk is claimable when
it is queued (given back) or running under a lease that expired (its worker died: the chunk
is claimed again, ``attempts`` + 1); not while this worker's own writes were just delayed
or refused (:class:`~valverig.worker.reaper.WriteStalls`: the chunk's worker could not
renew either). Of the oldest live campaign, a claimable stored chunk comes before a new
one. Claiming, per backend, in one writing transaction:

* PostgreSQL: the oldest claimable chunk of a live campaign is selected ``FOR UPDATE SKIP
  LOCKED`` (concurrent claims take different chunks), then updated under the same condition;
  a new chunk is made under a ``FOR UPDATE`` lock of its campaign's row (claims of one
  campaign make its chunks one at a time; the unique ``(campaign_id, seq)`` backs that up);
* SQLite: the transaction begins ``IMMEDIATE`` (the one write lock), then the same statements.

A chunk's results are stored by :meth:`CampaignStore.complete` only while this worker still
holds the chunk (``status = 'running' AND lease_owner = me``): a worker whose lease expired
and whose chunk another worker took finds its update refused, so no unit is counted twice.
The worker whose chunk completes the campaign's units finishes it and keeps its summary.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import ColumnElement, Engine, and_, func, insert, or_, select, update
from sqlalchemy.orm import Session, undefer

from valverig.db import leases
from valverig.db.models import Campaign, CampaignChunk
from valverig.db.session import make_sessionmaker
from valverig.physics import campaign as pc

from .reaper import WriteStalls
from .store import _finite_json

LIVE = ("queued", "running")


@dataclass(frozen=True)
class ClaimedChunk:
    chunk_id: int
    campaign_id: int
    seq: int
    start: int
    stop: int
    attempt: int
    definition: dict[str, Any]
    needs_traces: bool  # the campaign's nominal traces are not stored yet


class CampaignStore:
    """The database side of one compute worker (``worker_id``); a Session per call."""

    def __init__(self, engine: Engine, *, worker_id: str, lease_s: float = 10.0) -> None:
        if not lease_s > 0:
            raise ValueError(f"lease_s must be positive, got {lease_s}")
        self.engine = engine
        self.worker_id = worker_id
        self.lease_s = float(lease_s)
        self._factory = make_sessionmaker(engine)
        self._dialect = engine.dialect.name
        self._definitions: dict[int, dict[str, Any]] = {}
        self.stalls = WriteStalls()

    def _claimable(self, *, take_over: bool = True) -> ColumnElement[bool]:
        d = self._dialect
        if not take_over:
            return CampaignChunk.status == "queued"
        return or_(CampaignChunk.status == "queued",
                   and_(CampaignChunk.status == "running",
                        CampaignChunk.lease_expires_at.is_not(None),
                        CampaignChunk.lease_expires_at < leases.db_now(d),
                        leases.settled_since_restart(d, leases.REAP_GRACE_S)))

    @staticmethod
    def _next_seq() -> ColumnElement[int]:
        """SQL: the seq of the campaign's next chunk to make (its rows are 0 .. max)."""
        return func.coalesce(
            select(func.max(CampaignChunk.seq) + 1)
            .where(CampaignChunk.campaign_id == Campaign.id).scalar_subquery(), 0)

    def claim(self) -> ClaimedChunk | None:
        """The oldest claimable chunk of the oldest live campaign (a stored one, else the
        next of its plan, made now), running under this worker's lease; None when there is
        none."""
        live = (Campaign.status.in_(LIVE), Campaign.cancel_requested.is_(False))
        with self.stalls.write(self._factory) as s:
            take_over = not self.stalls.recent()
            row = s.execute(
                select(CampaignChunk.id, CampaignChunk.campaign_id, CampaignChunk.seq,
                       CampaignChunk.start_unit, CampaignChunk.stop_unit,
                       CampaignChunk.attempts)
                .join(Campaign, Campaign.id == CampaignChunk.campaign_id)
                .where(self._claimable(take_over=take_over), *live)
                .order_by(CampaignChunk.campaign_id, CampaignChunk.seq)
                .limit(1)
                .with_for_update(skip_locked=True, of=CampaignChunk)
            ).one_or_none()
            fresh = s.scalar(
                select(Campaign.id).where(
                    *live, self._next_seq() * Campaign.chunk_size < Campaign.total_units)
                .order_by(Campaign.id).limit(1))
            if row is not None and (fresh is None or row.campaign_id <= fresh):
                return self._take(s, row, take_over=take_over)
            if fresh is not None:
                return self._make(s, fresh)
            return None

    def _take(self, s: Session, row: Any, *, take_over: bool) -> ClaimedChunk | None:
        d = self._dialect
        done = s.execute(
            update(CampaignChunk)
            .where(CampaignChunk.id == row.id, self._claimable(take_over=take_over))
            .values(status="running", lease_owner=self.worker_id,
                    lease_expires_at=leases.db_now(d, self.lease_s),
                    attempts=CampaignChunk.attempts + 1)
        ).rowcount
        if not done:
            return None
        return self._claimed(s, row.id, row.campaign_id, row.seq, row.start_unit,
                             row.stop_unit, row.attempts + 1)

    def _make(self, s: Session, campaign_id: int) -> ClaimedChunk | None:
        """Make and take the campaign's next chunk of its plan, under its row's lock."""
        d = self._dialect
        plan = s.execute(
            select(Campaign.total_units, Campaign.chunk_size)
            .where(Campaign.id == campaign_id, Campaign.status.in_(LIVE),
                   Campaign.cancel_requested.is_(False))
            .with_for_update()
        ).one_or_none()
        if plan is None:  # cancelled or failed meanwhile
            return None
        # a statement of its own, after the lock: on PostgreSQL it then sees the chunk that
        # a claim holding the lock before made (the locking one's snapshot would not)
        seq = s.scalar(select(func.coalesce(func.max(CampaignChunk.seq) + 1, 0))
                       .where(CampaignChunk.campaign_id == campaign_id))
        start = seq * plan.chunk_size
        if start >= plan.total_units:  # another claim made the last one meanwhile
            return None
        stop = min(start + plan.chunk_size, plan.total_units)
        chunk_id = s.execute(
            insert(CampaignChunk).values(
                campaign_id=campaign_id, seq=seq, start_unit=start, stop_unit=stop,
                status="running", attempts=1, lease_owner=self.worker_id,
                lease_expires_at=leases.db_now(d, self.lease_s))
            .returning(CampaignChunk.id)).scalar_one()
        return self._claimed(s, chunk_id, campaign_id, seq, start, stop, 1)

    def _claimed(self, s: Session, chunk_id: int, campaign_id: int, seq: int, start: int,
                 stop: int, attempt: int) -> ClaimedChunk:
        s.execute(update(Campaign).where(Campaign.id == campaign_id,
                                         Campaign.status == "queued")
                  .values(status="running", started_at=leases.db_now(self._dialect)))
        definition = self._definition(s, campaign_id)
        has_traces = s.scalar(select(Campaign.nominal_traces.is_not(None))
                              .where(Campaign.id == campaign_id))
        return ClaimedChunk(chunk_id, campaign_id, seq, start, stop, attempt, definition,
                            not has_traces and seq == 0)

    def _definition(self, s: Session, campaign_id: int) -> dict[str, Any]:
        if campaign_id not in self._definitions:
            self._definitions[campaign_id] = s.scalar(
                select(Campaign).where(Campaign.id == campaign_id)
                .options(undefer(Campaign.definition))).definition
        return self._definitions[campaign_id]

    def renew(self, chunk_ids: list[int]) -> set[int]:
        """Renew the leases of these chunks; the ids still held (a chunk of a cancelled or
        failed campaign, or one taken over after an expired lease, is no longer held)."""
        if not chunk_ids:
            return set()
        d = self._dialect
        with self.stalls.write(self._factory) as s:
            s.execute(update(CampaignChunk)
                      .where(CampaignChunk.id.in_(chunk_ids), CampaignChunk.status == "running",
                             CampaignChunk.lease_owner == self.worker_id)
                      .values(lease_expires_at=leases.db_now(d, self.lease_s)))
            return set(s.scalars(select(CampaignChunk.id).where(
                CampaignChunk.id.in_(chunk_ids), CampaignChunk.status == "running",
                CampaignChunk.lease_owner == self.worker_id)))

    def store_traces(self, campaign_id: int, traces: dict[str, Any]) -> None:
        with self.stalls.write(self._factory) as s:
            s.execute(update(Campaign).where(Campaign.id == campaign_id,
                                             Campaign.nominal_traces.is_(None))
                      .values(nominal_traces=_finite_json(traces)))

    def complete(self, chunk: ClaimedChunk, results: list[list[Any]], *, wall_s: float
                 ) -> bool:
        """Store the chunk's results if this worker still holds it; count its units; finish
        the campaign with its summary when it was the last chunk. False: refused (lease lost,
        campaign cancelled), nothing stored."""
        n = chunk.stop - chunk.start
        if len(results) != n or [r[0] for r in results] != list(range(chunk.start, chunk.stop)):
            raise ValueError(f"chunk {chunk.chunk_id}: results do not cover units "
                             f"{chunk.start}..{chunk.stop - 1}")
        d = self._dialect
        with self.stalls.write(self._factory) as s:
            ok = s.execute(
                update(CampaignChunk)
                .where(CampaignChunk.id == chunk.chunk_id, CampaignChunk.status == "running",
                       CampaignChunk.lease_owner == self.worker_id)
                .values(status="done", results=_finite_json(results), lease_owner=None,
                        lease_expires_at=None, done_by=self.worker_id, wall_s=wall_s,
                        finished_at=leases.db_now(d))
            ).rowcount
            if not ok:
                return False
            counted = s.execute(update(Campaign)
                                .where(Campaign.id == chunk.campaign_id,
                                       Campaign.status.in_(LIVE))
                                .values(units_done=Campaign.units_done + n)
                                .returning(Campaign.units_done, Campaign.total_units)
                                ).one_or_none()
            if counted is None:
                # the campaign ended meanwhile (cancelled or failed): keep nothing of it
                s.rollback()
                return False
            # each unit is counted once (a chunk is stored once), so this is the last chunk;
            # chunks not made yet are no "not done" rows to count
            if counted.units_done == counted.total_units:
                self._finish(s, chunk.campaign_id)
            return True

    def _finish(self, s: Session, campaign_id: int) -> None:
        from valverig.db.campaigns import unit_results

        definition = pc.CampaignDefinition.model_validate(self._definition(s, campaign_id))
        summary = pc.summarise(definition, unit_results(s, campaign_id))
        s.execute(update(Campaign).where(Campaign.id == campaign_id)
                  .values(status="finished", finished_at=leases.db_now(self._dialect),
                          summary=_finite_json(summary)))

    def fail(self, chunk: ClaimedChunk, error: str) -> None:
        """A chunk that cannot be computed (not a lost worker: an error of the definition or
        the model) fails its campaign; its other chunks are cancelled."""
        d = self._dialect
        with self.stalls.write(self._factory) as s:
            s.execute(update(Campaign).where(Campaign.id == chunk.campaign_id,
                                             Campaign.status.in_(LIVE))
                      .values(status="failed", error=error[:2000],
                              finished_at=leases.db_now(d)))
            s.execute(update(CampaignChunk)
                      .where(CampaignChunk.campaign_id == chunk.campaign_id,
                             CampaignChunk.status.in_(LIVE))
                      .values(status="cancelled", lease_owner=None, lease_expires_at=None))

    def release(self, chunk_ids: list[int]) -> None:
        """Give chunks back on a clean exit (queued again at once, no lease to wait for)."""
        if not chunk_ids:
            return
        with self.stalls.write(self._factory) as s:
            s.execute(update(CampaignChunk)
                      .where(CampaignChunk.id.in_(chunk_ids), CampaignChunk.status == "running",
                             CampaignChunk.lease_owner == self.worker_id)
                      .values(status="queued", lease_owner=None, lease_expires_at=None))
