"""The route class of every API route (:class:`StrictJSONRoute`): what each request goes
through before FastAPI reads its parameters.

In this order, before the body is parsed:

1. a write's body is read (bounded by the size limit: 413 ``too_large``, also for a chunked
   body without Content-Length);
2. the declared role is checked (:func:`valverig.api.security.authorize_before_body`): 401
   without valid credentials, 403 below the role, so neither a malformed body nor an id
   tells an unauthorised client anything; a sign-in (a public write) instead takes one of
   its address's unauthenticated slots and a sign-in slot (:mod:`valverig.api.admission`);
3. the query string and the path: an unknown query parameter (the accepted ones are the
   route's declared query parameters) and a NUL character in any query or path parameter
   are refused (422 naming ``["query", name]`` / ``["path", name]``);
4. the route runs within the admission limit of requests using the database (503 with
   ``Retry-After`` after a bounded wait);
5. FastAPI parses the JSON body with NaN and infinities refused, an over-long number or
   too deep a nesting a 422 too (never a generic 400);
6. the JSON body is validated in pydantic's *strict JSON mode*: a number must be a JSON
   number (``"7000"`` is refused), an integer field refuses ``true`` and ``1.0``; what JSON
   naturally carries stays accepted (an integer for a float field, ISO 8601 text for dates
   and times, strings for enumerations). Query parameters and form fields stay lax: they are
   text by nature. The route class gives FastAPI an endpoint whose body parameters carry
   that check (:mod:`valverig.api.strict_json`), so it is FastAPI's own body validation.

Only public FastAPI features are used: a route class with its own ``get_route_handler``, the
included routes as :func:`fastapi.routing.iter_route_contexts` lists them (their prefixed
paths and app dependencies), and pydantic's ``WrapValidator`` and ``TypeAdapter``.
"""

from __future__ import annotations

import json
import logging
import weakref
from collections.abc import Callable, Coroutine, Iterator
from dataclasses import dataclass
from typing import Any

from fastapi import Request, Response
from fastapi.dependencies.models import Dependant
from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute
from starlette.concurrency import run_in_threadpool
from starlette.routing import Match

from valverig.db.errors import TooLargeError

from .audit_trail import client_address
from .deps import READ_METHODS, unadopted_session
from .middleware import BodyTooLargeError
from .security import authorize_before_body, dependant_access
from .strict_json import MAX_JSON_DEPTH, strict_json_endpoint

try:  # FastAPI that includes routers lazily: the routes as included (app dependencies too)
    from fastapi.routing import iter_route_contexts
except ImportError:  # pragma: no cover - FastAPI that copies routes when including them
    iter_route_contexts = None

log = logging.getLogger("valverig.api")

NUL_MSG = "must not contain a NUL character (U+0000)"


class _NonFiniteError(ValueError):
    pass


def _refuse_constant(token: str) -> Any:
    raise _NonFiniteError(token)


def loads_strict(body: bytes | str) -> Any:
    """JSON with NaN/Infinity refused; an integer of more digits than Python converts and
    nesting beyond the interpreter's recursion limit are decode errors too (not a 400)."""
    text = body.decode("utf-8") if isinstance(body, bytes | bytearray) else body
    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except _NonFiniteError as err:
        token = str(err)
        raise json.JSONDecodeError(
            f"{token} is not a finite number; JSON numbers must be finite",
            text, max(text.find(token), 0),
        ) from None
    except json.JSONDecodeError:
        raise
    except RecursionError:
        raise json.JSONDecodeError(f"the JSON is nested too deeply (at most {MAX_JSON_DEPTH} "
                                   "levels)", text, 0) from None
    except ValueError:
        # int(str) refuses more than sys.get_int_max_str_digits() digits (4300)
        raise json.JSONDecodeError("a number has too many digits", text, 0) from None


_UNPARSED = object()


class StrictJSONRequest(Request):
    """A request whose ``json()`` is :func:`loads_strict` (FastAPI parses the body with it)."""

    _strict_json: Any = _UNPARSED

    async def json(self) -> Any:
        if self._strict_json is _UNPARSED:
            try:
                self._strict_json = loads_strict(await self.body())
            except UnicodeDecodeError as err:
                raise json.JSONDecodeError("the body is not UTF-8", "", err.start) from None
        return self._strict_json


def _dependants(dependant: Dependant) -> Iterator[Dependant]:
    yield dependant
    for d in dependant.dependencies:
        yield from _dependants(d)


# --- query string and path --------------------------------------------------------------------

def query_names(dependant: Dependant) -> frozenset[str]:
    """The query parameter names a route declares (its own and its dependencies')."""
    names: set[str] = set()
    for d in _dependants(dependant):
        for f in d.query_params:
            names.add(f.alias)  # the name FastAPI reads (the alias, if one is declared)
            va = getattr(f.field_info, "validation_alias", None)
            if isinstance(va, str):
                names.add(va)
            choices = getattr(va, "choices", None)
            if choices:
                names.update(c for c in choices if isinstance(c, str))
            model = f.field_info.annotation
            fields = getattr(model, "model_fields", None)
            if isinstance(fields, dict):  # a query parameter model: its fields are the names
                for name, info in fields.items():
                    names.add(info.alias or name)
    return frozenset(names)


def check_query_and_path(request: Request, accepted: frozenset[str], operation: str) -> None:
    """422 for an unknown query parameter or a NUL character in a query or path value."""
    errors: list[dict[str, Any]] = []
    listed = ", ".join(sorted(accepted)) if accepted else "none"
    for name in dict.fromkeys(request.query_params.keys()):
        if name not in accepted:
            errors.append({
                "type": "extra_forbidden", "loc": ("query", name), "input": None,
                "msg": f"unknown query parameter {name!r}; {operation} accepts: {listed}",
                "ctx": {"accepted": sorted(accepted)}})
        elif any("\x00" in v for v in request.query_params.getlist(name)):
            errors.append({"type": "value_error", "loc": ("query", name), "input": None,
                           "msg": f"Value error, {NUL_MSG}"})
    for name, value in request.path_params.items():
        if isinstance(value, str) and "\x00" in value:
            errors.append({"type": "value_error", "loc": ("path", name), "input": None,
                           "msg": f"Value error, {NUL_MSG}"})
    if errors:
        raise RequestValidationError(errors)


# --- the route class --------------------------------------------------------------------------

async def _read_body(request: Request) -> None:
    try:
        await request.body()
    except BodyTooLargeError as err:
        e = TooLargeError(f"the request body is larger than {err.limit} bytes")
        # the rest of the body is not read: the connection cannot carry another request
        e.headers = {"Connection": "close"}
        raise e from None


def _close(session: Any) -> None:
    try:
        session.close()
    except Exception:  # the request's own error is the one to answer
        log.warning("closing the request's session failed", exc_info=True)


@dataclass(frozen=True)
class _Operation:
    """What the route class checks of one operation as included in an app."""

    accepted: frozenset[str]  # the query parameters it declares
    access: str | None  # its declared role (api.security)
    name: str  # "GET /api/v1/runs", for messages

    @classmethod
    def of(cls, route: Any) -> _Operation:
        """``route`` as included: its path has the include's prefix, its dependant the
        app's and the include's dependencies."""
        methods = ", ".join(sorted(route.methods or ()))
        return cls(accepted=query_names(route.dependant),
                   access=dependant_access(route.dependant), name=f"{methods} {route.path}")


class StrictJSONRoute(APIRoute):
    """The API's route class: the checks of the module's docstring around FastAPI's own
    handler, and JSON bodies in strict JSON mode (:mod:`valverig.api.strict_json`)."""

    def __init__(self, path: str, endpoint: Callable[..., Any], **kwargs: Any) -> None:
        # per app (a router is included in every app the process creates; tests create
        # many): this route's operation there. Weak keys: nothing stored refers to the app
        self._operations: weakref.WeakKeyDictionary[Any, _Operation] = \
            weakref.WeakKeyDictionary()
        super().__init__(path, strict_json_endpoint(path, endpoint), **kwargs)

    def operation(self, request: Request) -> _Operation:
        """This route's operation as the request's app included it."""
        app = request.app
        known = self._operations.get(app)
        if known is not None:
            return known
        included = [rc for rc in iter_route_contexts(app.routes)
                    if rc.original_route is self] if iter_route_contexts else []
        if not included:  # FastAPI that copies routes when including them: this is the copy
            op = _Operation.of(self)
        elif len(included) == 1:
            op = _Operation.of(included[0])
        else:  # included more than once: the inclusion the request matched (not kept)
            return _Operation.of(next(
                (rc for rc in included if rc.matches(request.scope)[0] == Match.FULL),
                included[0]))
        self._operations[app] = op
        return op

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def strict_handler(request: Request) -> Response:
            req = StrictJSONRequest(request.scope, request.receive)
            admission = req.app.state.admission
            op = self.operation(req)
            try:
                if req.method not in READ_METHODS:
                    await _read_body(req)
                if op.access == "public" and req.method not in READ_METHODS:
                    # a sign-in: unauthenticated, and its password hash costs CPU
                    with admission.unauthenticated.slot(client_address(req) or "unknown"):
                        async with admission.sign_ins.slot():
                            check_query_and_path(req, op.accepted, op.name)
                            async with admission.routes.slot():
                                return await handler(req)
                await authorize_before_body(req, op.access)
                check_query_and_path(req, op.accepted, op.name)
                async with admission.routes.slot():
                    return await handler(req)
            finally:
                # a session the access check opened that no dependency took over (the
                # request failed before): rolled back and closed, off the event loop
                left = unadopted_session(req)
                if left is not None:
                    await run_in_threadpool(_close, left)

        return strict_handler
