"""Reading a run's trace while it runs and after: channel list, time windows, chunk batches.

Readers never need the worker: every chunk is committed as it is written, so what a reader
sees is a prefix of the trace (chunks are numbered ``seq`` = 0, 1, 2, ... per run). The
channel names and units come from ``runs.trace_channels``/``trace_units`` (set when the
trace starts), else from the first chunk.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from valverig.errors import Issue

from . import tracecodec
from .errors import InvalidError, NotFoundError
from .models import Run, RunTraceChunk

TIME = "time_s"
# the unit a channel name's suffix stands for (the API names units in every field)
SUFFIX_UNITS = (("_deg_s", "deg/s"), ("_deg", "deg"), ("_nm", "N·m"), ("_bar", "bar"),
                ("_pct", "%"), ("_hz", "Hz"), ("_mm", "mm"), ("_lpm", "l/min"), ("_s", "s"))


def unit_from_name(name: str) -> str:
    """``angle_deg`` -> ``deg``, ``torque_nm`` -> ``N·m``; "" for a name without a known
    unit suffix."""
    for suffix, unit in SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return ""


@dataclass(frozen=True)
class RunState:
    """What a live viewer polls: a run's status and outcome."""

    run_id: int
    status: str
    verdict: str | None
    cancel_requested: bool
    abort_reason: str | None
    started_at: datetime | None
    finished_at: datetime | None
    # the operator prompt waited at (status waiting_for_operator), else None
    prompt_message: str | None = None
    prompt_step: int | None = None
    prompt_since: datetime | None = None
    prompt_timeout_s: float | None = None

    def prompt_json(self) -> dict[str, object] | None:
        if self.status != "waiting_for_operator" or self.prompt_message is None:
            return None
        return {"message": self.prompt_message, "step": self.prompt_step,
                "since": self.prompt_since.isoformat() if self.prompt_since else None,
                "timeout_s": self.prompt_timeout_s}

    def to_json(self) -> dict[str, object]:
        return {"run_id": self.run_id, "status": self.status, "verdict": self.verdict,
                "cancel_requested": self.cancel_requested, "abort_reason": self.abort_reason,
                "started_at": self.started_at.isoformat() if self.started_at else None,
                "finished_at": self.finished_at.isoformat() if self.finished_at else None,
                "prompt": self.prompt_json()}


@dataclass(frozen=True)
class TraceInfo:
    channels: list[str]
    units: dict[str, str]
    samples: int
    chunks: int
    last_seq: int


@dataclass(frozen=True)
class Chunk:
    seq: int
    channels: dict[str, np.ndarray]


def run_state(session: Session, run_id: int) -> RunState:
    row = session.execute(
        select(Run.id, Run.status, Run.verdict, Run.cancel_requested, Run.abort_reason,
               Run.started_at, Run.finished_at, Run.prompt_message, Run.prompt_step,
               Run.prompt_since, Run.prompt_timeout_s).where(Run.id == run_id)
    ).one_or_none()
    if row is None:
        raise NotFoundError([Issue(("run_id",), f"run {run_id} does not exist")], where="path")
    return RunState(*row)


def trace_info(session: Session, run_id: int) -> TraceInfo:
    """The trace's channels, units and size so far; 404 for an unknown run."""
    meta = session.execute(select(Run.trace_channels, Run.trace_units)
                           .where(Run.id == run_id)).one_or_none()
    if meta is None:
        raise NotFoundError([Issue(("run_id",), f"run {run_id} does not exist")], where="path")
    samples, chunks, last = session.execute(
        select(func.coalesce(func.sum(RunTraceChunk.n_samples), 0), func.count(),
               func.coalesce(func.max(RunTraceChunk.seq), -1))
        .where(RunTraceChunk.run_id == run_id)
    ).one()
    names = list(meta.trace_channels or [])
    if not names and chunks:
        first = session.scalar(select(RunTraceChunk.data).where(RunTraceChunk.run_id == run_id)
                               .order_by(RunTraceChunk.seq).limit(1))
        names = list(tracecodec.decode(first).channels) if first is not None else []
    stored = dict(meta.trace_units or {})
    units = {n: str(stored.get(n) or unit_from_name(n)) for n in names}
    return TraceInfo(channels=names, units=units, samples=int(samples), chunks=int(chunks),
                     last_seq=int(last))


def pick_channels(info: TraceInfo, requested: list[str] | None) -> list[str]:
    """``time_s`` first, then the requested channels in the order asked (all the trace's
    channels, in its order, when None); 422 naming any channel the trace does not have."""
    if not requested:
        return [TIME, *[c for c in info.channels if c != TIME]] if info.channels else []
    unknown = [c for c in requested if c not in info.channels]
    if unknown:
        have = ", ".join(info.channels) or "(none yet)"
        raise InvalidError([Issue(("channels",), f"unknown channel {c!r}; the trace has: "
                                  f"{have}") for c in unknown], where="query",
                           ctx={"choices": info.channels})
    out = [TIME]
    for c in requested:
        if c not in out:
            out.append(c)
    return out


def chunks_after(session: Session, run_id: int, *, after_seq: int = -1, limit: int = 100,
                 channels: list[str] | None = None) -> list[Chunk]:
    """Up to ``limit`` chunks with seq > ``after_seq``, in order (only ``channels``)."""
    rows = session.execute(
        select(RunTraceChunk.seq, RunTraceChunk.data)
        .where(RunTraceChunk.run_id == run_id, RunTraceChunk.seq > after_seq)
        .order_by(RunTraceChunk.seq).limit(limit)
    ).all()
    out = []
    for seq, blob in rows:
        ch = tracecodec.decode(blob).channels
        out.append(Chunk(seq, {k: ch[k] for k in channels} if channels else dict(ch)))
    return out


def read_window(session: Session, run_id: int, *, channels: list[str],
                t0_s: float | None = None, t1_s: float | None = None) -> dict[str, np.ndarray]:
    """The samples with t0_s <= time_s <= t1_s (either bound optional) of ``channels``."""
    stmt = select(RunTraceChunk.data).where(RunTraceChunk.run_id == run_id)
    if t0_s is not None:
        stmt = stmt.where(RunTraceChunk.t1_s >= t0_s)
    if t1_s is not None:
        stmt = stmt.where(RunTraceChunk.t0_s <= t1_s)
    parts = [tracecodec.decode(b) for b in session.scalars(stmt.order_by(RunTraceChunk.seq))]
    if not parts:
        return {c: np.empty(0) for c in channels}
    picked = [tracecodec.TraceChunk({c: p.channels[c] for c in channels}) for p in parts]
    joined = tracecodec.concat(picked)
    t = joined[TIME]
    mask = np.ones(len(t), dtype=bool)
    if t0_s is not None:
        mask &= t >= t0_s
    if t1_s is not None:
        mask &= t <= t1_s
    return joined if mask.all() else {k: v[mask] for k, v in joined.items()}


def iter_chunks(factory: sessionmaker[Session], run_id: int, *, channels: list[str],
                batch: int = 50) -> Iterator[Chunk]:
    """Every chunk of the run in order, read ``batch`` at a time, each batch in its own short
    session (for streaming a long trace without holding a transaction open)."""
    after = -1
    while True:
        with factory() as session:
            got = chunks_after(session, run_id, after_seq=after, limit=batch, channels=channels)
        if not got:
            return
        yield from got
        after = got[-1].seq
