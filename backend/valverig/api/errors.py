"""Error responses. Every 4xx answers ``{"detail": [{loc, msg, type, ...}]}`` (FastAPI's
shape); CSV issues add ``line`` and ``column``. One documented catch-all turns anything
unexpected into a logged JSON 500 without a traceback."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError, IntegrityError, OperationalError

from valverig.db.errors import ServiceError
from valverig.physics.errors import Issue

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


async def _validation_error(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    detail = []
    for e in exc.errors():
        item = {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type")}
        if e.get("type") == "json_invalid" and e.get("ctx", {}).get("error"):
            item["msg"] = f"JSON decode error: {e['ctx']['error']}"
        if "ctx" in e:
            item["ctx"] = {k: str(v) if isinstance(v, Exception) else v
                           for k, v in e["ctx"].items()}
        detail.append(item)
    return error_response(422, jsonable_encoder(detail))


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


async def _operational_error(_request: Request, exc: Exception) -> JSONResponse:
    log.error("database error: %s", exc)
    return error_response(503, [{"loc": [], "msg": "the database is unavailable or busy; "
                                 "retry later", "type": "database_unavailable"}])


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    # the one catch-all of the service: log with the traceback, answer without it
    log.exception("unhandled error in %s %s", request.method, request.url.path, exc_info=exc)
    return JSONResponse(status_code=500, content={
        "detail": [{"loc": [], "msg": "internal server error", "type": "internal"}]})


def install(app: FastAPI) -> None:
    app.add_exception_handler(ServiceError, _service_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(IntegrityError, _integrity_error)
    app.add_exception_handler(DataError, _data_error)
    app.add_exception_handler(OperationalError, _operational_error)
    app.add_exception_handler(Exception, _unexpected)
