"""Robustness campaigns in the database: storing a prepared one, the list, one campaign with
its progress and results, cancel.

Creating is two steps, so that the write is short (SQLite has one write lock, and every
worker's lease renewal waits for it): :func:`valverig.services.campaign_setup.prepare`
validates the request and builds the definition snapshot, reading only (a 160,000-unit
campaign takes seconds to plan); :func:`store` then inserts the one campaign row. Its
chunks are not stored up front (that took 75 s for 160,102 chunks): the compute workers make
each chunk row from the campaign's ``total_units`` and ``chunk_size`` when they claim it
(:mod:`valverig.worker.campaign_store`), so a campaign is whole from the moment its row
commits and nothing can be half-stored.
Results are assembled from the chunks that are done, so a running campaign shows its tables
filling up; a finished one keeps its summary.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, undefer

from valverig.errors import Issue
from valverig.physics import campaign as pc
from valverig.version import SOFTWARE_VERSION

from .errors import ConflictError, NotFoundError
from .models import CAMPAIGN_TERMINAL, Campaign, CampaignChunk, utcnow


@dataclass(frozen=True)
class Progress:
    units_done: int
    units_total: int
    fraction: float
    elapsed_s: float | None
    eta_s: float | None
    chunks_done: int
    chunks_total: int


@dataclass(frozen=True)
class PreparedCampaign:
    """A validated campaign, ready to store: the columns of its row."""

    description: str
    profile_id: int | None
    builtin_profile: str | None
    device_id: int | None
    job_id: int | None
    strategies: list[str]
    samples_per_row: int
    seed: int
    chunk_size: int
    total_units: int
    definition: dict[str, Any]

    @property
    def default_name(self) -> str:
        return f"robustness of {self.definition['profile']['name']}"


def planned_chunks(total_units: int, chunk_size: int) -> int:
    """How many chunks the campaign's units make (:func:`valverig.physics.campaign.chunk_plan`:
    ``chunk_size`` each, the last may be shorter)."""
    return -(-total_units // chunk_size)


def store(session: Session, prepared: PreparedCampaign, *, name: str,
          created_by: str | None) -> Campaign:
    """Insert the campaign (status queued): one row, its chunks are made as they are
    claimed. The references were checked when it was prepared; nothing is ever deleted, so
    they still exist (a retirement in between does not matter to a snapshot)."""
    p = prepared
    row = Campaign(
        name=name, description=p.description, status="queued", profile_id=p.profile_id,
        builtin_profile=p.builtin_profile, device_id=p.device_id, job_id=p.job_id,
        strategies=list(p.strategies), samples_per_row=p.samples_per_row, seed=p.seed,
        chunk_size=p.chunk_size, total_units=p.total_units, units_done=0,
        created_by=created_by, software_version=SOFTWARE_VERSION, created_at=utcnow(),
        definition=p.definition)
    session.add(row)
    session.flush()
    return row


def get(session: Session, campaign_id: int, *, full: bool = False) -> Campaign:
    stmt = select(Campaign).where(Campaign.id == campaign_id)
    if full:
        stmt = stmt.options(undefer(Campaign.definition), undefer(Campaign.nominal_traces),
                            undefer(Campaign.summary))
    row = session.scalar(stmt)
    if row is None:
        raise NotFoundError([Issue(("campaign_id",), f"campaign {campaign_id} does not exist")],
                            where="path")
    return row


def list_(session: Session, *, status: str | None = None, limit: int = 50, offset: int = 0
          ) -> tuple[list[Campaign], int]:
    q = select(Campaign)
    c = select(func.count()).select_from(Campaign)
    if status is not None:
        q = q.where(Campaign.status == status)
        c = c.where(Campaign.status == status)
    rows = list(session.scalars(q.order_by(Campaign.id.desc()).limit(limit).offset(offset)))
    return rows, int(session.scalar(c) or 0)


def cancel(session: Session, campaign_id: int) -> Campaign:
    """Cancel a queued or running campaign: its chunks not done yet are cancelled (a worker
    computing one sees it at its next lease renewal and drops it). 409 once it ended."""
    row = get(session, campaign_id)
    if row.status in CAMPAIGN_TERMINAL:
        raise ConflictError([Issue(("campaign_id",), f"campaign {campaign_id} is already "
                                   f"{row.status}")], where="path", type="campaign_ended")
    now = utcnow()
    session.execute(update(Campaign).where(Campaign.id == campaign_id,
                                           Campaign.status.in_(("queued", "running")))
                    .values(status="cancelled", cancel_requested=True, finished_at=now))
    session.execute(update(CampaignChunk)
                    .where(CampaignChunk.campaign_id == campaign_id,
                           CampaignChunk.status.in_(("queued", "running")))
                    .values(status="cancelled", lease_owner=None, lease_expires_at=None))
    session.flush()
    session.refresh(row)
    return row


def unit_results(session: Session, campaign_id: int) -> dict[int, list[Any]]:
    """Every unit result stored so far, by unit index."""
    out: dict[int, list[Any]] = {}
    for res in session.scalars(select(CampaignChunk.results)
                               .where(CampaignChunk.campaign_id == campaign_id,
                                      CampaignChunk.status == "done")):
        for r in res or []:
            out[int(r[0])] = r
    return out


def results(session: Session, row: Campaign) -> dict[str, Any]:
    """The campaign's tables: the stored summary once finished, else from the chunks done."""
    if row.summary is not None:
        return row.summary
    definition = pc.CampaignDefinition.model_validate(row.definition)
    return pc.summarise(definition, unit_results(session, row.id))


def progress(session: Session, row: Campaign, *, now: datetime | None = None) -> Progress:
    counts = dict(session.execute(
        select(CampaignChunk.status, func.count()).where(CampaignChunk.campaign_id == row.id)
        .group_by(CampaignChunk.status)).all())
    # the plan's chunks, claimed or not (a chunk's row exists once it was claimed)
    total_chunks = planned_chunks(row.total_units, row.chunk_size)
    elapsed = None
    eta = None
    if row.started_at is not None:
        end = row.finished_at or now or utcnow()
        elapsed = max((end - row.started_at).total_seconds(), 0.0)
        if row.status == "running" and row.units_done > 0:
            eta = elapsed * (row.total_units - row.units_done) / row.units_done
        elif row.status == "finished":
            eta = 0.0
    return Progress(row.units_done, row.total_units,
                    row.units_done / row.total_units if row.total_units else 1.0,
                    elapsed, eta, int(counts.get("done", 0)), total_chunks)


def row_state(session: Session, campaign_id: int) -> dict[str, Any]:
    """Status and progress as one JSON object (the SSE ``progress`` event)."""
    row = get(session, campaign_id)
    p = progress(session, row)
    return {"campaign_id": row.id, "status": row.status, "units_done": p.units_done,
            "units_total": p.units_total, "fraction": p.fraction, "elapsed_s": p.elapsed_s,
            "eta_s": p.eta_s, "chunks_done": p.chunks_done, "chunks_total": p.chunks_total,
            "error": row.error}
