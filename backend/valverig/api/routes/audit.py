"""/audit (admin): the append-only trail of every write."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from valverig.api.deps import OffsetQuery, SessionDep
from valverig.api.routes.runs import Instant, check_time_range
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.accounts import AuditEntryPublic
from valverig.api.schemas.common import Page
from valverig.api.security import require
from valverig.db import audit as svc

router = APIRouter(prefix="/audit", tags=["audit"], route_class=StrictJSONRoute)


@router.get("", response_model=Page[AuditEntryPublic], dependencies=[require("admin")])
def list_audit(
    session: SessionDep,
    user: Annotated[str | None, Query(description="user name of the actor")] = None,
    action: Annotated[str | None, Query(description="e.g. create_device, queue_run")] = None,
    target_type: Annotated[str | None, Query(description="e.g. devices, runs, users")] = None,
    target_id: Annotated[str | None, Query()] = None,
    since: Annotated[Instant | None, Query(description="at or after (ISO 8601)")] = None,
    until: Annotated[Instant | None, Query(description="before (ISO 8601)")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: OffsetQuery = 0,
) -> Page[AuditEntryPublic]:
    """Newest first."""
    check_time_range(since, until)
    rows, total = svc.list_(session, filters=svc.AuditFilter(
        user=user, action=action, target_type=target_type, target_id=target_id, since=since,
        until=until), limit=limit, offset=offset)
    return Page(items=[AuditEntryPublic.model_validate(r) for r in rows], total=total,
                limit=limit, offset=offset)
