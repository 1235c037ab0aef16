"""Server-Sent Events of one run: its status and its samples while it runs.

The database is polled (every ``poll_s``, 0.05 s: at most 20 sample events a second), so the
stream needs no worker in the service's process; one poller per run serves every stream of
it (:mod:`valverig.api.event_hub`): the streams of a viewer who is caught up take the new
chunks from memory, and only a stream behind the poller (resuming far back, or the rest of
a finished run) reads chunks itself. Events::

    retry: 1000                                   (once: reconnect after 1 s)

    event: status                                 on connect and on every change
    data: {"run_id", "status", "verdict", "cancel_requested", "abort_reason",
           "started_at", "finished_at", "prompt"}   (prompt: {message, step, since,
                                                     timeout_s} while the run waits for
                                                     the operator, else null)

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
from collections import deque
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field

import anyio
import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from valverig.db import rundata
from valverig.db.models import TERMINAL_STATUSES

from .event_hub import Feed, Hub, Hubs

POLL_S = 0.05
KEEPALIVE_S = 15.0
RETRY_MS = 1000
MAX_CHUNKS_PER_EVENT = 50
# the chunks a run's feed keeps for its streams: 60 s of trace at the writer's 0.1 s chunks
FEED_CHUNKS = 600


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


@dataclass(frozen=True)
class EncodedChunk:
    """A trace chunk as the text of its values per channel (``1.5,2.0,null``): encoded once,
    in the thread that read it, and shared by every stream that sends it (the event loop
    only joins text)."""

    seq: int
    values: dict[str, str]


def _encode(chunk: rundata.Chunk) -> EncodedChunk:
    return EncodedChunk(chunk.seq, {
        n: json.dumps(json_values(v), separators=(",", ":"), allow_nan=False)[1:-1]
        for n, v in chunk.channels.items()})


@dataclass
class _Poll:
    state: rundata.RunState
    info: rundata.TraceInfo | None
    chunks: list[EncodedChunk]


def _poll(factory: sessionmaker[Session], run_id: int, after: int, want_info: bool) -> _Poll:
    with factory() as session:
        # the status first: if it is terminal, the chunks read after it are the whole trace
        state = rundata.run_state(session, run_id)
        info = rundata.trace_info(session, run_id) if want_info else None
        chunks = rundata.chunks_after(session, run_id, after_seq=after,
                                      limit=MAX_CHUNKS_PER_EVENT)
    return _Poll(state, info, [_encode(c) for c in chunks])


def _start(factory: sessionmaker[Session], run_id: int) -> tuple[rundata.RunState, int]:
    """A new feed's state and where it starts keeping chunks (the last one stored: the
    streams read what came before themselves)."""
    with factory() as session:
        state = rundata.run_state(session, run_id)
        info = rundata.trace_info(session, run_id)
    return state, info.last_seq


def _gap_free(chunks: list[EncodedChunk], after: int) -> list[EncodedChunk]:
    out = []
    for c in chunks:
        if c.seq != after + 1:
            break
        out.append(c)
        after = c.seq
    return out


def _samples_event(chunks: list[EncodedChunk]) -> str:
    """One ``samples`` event of consecutive chunks (the format of :func:`sse`)."""
    names = list(chunks[0].values)
    channels = ",".join(
        json.dumps(n) + ":[" + ",".join(c.values[n] for c in chunks if c.values[n]) + "]"
        for n in names)
    return (f"event: samples\nid: {chunks[-1].seq}\ndata: "
            f'{{"seq_from":{chunks[0].seq},"seq_to":{chunks[-1].seq},"channels":{{{channels}}}}}'
            "\n\n")


@dataclass
class RunView:
    """What a run's feed knows: its state, its channels once known, and the gap-free run of
    chunks after ``first - 1`` up to ``last`` (the newest ones, at most FEED_CHUNKS)."""

    state: rundata.RunState | None = None
    info: rundata.TraceInfo | None = None
    last: int | None = None  # the newest chunk seq read gap-free (None: not started)
    chunks: deque[EncodedChunk] = field(default_factory=lambda: deque(maxlen=FEED_CHUNKS))

    def after(self, seq: int) -> list[EncodedChunk] | None:
        """The kept chunks after ``seq`` (at most MAX_CHUNKS_PER_EVENT), or None when the
        feed does not hold the one right after it."""
        if self.last is None:
            return None
        if seq >= self.last:
            return []
        if not self.chunks or self.chunks[0].seq > seq + 1:
            return None
        start = seq + 1 - self.chunks[0].seq
        return [self.chunks[i] for i in range(start, min(len(self.chunks),
                                                          start + MAX_CHUNKS_PER_EVENT))]


def _run_poller(factory: sessionmaker[Session], run_id: int
                ) -> Callable[[Feed[RunView]], Awaitable[bool]]:
    async def poll(feed: Feed[RunView]) -> bool:
        view = feed.value
        if view.last is None:
            view.state, view.last = await anyio.to_thread.run_sync(_start, factory, run_id)
            feed.publish()
            return view.state.status in TERMINAL_STATUSES
        changed = False
        while True:
            want_info = view.info is None or not view.info.channels
            p = await anyio.to_thread.run_sync(_poll, factory, run_id, view.last, want_info)
            if p.state != view.state:
                view.state, changed = p.state, True
            if want_info and p.info is not None and p.info.channels:
                view.info, changed = p.info, True
            fresh = _gap_free(p.chunks, view.last)
            if fresh:
                view.chunks.extend(fresh)
                view.last, changed = fresh[-1].seq, True
            if len(fresh) < MAX_CHUNKS_PER_EVENT or p.state.status in TERMINAL_STATUSES:
                break
        if changed:
            feed.publish()
        return view.state.status in TERMINAL_STATUSES

    return poll


async def run_events(factory: sessionmaker[Session], run_id: int, *, after_seq: int = -1,
                     is_disconnected: Callable[[], Awaitable[bool]] | None = None,
                     poll_s: float = POLL_S, keepalive_s: float = KEEPALIVE_S,
                     hub: Hub | Hubs | None = None) -> AsyncIterator[str]:
    """The event stream of the run, resuming after chunk ``after_seq`` (-1: from the
    start). The database is read in a worker thread, never on the event loop; the run's one
    poller in ``hub`` serves this stream with its other streams."""
    yield f"retry: {RETRY_MS}\n\n"
    # the hub of the loop this stream runs on (a sync route makes it in a thread)
    hub = hub.get() if isinstance(hub, Hubs) else hub or Hub()
    poll = _run_poller(factory, run_id)
    feed = hub.subscribe(("run", run_id), RunView, poll, poll_s)
    last = after_seq
    sent_state: rundata.RunState | None = None
    sent_channels = False
    quiet_since = anyio.current_time()
    seen = -1
    behind = False
    try:
        while True:
            if is_disconnected is not None and await is_disconnected():
                return
            if not behind:
                await feed.wait(seen, keepalive_s - (anyio.current_time() - quiet_since))
            seen = feed.version
            view = feed.value
            terminal = view.state is not None and view.state.status in TERMINAL_STATUSES
            if feed.ended and not terminal:
                # its poller stopped without seeing the end (it had failed before its first
                # poll): a new feed
                hub.unsubscribe(feed)
                feed = hub.subscribe(("run", run_id), RunView, poll, poll_s)
                seen = -1
                await anyio.sleep(poll_s)
                continue
            if view.state is None:  # the feed's first poll is still to come
                continue
            if terminal:
                # the rest of the trace (gaps and all: nothing more will come), then the end
                async for event in _rest(factory, run_id, hub, last, sent_channels):
                    yield event
                return
            out: list[str] = []
            if view.state != sent_state:
                out.append(sse("status", view.state.to_json()))
                sent_state = view.state
            if not sent_channels and view.info is not None and view.info.channels:
                out.append(sse("channels", {"channels": view.info.channels,
                                            "units": view.info.units}))
                sent_channels = True
            chunks = view.after(last)
            behind = False
            if chunks is None:  # before what the feed keeps: read it (with whoever else
                # needs the same chunks now)
                p = await _read(hub, factory, run_id, last, not sent_channels)
                if not sent_channels and p.info is not None and p.info.channels:
                    out.append(sse("channels", {"channels": p.info.channels,
                                                "units": p.info.units}))
                    sent_channels = True
                chunks = _gap_free(p.chunks, last)
                # a full batch: read on at once; else wait for the feed to move
                behind = len(chunks) == MAX_CHUNKS_PER_EVENT
            if chunks:
                out.append(_samples_event(chunks))
                last = chunks[-1].seq
                behind = behind or bool(view.after(last))
            for event in out:
                yield event
            now = anyio.current_time()
            if out:
                quiet_since = now
            elif now - quiet_since >= keepalive_s:
                yield ": keep-alive\n\n"
                quiet_since = now
    finally:
        hub.unsubscribe(feed)


async def _read(hub: Hub, factory: sessionmaker[Session], run_id: int, last: int,
                want_info: bool) -> _Poll:
    """The run's state, (``want_info``) trace info, and the chunks after ``last``, read once
    for every stream that needs them now; a full batch of chunks is kept (stored chunks
    never change)."""
    def read() -> Awaitable[_Poll]:
        return anyio.to_thread.run_sync(_poll, factory, run_id, last, want_info)

    return await hub.shared_read(("run-chunks", run_id, last, want_info), read,
                                 lambda p: len(p.chunks) == MAX_CHUNKS_PER_EVENT
                                 and len(_gap_free(p.chunks, last)) == MAX_CHUNKS_PER_EVENT)


async def _rest(factory: sessionmaker[Session], run_id: int, hub: Hub, last: int,
                sent_channels: bool) -> AsyncIterator[str]:
    """After the run has ended: the chunks after ``last``, then the final status."""
    while True:
        p = await _read(hub, factory, run_id, last, not sent_channels)
        if not sent_channels and p.info is not None and p.info.channels:
            yield sse("channels", {"channels": p.info.channels, "units": p.info.units})
            sent_channels = True
        if p.chunks:
            yield _samples_event(p.chunks)
            last = p.chunks[-1].seq
        if len(p.chunks) < MAX_CHUNKS_PER_EVENT:
            if p.state.status not in TERMINAL_STATUSES:
                # a read shared with a stream that started it before the end: the chunks
                # may not all be there; read again (the end is stored before its status)
                continue
            yield sse("status", p.state.to_json())
            return
