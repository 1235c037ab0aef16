"""Error responses. Every 4xx answers ``{"detail": [{loc, msg, type, ...}]}`` (FastAPI's
shape); CSV issues add ``line`` and ``column``. That includes what Starlette and FastAPI
answer themselves (an unknown path, a method not allowed, a body that cannot be parsed): an
HTTP exception's text detail becomes one item with a ``loc``. One documented catch-all turns
anything unexpected into a logged JSON 500 without a traceback (the security headers are
added around it too: see ``app.ValverigAPI``)."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from sqlalchemy.exc import DataError, IntegrityError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from valverig.db.errors import ServiceError
from valverig.errors import Issue

log = logging.getLogger("valverig.api")


def issue_detail(issue: Issue, where: str, type_: str, ctx: dict | None = None
                 ) -> dict[str, Any]:
    loc: list[str | int] = [where, *issue.loc]
    msg = issue.reason
    d: dict[str, Any] = {"loc": loc, "msg": msg, "type": type_}
    if issue.line is not None:
        # CSV input: the line and column are what a person needs to find the cell
        d["loc"] = [where, "csv", f"line {issue.line}", *( [issue.column] if issue.column else [])]
        d["msg"] = str(issue)
        d["line"] = issue.line
        d["column"] = issue.column
    if ctx:
        d["ctx"] = ctx
    return d


def error_response(status: int, detail: list[dict[str, Any]],
                   headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(status_code=status, content={"detail": detail}, headers=headers)


async def _service_error(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, ServiceError)
    return error_response(exc.status_code,
                          [issue_detail(i, exc.where, exc.type, exc.ctx) for i in exc.issues],
                          headers=exc.headers)


def _json_invalid(item: dict[str, Any], e: dict[str, Any]) -> None:
    # FastAPI names the character position as a loc element (["body", 17]): no field has
    # that name; the loc is the body and the position goes to ctx and the message
    loc = list(e.get("loc", ()))
    error = (e.get("ctx") or {}).get("error")
    item["loc"] = ["body"]
    if error:
        pos = loc[1] if len(loc) == 2 and isinstance(loc[1], int) else None
        at = f" (at character {pos})" if pos else ""
        item["msg"] = f"JSON decode error: {error}{at}"
        item["ctx"] = {"error": str(error), **({"position": pos} if pos is not None else {})}


async def _validation_error(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    detail = []
    for e in exc.errors():
        item = {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type")}
        if "ctx" in e:
            item["ctx"] = {k: str(v) if isinstance(v, Exception) else v
                           for k, v in e["ctx"].items()}
        if e.get("type") == "json_invalid":
            _json_invalid(item, e)
        detail.append(item)
    return error_response(422, jsonable_encoder(detail))


# what Starlette/FastAPI raise themselves, by status: (loc, type)
_HTTP_KINDS: dict[int, tuple[list[str], str]] = {
    400: (["body"], "invalid_body"),
    404: (["path"], "not_found"),
    405: (["method"], "method_not_allowed"),
    413: (["body"], "too_large"),
    415: (["header", "Content-Type"], "unsupported_media_type"),
}


_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")


def _allowed_methods(request: Request) -> str | None:
    """Every method some route takes at the request's path (Starlette names only those of
    the first route that matched the path, e.g. GET where GET and POST are served)."""
    router = getattr(request.app, "router", None)
    if router is None:
        return None
    allowed = []
    for method in _METHODS:
        scope = {**request.scope, "method": method}
        try:
            if any(route.matches(scope)[0] is Match.FULL for route in router.routes):
                allowed.append(method)
        except Exception:  # an odd route: keep what Starlette said
            return None
    return ", ".join(allowed) or None


async def _http_error(request: Request, exc: Exception) -> Response:
    """An HTTP exception of Starlette or FastAPI (404 unknown path, 405, a multipart body
    without a boundary, ...) in the documented format; its headers (Allow) are kept."""
    assert isinstance(exc, StarletteHTTPException)
    status = exc.status_code
    headers = dict(exc.headers) if exc.headers else None
    if status < 400 or status in (204, 304):
        return Response(status_code=status, headers=headers)
    if isinstance(exc.detail, list):
        return error_response(status, jsonable_encoder(exc.detail), headers=headers)
    loc, type_ = _HTTP_KINDS.get(status, ([], "http_error"))
    said = str(exc.detail or "").strip()
    if status == 404:
        msg = f"nothing at {request.url.path}" + (f" ({said})" if said and
                                                   said != "Not Found" else "")
    elif status == 405:
        allow = _allowed_methods(request) or (headers or {}).get("Allow")
        if allow:
            headers = {k: v for k, v in (headers or {}).items() if k.lower() != "allow"}
            headers["Allow"] = allow
        msg = f"{request.method} is not allowed on {request.url.path}" + (
            f"; allowed: {allow}" if allow else "")
    elif status == 400:
        msg = f"the request body cannot be parsed: {said or 'malformed'}"
    else:
        msg = said or "the request cannot be served"
    return error_response(status, [{"loc": loc, "msg": msg, "type": type_}], headers=headers)


async def _integrity_error(_request: Request, exc: Exception) -> JSONResponse:
    # a constraint the service layer did not foresee (a race): the write is rolled back
    log.warning("integrity error: %s", exc)
    return error_response(409, [{"loc": ["body"], "msg": "the request conflicts with the "
                                 "stored data (a concurrent change?); reload and retry",
                                 "type": "conflict"}])


async def _data_error(_request: Request, exc: Exception) -> JSONResponse:
    # the database refused a value of the request (a NUL character in text, a number out of
    # its range, a string too long for its column) that validation let through: the client's
    # input, so a 422 naming the database's reason (its first line: no SQL, no parameters)
    assert isinstance(exc, DataError)
    said = str(exc.orig if exc.orig is not None else exc).strip()
    reason = said.splitlines()[0] if said else "an invalid value"
    log.warning("data error: %s", reason)
    return error_response(422, [{"loc": [], "msg": f"a value of the request cannot be stored "
                                 f"or compared by the database: {reason}",
                                 "type": "invalid_data"}])


RETRY_AFTER = {"Retry-After": "1"}


async def _operational_error(_request: Request, exc: Exception) -> JSONResponse:
    log.error("database error: %s", exc)
    return error_response(503, [{"loc": [], "msg": "the database is unavailable or busy; "
                                 "retry later", "type": "database_unavailable"}],
                          headers=RETRY_AFTER)


async def _pool_timeout(_request: Request, exc: Exception) -> JSONResponse:
    # every connection of the pool in use for POOL_TIMEOUT_S: saturated, not broken
    log.warning("database connection pool exhausted: %s", str(exc).splitlines()[0])
    return error_response(503, [{"loc": [], "msg": "the service is busy (no database "
                                 "connection free); retry later", "type": "service_busy"}],
                          headers=RETRY_AFTER)


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    # the one catch-all of the service: log with the traceback, answer without it
    log.exception("unhandled error in %s %s", request.method, request.url.path, exc_info=exc)
    return JSONResponse(status_code=500, content={
        "detail": [{"loc": [], "msg": "internal server error", "type": "internal"}]})


def install(app: FastAPI) -> None:
    app.add_exception_handler(ServiceError, _service_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(IntegrityError, _integrity_error)
    app.add_exception_handler(DataError, _data_error)
    app.add_exception_handler(OperationalError, _operational_error)
    app.add_exception_handler(PoolTimeoutError, _pool_timeout)
    app.add_exception_handler(Exception, _unexpected)
