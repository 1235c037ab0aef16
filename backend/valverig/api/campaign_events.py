"""Server-Sent Events of one campaign: its progress while it runs (the pattern of
:mod:`valverig.api.run_events`: the database is polled, no worker lives in the service)::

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

from .run_events import KEEPALIVE_S, RETRY_MS, sse

POLL_S = 0.5


def _state(factory: sessionmaker[Session], campaign_id: int) -> dict[str, Any]:
    with factory() as session:
        state = svc.row_state(session, campaign_id)
    # elapsed and ETA change every poll: compare on what the campaign did
    return state


async def campaign_events(factory: sessionmaker[Session], campaign_id: int, *,
                          is_disconnected: Callable[[], Awaitable[bool]] | None = None,
                          poll_s: float = POLL_S, keepalive_s: float = KEEPALIVE_S
                          ) -> AsyncIterator[str]:
    yield f"retry: {RETRY_MS}\n\n"
    sent: tuple | None = None
    quiet_since = anyio.current_time()
    while True:
        if is_disconnected is not None and await is_disconnected():
            return
        state = await anyio.to_thread.run_sync(_state, factory, campaign_id)
        key = (state["status"], state["units_done"], state["chunks_done"])
        if key != sent:
            yield sse("progress", state)
            sent = key
            quiet_since = anyio.current_time()
            if state["status"] in CAMPAIGN_TERMINAL:
                return
        elif anyio.current_time() - quiet_since >= keepalive_s:
            yield ": keep-alive\n\n"
            quiet_since = anyio.current_time()
        await anyio.sleep(poll_s)
