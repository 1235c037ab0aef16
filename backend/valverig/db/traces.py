"""A run's trace: chunks of samples, tracecodec-encoded, keyed by (run_id, seq)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sqlalchemy import func, insert, select
from sqlalchemy.orm import Session

from . import tracecodec
from .models import RunTraceChunk, utcnow


def append_chunk(session: Session, *, run_id: int, seq: int,
                 channels: Mapping[str, np.ndarray],
                 dtypes: Mapping[str, str] | None = None) -> RunTraceChunk:
    """Store one chunk; ``time_s`` (if present) gives its time span."""
    data = tracecodec.encode(channels, dtypes=dtypes)
    t = np.asarray(channels.get("time_s", []), dtype=float)
    n = len(next(iter(channels.values()))) if channels else 0
    row = RunTraceChunk(run_id=run_id, seq=seq, n_samples=n, data=data,
                        t0_s=float(t[0]) if len(t) else 0.0,
                        t1_s=float(t[-1]) if len(t) else 0.0)
    session.add(row)
    session.flush()
    return row


def chunk_row(*, run_id: int, seq: int, channels: Mapping[str, np.ndarray],
              dtypes: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The column values of one chunk (for a bulk insert)."""
    t = np.asarray(channels.get("time_s", []), dtype=float)
    n = len(next(iter(channels.values()))) if channels else 0
    return {"run_id": run_id, "seq": seq, "n_samples": n,
            "data": tracecodec.encode(channels, dtypes=dtypes),
            "t0_s": float(t[0]) if len(t) else 0.0, "t1_s": float(t[-1]) if len(t) else 0.0,
            "created_at": utcnow()}


def append_chunks(session: Session, *, run_id: int,
                  chunks: Sequence[tuple[int, Mapping[str, np.ndarray]]]) -> int:
    """Store several ``(seq, channels)`` chunks in one multi-row insert; the samples stored."""
    if not chunks:
        return 0
    rows = [chunk_row(run_id=run_id, seq=seq, channels=ch) for seq, ch in chunks]
    session.execute(insert(RunTraceChunk), rows)
    return sum(int(r["n_samples"]) for r in rows)


def last_seq(session: Session, *, run_id: int) -> int:
    """The highest stored seq of the run's trace, -1 when it has none."""
    value = session.scalar(select(func.max(RunTraceChunk.seq))
                           .where(RunTraceChunk.run_id == run_id))
    return -1 if value is None else int(value)


def read_trace(session: Session, *, run_id: int, after_seq: int = -1) -> dict[str, np.ndarray]:
    """The run's chunks after ``after_seq``, joined in order."""
    blobs = session.scalars(
        select(RunTraceChunk.data)
        .where(RunTraceChunk.run_id == run_id, RunTraceChunk.seq > after_seq)
        .order_by(RunTraceChunk.seq)
    )
    return tracecodec.concat([tracecodec.decode(b) for b in blobs])
