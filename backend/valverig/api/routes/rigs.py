"""/rigs: rigs by name."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Response, status
from sqlalchemy.orm import Session

from valverig.api.audit_trail import AuditDep
from valverig.api.deps import IfMatchDep, OffsetQuery, SessionDep, etag
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.common import Page
from valverig.api.schemas.rigs import (
    RIG_NAME_PATTERN,
    CalibrationCreate,
    CalibrationPublic,
    CalibrationState,
    RigPublic,
    RigPut,
)
from valverig.api.security import CurrentPrincipal, require
from valverig.db import calibrations as cal_svc
from valverig.db import rigs as svc
from valverig.db.models import Rig

router = APIRouter(prefix="/rigs", tags=["rigs"], route_class=StrictJSONRoute)
RigName = Annotated[str, Path(pattern=RIG_NAME_PATTERN, description="e.g. sim-1")]


def rig_public(row: Rig, session: Session) -> RigPublic:
    return RigPublic.model_validate({
        "calibration": cal_svc.state(session, row),
        **{k: getattr(row, k) for k in (
            "id", "name", "description", "simulated", "status", "current_run_id",
            "last_heartbeat_at", "io_status", "parameters", "revision", "created_at",
            "updated_at")},
        "pressure_limit_bar": svc.parameters_of(row).pressure_limit_bar,
        "validity_limits": svc.validity_limits_of(row),
    })


@router.get("", response_model=Page[RigPublic], dependencies=[require("viewer")])
def list_rigs(session: SessionDep, limit: Annotated[int, Query(ge=1, le=500)] = 50,
              offset: OffsetQuery = 0) -> Page[RigPublic]:
    rows, total = svc.list_(session, limit=limit, offset=offset)
    return Page(items=[rig_public(r, session) for r in rows], total=total, limit=limit,
                offset=offset)


@router.get("/{name}", response_model=RigPublic, dependencies=[require("viewer")])
def get_rig(name: RigName, session: SessionDep, response: Response) -> RigPublic:
    row = svc.get_by_name(session, name)
    response.headers["ETag"] = etag(row.revision)
    return rig_public(row, session)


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
    return rig_public(row, session)


@router.get("/{name}/calibrations", response_model=CalibrationState,
            dependencies=[require("viewer")])
def get_calibrations(name: RigName, session: SessionDep) -> CalibrationState:
    """The rig's sensor calibrations in force, their due dates and the overall state."""
    return CalibrationState.model_validate(cal_svc.state(session, svc.get_by_name(session, name)))


@router.get("/{name}/calibrations/history", response_model=list[CalibrationPublic],
            dependencies=[require("viewer")])
def calibration_history(name: RigName, session: SessionDep) -> list[CalibrationPublic]:
    """Every calibration record of the rig, oldest first (records are never edited)."""
    from datetime import UTC, datetime

    today = datetime.now(UTC).date()
    return [CalibrationPublic.model_validate(cal_svc.record_dict(r, today))
            for r in cal_svc.list_for(session, svc.get_by_name(session, name))]


@router.post("/{name}/calibrations", status_code=status.HTTP_201_CREATED,
             response_model=CalibrationPublic, dependencies=[require("admin")])
def add_calibration(name: RigName, body: CalibrationCreate, session: SessionDep,
                    principal: CurrentPrincipal, audit: AuditDep) -> CalibrationPublic:
    """Record a calibration certificate of one of the rig's sensors (admin)."""
    from datetime import UTC, datetime

    row = cal_svc.add(session, name, created_by=principal.name, **dict(body))
    audit.target("rig_calibrations", row.id, rig=name, sensor=row.sensor,
                 certificate_id=row.certificate_id)
    return CalibrationPublic.model_validate(cal_svc.record_dict(row, datetime.now(UTC).date()))
