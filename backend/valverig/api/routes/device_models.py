"""/device-models: device models (types), the type data their units share."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status
from sqlalchemy.orm import Session

from valverig.api.audit_trail import AuditDep
from valverig.api.deps import IdPath, IfMatchDep, OffsetQuery, SessionDep, etag
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.common import Page, RetireRequest
from valverig.api.schemas.devices import DeviceModelCreate, DeviceModelPublic, DeviceModelUpdate
from valverig.api.security import require
from valverig.db import device_models as svc
from valverig.db.models import DeviceModel

router = APIRouter(prefix="/device-models", tags=["device-models"],
                   route_class=StrictJSONRoute)


def _public(session: Session, rows: list[DeviceModel]) -> list[DeviceModelPublic]:
    counts = svc.unit_counts(session, [r.id for r in rows])
    return [DeviceModelPublic.model_validate(
        {**{k: getattr(r, k) for k in DeviceModelPublic.model_fields if k != "units"},
         "units": counts.get(r.id, 0)}) for r in rows]


def _fields(body: DeviceModelCreate) -> dict:
    return body.model_dump(exclude={"simulation"})


@router.get("", response_model=Page[DeviceModelPublic], dependencies=[require("viewer")])
def list_device_models(session: SessionDep, include_retired: bool = False,
                       limit: Annotated[int, Query(ge=1, le=500)] = 50,
                       offset: OffsetQuery = 0) -> Page[DeviceModelPublic]:
    rows, total = svc.list_(session, include_retired=include_retired, limit=limit,
                            offset=offset)
    return Page(items=_public(session, rows), total=total, limit=limit, offset=offset)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=DeviceModelPublic,
             dependencies=[require("technician")])
def create_device_model(body: DeviceModelCreate, session: SessionDep, response: Response,
                        audit: AuditDep) -> DeviceModelPublic:
    row = svc.create(session, simulation=body.simulation, **_fields(body))
    audit.target("device-models", row.id, model=row.model)
    response.headers["ETag"] = etag(row.revision)
    response.headers["Location"] = f"/api/v1/device-models/{row.id}"
    return _public(session, [row])[0]


@router.get("/{device_model_id}", response_model=DeviceModelPublic,
            dependencies=[require("viewer")])
def get_device_model(device_model_id: IdPath, session: SessionDep,
                     response: Response) -> DeviceModelPublic:
    row = svc.get(session, device_model_id)
    response.headers["ETag"] = etag(row.revision)
    return _public(session, [row])[0]


@router.put("/{device_model_id}", response_model=DeviceModelPublic,
            dependencies=[require("technician")])
def replace_device_model(device_model_id: IdPath, body: DeviceModelUpdate,
                         session: SessionDep, if_match: IfMatchDep,
                         response: Response) -> DeviceModelPublic:
    """Replace the model's fields: every unit of it reads them (archived runs keep their
    snapshot); ``If-Match`` a revision (409 when stale)."""
    row = svc.replace(session, device_model_id, if_match=if_match,
                      simulation=body.simulation, **_fields(body))
    response.headers["ETag"] = etag(row.revision)
    return _public(session, [row])[0]


@router.post("/{device_model_id}/retire", response_model=DeviceModelPublic,
             dependencies=[require("technician")])
def retire_device_model(device_model_id: IdPath, session: SessionDep,
                        body: RetireRequest | None = None) -> DeviceModelPublic:
    """Hide from pickers (``retired: false`` restores); no new job or unit of it, and its
    jobs queue no run; nothing is deleted."""
    row = svc.set_retired(session, device_model_id, (body or RetireRequest()).retired)
    return _public(session, [row])[0]
