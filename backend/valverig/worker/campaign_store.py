"""The compute worker's side of the database: claiming campaign chunks under leases, renewing
them, storing their results exactly once.

Leases work as for runs (:mod:`valverig.db.leases`): ``campaign_chunks.lease_owner`` and
``lease_expires_at``, set and judged on the database's clock. A chunk is claimable when it is
queued, or running under a lease that expired (its worker died: the chunk is requeued by
being claimed again, ``attempts`` + 1). Claiming, per backend, in one writing transaction:

* PostgreSQL: the oldest claimable chunk of a live campaign is selected ``FOR UPDATE SKIP
  LOCKED`` (concurrent claims take different chunks), then updated under the same condition;
* SQLite: the transaction begins ``IMMEDIATE`` (the one write lock), then the same statements.

A chunk's results are stored by :meth:`CampaignStore.complete` only while this worker still
holds the chunk (``status = 'running' AND lease_owner = me``): a worker whose lease expired
and whose chunk another worker took finds its update refused, so no unit is counted twice.
The worker that stores the last chunk finishes the campaign and keeps its summary.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import Engine, and_, func, or_, select, update
from sqlalchemy.orm import Session, undefer

from valverig.db import leases
from valverig.db.models import Campaign, CampaignChunk
from valverig.db.session import make_sessionmaker, transaction
from valverig.physics import campaign as pc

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

    def _claimable(self) -> Any:
        d = self._dialect
        return or_(CampaignChunk.status == "queued",
                   and_(CampaignChunk.status == "running",
                        CampaignChunk.lease_expires_at.is_not(None),
                        CampaignChunk.lease_expires_at < leases.db_now(d),
                        leases.settled_since_restart(d, leases.REAP_GRACE_S)))

    def claim(self) -> ClaimedChunk | None:
        """The oldest claimable chunk of the oldest live campaign, now running under this
        worker's lease; None when there is none."""
        d = self._dialect
        with transaction(self._factory) as s:
            row = s.execute(
                select(CampaignChunk.id, CampaignChunk.campaign_id, CampaignChunk.seq,
                       CampaignChunk.start_unit, CampaignChunk.stop_unit,
                       CampaignChunk.attempts)
                .join(Campaign, Campaign.id == CampaignChunk.campaign_id)
                .where(self._claimable(), Campaign.status.in_(LIVE),
                       Campaign.cancel_requested.is_(False))
                .order_by(CampaignChunk.campaign_id, CampaignChunk.seq)
                .limit(1)
                .with_for_update(skip_locked=True, of=CampaignChunk)
            ).one_or_none()
            if row is None:
                return None
            done = s.execute(
                update(CampaignChunk)
                .where(CampaignChunk.id == row.id, self._claimable())
                .values(status="running", lease_owner=self.worker_id,
                        lease_expires_at=leases.db_now(d, self.lease_s),
                        attempts=CampaignChunk.attempts + 1)
            ).rowcount
            if not done:
                return None
            s.execute(update(Campaign).where(Campaign.id == row.campaign_id,
                                             Campaign.status == "queued")
                      .values(status="running", started_at=leases.db_now(d)))
            definition = self._definition(s, row.campaign_id)
            has_traces = s.scalar(select(Campaign.nominal_traces.is_not(None))
                                  .where(Campaign.id == row.campaign_id))
            return ClaimedChunk(row.id, row.campaign_id, row.seq, row.start_unit,
                                row.stop_unit, row.attempts + 1, definition,
                                not has_traces and row.seq == 0)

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
        with transaction(self._factory) as s:
            s.execute(update(CampaignChunk)
                      .where(CampaignChunk.id.in_(chunk_ids), CampaignChunk.status == "running",
                             CampaignChunk.lease_owner == self.worker_id)
                      .values(lease_expires_at=leases.db_now(d, self.lease_s)))
            return set(s.scalars(select(CampaignChunk.id).where(
                CampaignChunk.id.in_(chunk_ids), CampaignChunk.status == "running",
                CampaignChunk.lease_owner == self.worker_id)))

    def store_traces(self, campaign_id: int, traces: dict[str, Any]) -> None:
        with transaction(self._factory) as s:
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
        with transaction(self._factory) as s:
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
            live = s.execute(update(Campaign)
                             .where(Campaign.id == chunk.campaign_id,
                                    Campaign.status.in_(LIVE))
                             .values(units_done=Campaign.units_done + n)).rowcount
            if not live:
                # the campaign ended meanwhile (cancelled or failed): keep nothing of it
                s.rollback()
                return False
            left = s.scalar(select(func.count()).select_from(CampaignChunk).where(
                CampaignChunk.campaign_id == chunk.campaign_id, CampaignChunk.status != "done"))
            if left == 0:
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
        with transaction(self._factory) as s:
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
        with transaction(self._factory) as s:
            s.execute(update(CampaignChunk)
                      .where(CampaignChunk.id.in_(chunk_ids), CampaignChunk.status == "running",
                             CampaignChunk.lease_owner == self.worker_id)
                      .values(status="queued", lease_owner=None, lease_expires_at=None))
