"""Server-Sent Events of one run: its status and its samples while it runs.

The stream polls the database (every ``poll_s``, 0.05 s: at most 20 sample events a second),
so it needs no worker in the service's process. Events::

    retry: 1000                                   (once: reconnect after 1 s)

    event: status                                 on connect and on every change
    data: {"run_id", "status", "verdict", "cancel_requested", "abort_reason",
           "started_at", "finished_at"}

    event: channels                               once the trace's channels are known
    data: {"channels": [...], "units": {...}}

    event: samples                                new trace chunks, in order
    id: <seq_to>
    data: {"seq_from", "seq_to", "channels": {name: [...]}}

    : keep-alive                                  a comment after 15 s of silence

Only ``samples`` events carry an ``id:``: the last chunk seq they contain. ``status`` and
``channels`` events carry none, so a browser's last event id (which only an ``id:`` field
changes) always names the last chunk received. A client that reconnects with
``Last-Event-ID: N`` gets the status again and the samples from chunk N + 1 on: nothing is
missed and nothing repeated. While the run runs, samples are sent only as a gap-free
sequence of chunks. When the run has ended, the rest of the trace follows, then a final
status event, and the stream ends.
"""

from __future__ import annotations

import json
import math
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass

import anyio
import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from valverig.db import rundata
from valverig.db.models import TERMINAL_STATUSES

POLL_S = 0.05
KEEPALIVE_S = 15.0
RETRY_MS = 1000
MAX_CHUNKS_PER_EVENT = 50


def sse(event: str, data: object, *, id: int | None = None) -> str:
    """One event in the text/event-stream format (the JSON is one line)."""
    head = f"event: {event}\n" + (f"id: {id}\n" if id is not None else "")
    return head + "data: " + json.dumps(data, separators=(",", ":"), allow_nan=False) + "\n\n"


def json_values(a: np.ndarray) -> list[float | None]:
    """The array as JSON numbers; NaN and infinities (which JSON lacks) as null."""
    values = a.tolist()
    if not np.isfinite(a).all():
        values = [v if math.isfinite(v) else None for v in values]
    return values


@dataclass
class _Poll:
    state: rundata.RunState
    info: rundata.TraceInfo | None
    chunks: list[rundata.Chunk]


def _poll(factory: sessionmaker[Session], run_id: int, after: int, want_info: bool) -> _Poll:
    with factory() as session:
        # the status first: if it is terminal, the chunks read after it are the whole trace
        state = rundata.run_state(session, run_id)
        info = rundata.trace_info(session, run_id) if want_info else None
        chunks = rundata.chunks_after(session, run_id, after_seq=after,
                                      limit=MAX_CHUNKS_PER_EVENT)
    return _Poll(state, info, chunks)


def _gap_free(chunks: list[rundata.Chunk], after: int) -> list[rundata.Chunk]:
    out = []
    for c in chunks:
        if c.seq != after + 1:
            break
        out.append(c)
        after = c.seq
    return out


def _samples_event(chunks: list[rundata.Chunk]) -> str:
    names = list(chunks[0].channels)
    joined = {n: np.concatenate([c.channels[n] for c in chunks]) for n in names}
    data = {"seq_from": chunks[0].seq, "seq_to": chunks[-1].seq,
            "channels": {n: json_values(v) for n, v in joined.items()}}
    return sse("samples", data, id=chunks[-1].seq)


async def run_events(factory: sessionmaker[Session], run_id: int, *, after_seq: int = -1,
                     is_disconnected: Callable[[], Awaitable[bool]] | None = None,
                     poll_s: float = POLL_S, keepalive_s: float = KEEPALIVE_S
                     ) -> AsyncIterator[str]:
    """The event stream of the run, resuming after chunk ``after_seq`` (-1: from the
    start). The database is read in a worker thread, never on the event loop."""
    yield f"retry: {RETRY_MS}\n\n"
    last = after_seq
    sent_state: rundata.RunState | None = None
    sent_channels = False
    quiet_since = anyio.current_time()
    while True:
        if is_disconnected is not None and await is_disconnected():
            return
        p = await anyio.to_thread.run_sync(_poll, factory, run_id, last, not sent_channels)
        terminal = p.state.status in TERMINAL_STATUSES
        out: list[str] = []
        if p.state != sent_state and not terminal:
            out.append(sse("status", p.state.to_json()))
            sent_state = p.state
        if p.info is not None and p.info.channels:
            out.append(sse("channels", {"channels": p.info.channels, "units": p.info.units}))
            sent_channels = True
        chunks = p.chunks if terminal else _gap_free(p.chunks, last)
        if chunks:
            out.append(_samples_event(chunks))
            last = chunks[-1].seq
        more = len(p.chunks) == MAX_CHUNKS_PER_EVENT and bool(chunks)
        if terminal and not more:
            out.append(sse("status", p.state.to_json()))
            for event in out:
                yield event
            return
        for event in out:
            yield event
        now = anyio.current_time()
        if out:
            quiet_since = now
        elif now - quiet_since >= keepalive_s:
            yield ": keep-alive\n\n"
            quiet_since = now
        if not more:
            await anyio.sleep(poll_s)
