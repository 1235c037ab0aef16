"""/rigs: rigs by name."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Response, status

from valverig.api.deps import IfMatchDep, OffsetQuery, SessionDep, etag
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.common import Page
from valverig.api.schemas.rigs import RIG_NAME_PATTERN, RigPublic, RigPut
from valverig.api.security import require
from valverig.db import rigs as svc
from valverig.db.models import Rig

router = APIRouter(prefix="/rigs", tags=["rigs"], route_class=StrictJSONRoute)
RigName = Annotated[str, Path(pattern=RIG_NAME_PATTERN, description="e.g. sim-1")]


def rig_public(row: Rig) -> RigPublic:
    return RigPublic.model_validate({
        **{k: getattr(row, k) for k in (
            "id", "name", "description", "simulated", "status", "current_run_id",
            "last_heartbeat_at", "parameters", "revision", "created_at", "updated_at")},
        "pressure_limit_bar": svc.parameters_of(row).pressure_limit_bar,
    })


@router.get("", response_model=Page[RigPublic], dependencies=[require("viewer")])
def list_rigs(session: SessionDep, limit: Annotated[int, Query(ge=1, le=500)] = 50,
              offset: OffsetQuery = 0) -> Page[RigPublic]:
    rows, total = svc.list_(session, limit=limit, offset=offset)
    return Page(items=[rig_public(r) for r in rows], total=total, limit=limit, offset=offset)


@router.get("/{name}", response_model=RigPublic, dependencies=[require("viewer")])
def get_rig(name: RigName, session: SessionDep, response: Response) -> RigPublic:
    row = svc.get_by_name(session, name)
    response.headers["ETag"] = etag(row.revision)
    return rig_public(row)


@router.put("/{name}", response_model=RigPublic,
            responses={201: {"model": RigPublic, "description": "rig created"}},
            dependencies=[require("admin")])
def put_rig(name: RigName, body: RigPut, session: SessionDep, if_match: IfMatchDep,
            response: Response) -> RigPublic:
    """Register a rig (201) or update it (200); omitted fields keep their value."""
    row, created = svc.put(session, name, if_match=if_match, **dict(body))
    if created:
        response.status_code = status.HTTP_201_CREATED
    response.headers["ETag"] = etag(row.revision)
    return rig_public(row)
