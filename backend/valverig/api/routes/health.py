"""GET /health: service, database and schema status."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sqlalchemy import text

from valverig.api.routing import StrictJSONRoute
from valverig.api.security import PUBLIC
from valverig.db import migrate
from valverig.version import SOFTWARE_VERSION

router = APIRouter(tags=["health"], route_class=StrictJSONRoute)


@router.get("/health", dependencies=[PUBLIC])
def health(request: Request) -> JSONResponse:
    """``status`` ok/degraded, database reachability, software and schema version (head of the
    code's migrations and the database's current revision)."""
    engine = request.app.state.engine
    body: dict[str, Any] = {
        "status": "ok", "software_version": SOFTWARE_VERSION,
        "database": {"ok": True, "backend": engine.dialect.name},
        "schema": {"head": migrate.head_revision(), "current": None, "up_to_date": False},
    }
    try:
        with engine.connect() as conn:
            conn.execute(text("SELECT 1"))
        body["schema"]["current"] = migrate.current_revision(engine)
    except Exception as err:  # the health check reports the failure instead of raising it
        body["database"] = {"ok": False, "backend": engine.dialect.name,
                            "error": type(err).__name__}
    body["schema"]["up_to_date"] = body["schema"]["current"] == body["schema"]["head"]
    if not (body["database"]["ok"] and body["schema"]["up_to_date"]):
        body["status"] = "degraded"
    return JSONResponse(body, status_code=200 if body["status"] == "ok" else 503)
