"""Event-stream responses that hold one of their client address's stream slots
(:class:`valverig.api.admission.Admission`) from the moment they are made until they end,
however they end."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable

from fastapi import Request
from fastapi.responses import StreamingResponse
from starlette.types import Receive, Scope, Send

from .audit_trail import client_address

EVENT_STREAM_HEADERS = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}


class _SlotStreamingResponse(StreamingResponse):
    def __init__(self, content: AsyncIterator[str], *, release: Callable[[], None],
                 **kwargs: object) -> None:
        super().__init__(content, **kwargs)  # type: ignore[arg-type]
        self._release = release

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self._release()


def event_stream(request: Request, stream: AsyncIterator[str]) -> StreamingResponse:
    """``stream`` as a text/event-stream response; 429 when the client's address already has
    as many streams open as ``VALVERIG_MAX_SSE_PER_ADDRESS`` allows."""
    release = request.app.state.admission.streams.enter(client_address(request) or "unknown")
    return _SlotStreamingResponse(stream, release=release, media_type="text/event-stream",
                                  headers=EVENT_STREAM_HEADERS)
