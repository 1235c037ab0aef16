"""ASGI middleware: a request body size limit (413) that holds for chunked bodies too.

A body announced larger than the limit (Content-Length) is refused before anything reads
it. A body streamed without a length is counted while it is read: past the limit, reading
raises :class:`BodyTooLargeError`; the API's route class (``api.routing``) reads every
write's body before anything else and turns it into the same 413, and for anything else that
lets the error through this middleware answers the 413 itself."""

from __future__ import annotations

import json

from starlette.types import ASGIApp, Message, Receive, Scope, Send


class BodyTooLargeError(Exception):
    """Raised by ``receive`` once a streamed body passes ``limit`` bytes."""

    def __init__(self, limit: int) -> None:
        super().__init__(f"the request body is larger than {limit} bytes")
        self.limit = limit


def _response_413(limit: int) -> tuple[Message, Message]:
    body = json.dumps({"detail": [{
        "loc": ["body"], "msg": f"the request body is larger than {limit} bytes",
        "type": "too_large"}]}).encode()
    return (
        {"type": "http.response.start", "status": 413,
         "headers": [(b"content-type", b"application/json"),
                     (b"content-length", str(len(body)).encode()),
                     (b"connection", b"close")]},
        {"type": "http.response.body", "body": body},
    )


class BodySizeLimitMiddleware:
    """Refuse bodies over ``max_bytes``: by Content-Length before reading, and by counting
    while reading when the client streams without one."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = 0
                if declared > self.max_bytes:
                    await self._refuse(send)
                    return
        seen = 0
        started = False

        async def counting_receive() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:
                    raise BodyTooLargeError(self.max_bytes)
            return msg

        async def tracking_send(msg: Message) -> None:
            nonlocal started
            if msg["type"] == "http.response.start":
                started = True
            await send(msg)

        try:
            await self.app(scope, counting_receive, tracking_send)
        except BodyTooLargeError:
            if not started:
                await self._refuse(send)

    async def _refuse(self, send: Send) -> None:
        start, body = _response_413(self.max_bytes)
        await send(start)
        await send(body)
