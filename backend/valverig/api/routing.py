"""A JSON body parser that refuses NaN and infinities.

Python's json accepts the tokens NaN, Infinity and -Infinity; a test rig must not store
them. Every route of the API uses :class:`StrictJSONRoute`, whose request parses JSON with
those tokens refused (FastAPI turns the decode error into a 422)."""

from __future__ import annotations

import json
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import Request, Response
from fastapi.routing import APIRoute


class _NonFiniteError(ValueError):
    pass


def _refuse_constant(token: str) -> Any:
    raise _NonFiniteError(token)


def loads_strict(body: bytes | str) -> Any:
    text = body.decode("utf-8") if isinstance(body, bytes | bytearray) else body
    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except _NonFiniteError as err:
        token = str(err)
        raise json.JSONDecodeError(
            f"{token} is not a finite number; JSON numbers must be finite",
            text, max(text.find(token), 0),
        ) from None


class StrictJSONRequest(Request):
    async def json(self) -> Any:
        if not hasattr(self, "_json"):
            try:
                self._json = loads_strict(await self.body())
            except UnicodeDecodeError as err:
                raise json.JSONDecodeError("the body is not UTF-8", "", err.start) from None
        return self._json


class StrictJSONRoute(APIRoute):
    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def strict_handler(request: Request) -> Response:
            return await handler(StrictJSONRequest(request.scope, request.receive))

        return strict_handler
