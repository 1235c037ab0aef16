"""/profiles: immutable versions, CSV import and export."""

from __future__ import annotations

from typing import Annotated
from urllib.parse import quote

from fastapi import APIRouter, Depends, Query, Request, Response, status
from fastapi.responses import PlainTextResponse
from pydantic import AfterValidator

from valverig.api.audit_trail import AuditDep
from valverig.api.deps import IdPath, IfMatchDep, OffsetQuery, SessionDep, etag
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.common import Page, RetireRequest
from valverig.api.schemas.profiles import (
    CurveOut,
    ProfileCreate,
    ProfilePublic,
    ProfileSummary,
    ProfileUpdate,
)
from valverig.api.security import require
from valverig.db import profiles as svc
from valverig.db.errors import InvalidError, ServiceError, TooLargeError
from valverig.db.models import Profile
from valverig.errors import Issue
from valverig.physics.profiles import TorqueProfile

router = APIRouter(prefix="/profiles", tags=["profiles"], route_class=StrictJSONRoute)

DELIMITERS = {",": ",", ";": ";", "\t": "\t", "comma": ",", "semicolon": ";", "tab": "\t"}
DECIMALS = {".": ".", ",": ",", "point": ".", "comma": ","}


def summary(row: Profile, latest: bool) -> ProfileSummary:
    return ProfileSummary.model_validate({**_base(row), "latest": latest})


def _base(row: Profile) -> dict:
    return {k: getattr(row, k) for k in (
        "id", "name", "version", "description", "valve_type", "source", "run_deg",
        "max_torque_nm", "six_points_nm", "n_points_opening", "n_points_closing", "retired",
        "created_at")}


def public(row: Profile, latest: bool) -> ProfilePublic:
    p = svc.to_torque_profile(row)
    return ProfilePublic.model_validate({
        **_base(row), "latest": latest,
        "opening": CurveOut(angle_deg=p.opening.angle_deg.tolist(),
                            torque_nm=p.opening.torque_nm.tolist()),
        "closing": CurveOut(angle_deg=p.closing.angle_deg.tolist(),
                            torque_nm=p.closing.torque_nm.tolist()),
    })


def _build(body: ProfileCreate | ProfileUpdate, name: str) -> TorqueProfile:
    return svc.build_profile(
        name=name, description=body.description, valve_type=body.valve_type,
        opening_angle_deg=body.opening.angle_deg, opening_torque_nm=body.opening.torque_nm,
        closing_angle_deg=body.closing.angle_deg, closing_torque_nm=body.closing.torque_nm,
    )


@router.get("", response_model=Page[ProfileSummary], dependencies=[require("viewer")])
def list_profiles(
    session: SessionDep,
    include_retired: bool = False,
    name: Annotated[str | None, Query(max_length=200)] = None,
    latest: Annotated[bool, Query(description="only the newest version of each name")] = False,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: OffsetQuery = 0,
) -> Page[ProfileSummary]:
    """Profile versions without their curves (GET /profiles/{id} has them)."""
    rows, total = svc.list_(session, include_retired=include_retired, name=name,
                            latest_only=latest, limit=limit, offset=offset)
    return Page(items=[summary(r, lt) for r, lt in rows], total=total, limit=limit,
                offset=offset)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=ProfilePublic,
             dependencies=[require("technician")])
def create_profile(body: ProfileCreate, session: SessionDep, response: Response,
                   audit: AuditDep) -> ProfilePublic:
    """Version 1 of a new profile name (409 if the name exists: PUT makes new versions)."""
    row = svc.create(session, profile=_build(body, body.name))
    audit.target("profiles", row.id, name=row.name, version=row.version)
    response.headers["ETag"] = etag(row.version)
    response.headers["Location"] = f"/api/v1/profiles/{row.id}"
    return public(row, True)


def _query_text(value: str) -> str:
    """A text query parameter trimmed as the JSON bodies' text is (StrictModel); a NUL
    character is refused for every query parameter by the route class (api/routing.py)."""
    return value.strip()


async def _csv_text(request: Request) -> str:
    ctype = request.headers.get("content-type", "")
    if ctype.startswith("multipart/form-data"):
        form = await request.form(max_files=1, max_fields=10)
        upload = form.get("file")
        if upload is None or isinstance(upload, str):
            raise InvalidError([Issue(("file",), "the multipart form needs a file field "
                                      "'file' with the CSV")], type="missing")
        raw = await upload.read(svc.MAX_CSV_BYTES + 1)
    else:
        raw = await request.body()
    if len(raw) > svc.MAX_CSV_BYTES:
        raise TooLargeError(f"the CSV is larger than {svc.MAX_CSV_BYTES // 1024} KiB")
    if not raw.strip():
        raise InvalidError([Issue((), "the CSV is empty", line=1)], type="csv_error")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InvalidError([Issue((), f"the CSV is not UTF-8 text (byte {err.start})")],
                           type="csv_error") from err


@router.post(
    "/import", status_code=status.HTTP_201_CREATED, response_model=ProfilePublic,
    openapi_extra={"requestBody": {"required": True, "content": {
        "text/csv": {"schema": {"type": "string"}},
        "multipart/form-data": {"schema": {"type": "object", "required": ["file"],
                                           "properties": {"file": {"type": "string",
                                                                   "format": "binary"}}}},
    }}},
    dependencies=[require("technician")],
)
def import_profile(
    session: SessionDep,
    response: Response,
    audit: AuditDep,
    text: Annotated[str, Depends(_csv_text)],
    name: Annotated[str, Query(min_length=1, max_length=200), AfterValidator(_query_text)],
    description: Annotated[str, Query(max_length=2000), AfterValidator(_query_text)] = "",
    valve_type: Annotated[str, Query(min_length=1, max_length=64,
                                     description="as in POST /profiles (default ball)"),
                          AfterValidator(_query_text)] = "ball",
    delimiter: Annotated[str, Query(description="',' (default), ';', tab; or comma, "
                                    "semicolon, tab")] = ",",
    decimal: Annotated[str, Query(description="'.' (default) or ','")] = ".",
    new_version: Annotated[bool, Query(description="if the name exists, add a version")] = False,
) -> ProfilePublic:
    """A profile from CSV ``angle_deg,opening_torque_nm,closing_torque_nm`` (body text/csv or
    multipart field ``file``), read by the one CSV parser of the physics package; ``name``,
    ``description`` and ``valve_type`` are validated as in ``POST /profiles`` (trimmed, no
    NUL character)."""
    if delimiter not in DELIMITERS:
        raise InvalidError([Issue(("delimiter",), "must be ',', ';' or a tab")], where="query")
    if decimal not in DECIMALS:
        raise InvalidError([Issue(("decimal",), "must be '.' or ','")], where="query")
    if not name:
        raise InvalidError([Issue(("name",), "must not be blank")], where="query")
    if not valve_type:
        raise InvalidError([Issue(("valve_type",), "must not be blank")], where="query")
    try:
        profile = svc.build_profile_from_csv(text, name=name, description=description,
                                             valve_type=valve_type,
                                             delimiter=DELIMITERS[delimiter],
                                             decimal=DECIMALS[decimal])
        latest = svc.latest_version(session, profile.name)
        if latest is not None and new_version:
            base = svc.list_(session, name=profile.name, latest_only=True,
                             include_retired=True)[0]
            row = svc.new_version(session, base_id=base[0][0].id, profile=profile,
                                  if_match=None, source="csv")
        else:
            row = svc.create(session, profile=profile, source="csv")
    except ServiceError as err:
        # the name, the description and the parser's options come in the query here
        if err.where == "body" and err.issues and all(
                i.loc and i.loc[0] in IMPORT_QUERY_FIELDS for i in err.issues):
            err.where = "query"
        raise
    audit.target("profiles", row.id, name=row.name, version=row.version)
    response.headers["ETag"] = etag(row.version)
    response.headers["Location"] = f"/api/v1/profiles/{row.id}"
    return public(row, True)


@router.get("/{profile_id}", response_model=ProfilePublic, dependencies=[require("viewer")])
def get_profile(profile_id: IdPath, session: SessionDep, response: Response) -> ProfilePublic:
    row = svc.get(session, profile_id)
    response.headers["ETag"] = etag(row.version)
    return public(row, svc.is_latest(session, row))


@router.put("/{profile_id}", status_code=status.HTTP_201_CREATED, response_model=ProfilePublic,
            dependencies=[require("technician")])
def new_profile_version(profile_id: IdPath, body: ProfileUpdate, session: SessionDep,
                        if_match: IfMatchDep, response: Response,
                        audit: AuditDep) -> ProfilePublic:
    """Version n+1 under the same name (201, new id); ``If-Match`` with the version the edit
    started from answers 409 when that is no longer the latest."""
    base = svc.get(session, profile_id, with_curves=False)
    row = svc.new_version(session, base_id=profile_id, profile=_build(body, body.name or base.name),
                          if_match=if_match)
    audit.target("profiles", row.id, name=row.name, version=row.version,
                 previous_id=profile_id)
    response.headers["ETag"] = etag(row.version)
    response.headers["Location"] = f"/api/v1/profiles/{row.id}"
    return public(row, True)


@router.get("/{profile_id}/csv", response_class=PlainTextResponse,
            responses={200: {"content": {"text/csv": {}}}},
            dependencies=[require("viewer")])
def profile_csv(profile_id: IdPath, session: SessionDep) -> PlainTextResponse:
    row = svc.get(session, profile_id)
    return PlainTextResponse(
        svc.to_torque_profile(row).to_csv(), media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": attachment(f"{row.name}-v{row.version}.csv")},
    )


IMPORT_QUERY_FIELDS = frozenset({"name", "description", "valve_type", "delimiter", "decimal",
                                 "new_version"})


def attachment(filename: str) -> str:
    """A Content-Disposition for any name (RFC 6266): an ASCII ``filename`` with anything
    else replaced by ``_``, and the real name UTF-8 percent-encoded in ``filename*`` (RFC
    5987). A profile's name may hold any Unicode text, a line break too, none of which a
    header can carry as it is. Path separators (``/``, ``\\``) become ``_`` in both: a
    download names a file, never a directory to put it in."""
    name = filename.replace("/", "_").replace("\\", "_")
    ascii_name = "".join(c if 32 <= ord(c) < 127 and c not in '"\\;' else "_" for c in name)
    return (f'attachment; filename="{ascii_name}"; '
            f"filename*=UTF-8''{quote(name, safe='')}")


@router.post("/{profile_id}/retire", response_model=ProfileSummary,
             dependencies=[require("technician")])
def retire_profile(profile_id: IdPath, session: SessionDep,
                   body: RetireRequest | None = None) -> ProfileSummary:
    """Hide a version from lists (``retired: false`` restores it); nothing is deleted."""
    row = svc.set_retired(session, profile_id, (body or RetireRequest()).retired)
    return summary(row, svc.is_latest(session, row))
