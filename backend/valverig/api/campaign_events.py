"""Server-Sent Events of one campaign: its progress while it runs (the pattern of
:mod:`valverig.api.run_events`: the database is polled by one poller per campaign, shared
by all its streams; no worker lives in the service)::

    retry: 1000
    event: progress        on connect and on every change
    data: {"campaign_id", "status", "units_done", "units_total", "fraction", "elapsed_s",
           "eta_s", "chunks_done", "chunks_total", "error"}
    : keep-alive           after 15 s of silence

The stream ends after the event that shows a final status (finished, cancelled, failed).
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import anyio
from sqlalchemy.orm import Session, sessionmaker

from valverig.db import campaigns as svc
from valverig.db.models import CAMPAIGN_TERMINAL

from .event_hub import Feed, Hub, Hubs
from .run_events import KEEPALIVE_S, RETRY_MS, sse

POLL_S = 0.5


def _state(factory: sessionmaker[Session], campaign_id: int) -> dict[str, Any]:
    with factory() as session:
        return svc.row_state(session, campaign_id)


def _key(state: dict[str, Any]) -> tuple:
    # elapsed and ETA change every poll: compare on what the campaign did
    return (state["status"], state["units_done"], state["chunks_done"])


def _campaign_poller(factory: sessionmaker[Session], campaign_id: int
                     ) -> Callable[[Feed[dict[str, Any] | None]], Awaitable[bool]]:
    async def poll(feed: Feed[dict[str, Any] | None]) -> bool:
        state = await anyio.to_thread.run_sync(_state, factory, campaign_id)
        changed = feed.value is None or _key(state) != _key(feed.value)
        feed.value = state  # fresh elapsed and ETA for a stream that joins now
        if changed:
            feed.publish()
        return state["status"] in CAMPAIGN_TERMINAL

    return poll


async def campaign_events(factory: sessionmaker[Session], campaign_id: int, *,
                          is_disconnected: Callable[[], Awaitable[bool]] | None = None,
                          poll_s: float = POLL_S, keepalive_s: float = KEEPALIVE_S,
                          hub: Hub | Hubs | None = None) -> AsyncIterator[str]:
    """The campaign's progress events; one poller per campaign in ``hub`` serves every
    stream of it."""
    yield f"retry: {RETRY_MS}\n\n"
    # the hub of the loop this stream runs on (a sync route makes it in a thread)
    hub = hub.get() if isinstance(hub, Hubs) else hub or Hub()
    poll = _campaign_poller(factory, campaign_id)
    feed: Feed[dict[str, Any] | None] = hub.subscribe(("campaign", campaign_id),
                                                      lambda: None, poll, poll_s)
    sent: tuple | None = None
    seen = -1
    quiet_since = anyio.current_time()
    try:
        while True:
            if is_disconnected is not None and await is_disconnected():
                return
            await feed.wait(seen, keepalive_s - (anyio.current_time() - quiet_since))
            seen = feed.version
            state = feed.value
            if state is None or (feed.ended and state["status"] not in CAMPAIGN_TERMINAL):
                if feed.ended:  # its poller stopped before the end: a new one
                    hub.unsubscribe(feed)
                    feed = hub.subscribe(("campaign", campaign_id), lambda: None, poll, poll_s)
                    seen = -1
                    await anyio.sleep(poll_s)
                continue
            if _key(state) != sent:
                yield sse("progress", state)
                sent = _key(state)
                quiet_since = anyio.current_time()
                if state["status"] in CAMPAIGN_TERMINAL:
                    return
            elif anyio.current_time() - quiet_since >= keepalive_s:
                yield ": keep-alive\n\n"
                quiet_since = anyio.current_time()
    finally:
        hub.unsubscribe(feed)
