"""/devices: units under test, each a serial of a device model."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from valverig.api.audit_trail import AuditDep
from valverig.api.deps import IdPath, IfMatchDep, OffsetQuery, SessionDep, etag
from valverig.api.routes.runs import unit_runs
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.common import MAX_ID, Page, RetireRequest
from valverig.api.schemas.devices import DeviceCreate, DeviceDetail, DevicePublic, DeviceUpdate
from valverig.api.security import require
from valverig.db import devices as svc

router = APIRouter(prefix="/devices", tags=["devices"], route_class=StrictJSONRoute)


def _fields(body: DeviceCreate) -> dict:
    return body.model_dump(exclude={"simulation"})


@router.get("", response_model=Page[DevicePublic], dependencies=[require("viewer")])
def list_devices(session: SessionDep, include_retired: bool = False,
                 device_model_id: Annotated[int | None, Query(
                     ge=1, le=MAX_ID, description="only the units of this model")] = None,
                 limit: Annotated[int, Query(ge=1, le=500)] = 50,
                 offset: OffsetQuery = 0) -> Page[DevicePublic]:
    rows, total = svc.list_(session, include_retired=include_retired, limit=limit,
                            offset=offset, device_model_id=device_model_id)
    return Page(items=[DevicePublic.model_validate(r) for r in rows], total=total, limit=limit,
                offset=offset)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=DevicePublic,
             dependencies=[require("technician")])
def create_device(body: DeviceCreate, session: SessionDep, response: Response,
                  audit: AuditDep) -> DevicePublic:
    """A unit of ``device_model_id``; or, with the type fields instead, of the model that
    has exactly them (created when none has). 409 when the serial exists."""
    row, model_created = svc.create_unit(session, simulation=body.simulation, **_fields(body))
    audit.target("devices", row.id, serial=row.serial, device_model_id=row.device_model_id,
                 **({"device_model_created": True} if model_created else {}))
    response.headers["ETag"] = etag(row.revision)
    response.headers["Location"] = f"/api/v1/devices/{row.id}"
    return DevicePublic.model_validate(row)


@router.get("/{device_id}", response_model=DeviceDetail, dependencies=[require("viewer")])
def get_device(device_id: IdPath, session: SessionDep, response: Response,
               runs_limit: Annotated[int, Query(ge=0, le=500, description="how many of the "
                                                "unit's runs to list, newest first")] = 50,
               ) -> DeviceDetail:
    """The unit and its history: `runs` lists its newest runs (with their scalar metrics)
    and how many it has in all."""
    row = svc.get(session, device_id)
    response.headers["ETag"] = etag(row.revision)
    return DeviceDetail.model_validate({**DevicePublic.model_validate(row).model_dump(),
                                        "runs": unit_runs(session, row.id, limit=runs_limit)})


@router.put("/{device_id}", response_model=DevicePublic, dependencies=[require("technician")])
def replace_device(device_id: IdPath, body: DeviceUpdate, session: SessionDep,
                   if_match: IfMatchDep, response: Response) -> DevicePublic:
    """Replace the unit's serial and model (archived runs keep their snapshot); ``If-Match``
    a revision. Type fields instead of ``device_model_id``: the unit keeps its model when it
    has exactly them, else becomes a unit of the model that has them (or of a new one)."""
    row = svc.replace(session, device_id, if_match=if_match, simulation=body.simulation,
                      **_fields(body))
    response.headers["ETag"] = etag(row.revision)
    return DevicePublic.model_validate(row)


@router.post("/{device_id}/retire", response_model=DevicePublic,
             dependencies=[require("technician")])
def retire_device(device_id: IdPath, session: SessionDep,
                  body: RetireRequest | None = None) -> DevicePublic:
    """Hide from lists (``retired: false`` restores); nothing is deleted."""
    return DevicePublic.model_validate(
        svc.set_retired(session, device_id, (body or RetireRequest()).retired))
