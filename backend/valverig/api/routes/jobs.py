"""/jobs: test jobs, and queueing a run of one."""

from __future__ import annotations

from dataclasses import asdict
from typing import Annotated, Any

from fastapi import APIRouter, Query, Response, status

from valverig.api.audit_trail import AuditDep
from valverig.api.deps import IdPath, IfMatchDep, OffsetQuery, SessionDep, SettingsDep, etag
from valverig.api.routes.lots import lot_public
from valverig.api.routes.runs import run_public
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.common import Page, RetireRequest
from valverig.api.schemas.jobs import (
    JobChecks,
    JobCreate,
    JobListItem,
    JobPublic,
    JobUpdate,
    SequencePreview,
    SequencePreviewRequest,
    SequenceSummary,
)
from valverig.api.schemas.runs import LotCreate, LotPublic, RunCreate, RunPublic
from valverig.api.security import CurrentPrincipal, require
from valverig.auth.principal import Principal
from valverig.criteria import Criteria
from valverig.db import audit as audit_svc
from valverig.db import jobs as svc
from valverig.db import runs as runs_svc
from valverig.db.errors import ServiceError
from valverig.db.models import Job, utcnow
from valverig.physics.sizing import DEFAULT_SAFETY_FACTOR
from valverig.services import job_checks as checks_svc
from valverig.services import run_queue

router = APIRouter(prefix="/jobs", tags=["jobs"], route_class=StrictJSONRoute)


def _job_fields(row: Job) -> dict[str, Any]:
    """Everything of a job but its steps, from the stored row: no sequence is expanded (its
    summary was computed when it was stored) and, for a list, none is even loaded."""
    criteria = Criteria.model_validate(row.criteria)
    summary = svc.stored_summary(row)
    return {
        **{k: getattr(row, k) for k in (
            "id", "name", "description", "profile_id", "device_model_id", "device_id",
            "strategy",
            "criteria", "controller_overrides", "revision", "retired", "created_at",
            "updated_at", "golden_run_id")},
        "safety_factor": row.safety_factor if row.safety_factor is not None
        else DEFAULT_SAFETY_FACTOR,
        "sequence_duration_s": summary.duration_s,
        "sequence_summary": SequenceSummary.model_validate(asdict(summary)),
        "criteria_text": [str(c) for c in criteria.items()],
    }


def job_public(row: Job) -> JobPublic:
    return JobPublic.model_validate({**_job_fields(row), "sequence": row.sequence})


@router.get("", response_model=Page[JobListItem], dependencies=[require("viewer")])
def list_jobs(session: SessionDep, include_retired: bool = False,
              limit: Annotated[int, Query(ge=1, le=500)] = 50,
              offset: OffsetQuery = 0) -> Page[JobListItem]:
    """Jobs without their steps: each carries `sequence_summary` (steps, segments,
    duration) instead; `GET /jobs/{id}` has the sequence."""
    rows, total = svc.list_(session, include_retired=include_retired, limit=limit,
                            offset=offset)
    return Page(items=[JobListItem.model_validate(_job_fields(r)) for r in rows], total=total,
                limit=limit, offset=offset)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=JobPublic,
             dependencies=[require("technician")])
def create_job(body: JobCreate, session: SessionDep, response: Response,
               audit: AuditDep) -> JobPublic:
    row = svc.create(session, **dict(body))
    audit.target("jobs", row.id)
    response.headers["ETag"] = etag(row.revision)
    response.headers["Location"] = f"/api/v1/jobs/{row.id}"
    return job_public(row)


@router.get("/{job_id}", response_model=JobPublic, dependencies=[require("viewer")])
def get_job(job_id: IdPath, session: SessionDep, response: Response) -> JobPublic:
    row = svc.get(session, job_id)
    response.headers["ETag"] = etag(row.revision)
    return job_public(row)


@router.put("/{job_id}", response_model=JobPublic, dependencies=[require("technician")])
def replace_job(job_id: IdPath, body: JobUpdate, session: SessionDep, if_match: IfMatchDep,
                response: Response) -> JobPublic:
    """Replace the job's fields; runs already queued keep their snapshot."""
    row = svc.replace(session, job_id, if_match=if_match, **dict(body))
    response.headers["ETag"] = etag(row.revision)
    return job_public(row)


@router.post("/{job_id}/retire", response_model=JobPublic, dependencies=[require("technician")])
def retire_job(job_id: IdPath, session: SessionDep,
               body: RetireRequest | None = None) -> JobPublic:
    """Hide from lists (``retired: false`` restores); nothing is deleted."""
    return job_public(svc.set_retired(session, job_id, (body or RetireRequest()).retired))


def _audit_registered(session: SessionDep, audit: AuditDep, principal: Principal,
                      found: run_queue.Units, job_id: int) -> None:
    """One audit row per unit registered on the fly, beside the request's own."""
    now = utcnow()
    for unit in found.registered:
        audit_svc.record(session, actor=principal, action="register_unit",
                         target_type="devices", target_id=unit.id,
                         client_address=audit.client_address, at=now,
                         details={"serial": unit.serial, "device_model_id":
                                  unit.device_model_id, "job_id": job_id,
                                  "registered": "on the fly, when queueing"})


@router.post("/{job_id}/runs", status_code=status.HTTP_202_ACCEPTED, response_model=RunPublic,
             dependencies=[require("technician")])
def queue_run(job_id: IdPath, session: SessionDep, settings: SettingsDep, response: Response,
              principal: CurrentPrincipal, audit: AuditDep,
              body: RunCreate | None = None) -> RunPublic:
    """Queue a run with its snapshot (202) for the unit with ``serial``: one of the job's
    device model's units, else registered on the fly (audited; 422 when the lab forbids it,
    ``VALVERIG_REGISTER_UNITS_ON_THE_FLY=false``); 422 ``wrong_model`` naming both models for
    a serial of another model's unit; without ``serial``, the unit the job pins (422 when it
    pins none). Without ``rig``: the only registered rig, else 422 naming the choices; 422
    with the pressure needed when the rig cannot reach the profile; 422 ``undersized_device``
    / ``unstable_job`` when the sizing or stability check refuses it, unless overridden
    (``override_sizing``/``override_stability`` with an ``override_reason``; audited, and
    kept in the snapshot's ``checks``)."""
    body = body or RunCreate()
    found = run_queue.Units()
    run = run_queue.queue(session, job_id=job_id, rig_name=body.rig,
                          control_rate_hz=settings.control_rate_hz, operator=principal.name,
                          serial=body.serial,
                          register_units=settings.register_units_on_the_fly, found=found,
                          override_sizing=body.override_sizing,
                          override_stability=body.override_stability,
                          override_reason=body.override_reason)
    overridden = run.snapshot["checks"]["overridden"]
    audit.target("runs", run.id, job_id=job_id, rig=run.rig.name, serial=run.device.serial,
                 **({"overridden": overridden, "override_reason": body.override_reason}
                    if overridden else {}))
    _audit_registered(session, audit, principal, found, job_id)
    response.headers["Location"] = f"/api/v1/runs/{run.id}"
    return run_public(run)


@router.post("/{job_id}/lots", status_code=status.HTTP_201_CREATED, response_model=LotPublic,
             dependencies=[require("technician")])
def queue_lot(job_id: IdPath, body: LotCreate, session: SessionDep, settings: SettingsDep,
              response: Response, principal: CurrentPrincipal, audit: AuditDep) -> LotPublic:
    """A lot: one run of the job per serial, queued in the order given (each as ``POST
    /jobs/{id}/runs`` with that serial, the checks made once), all or nothing: a serial that
    cannot be queued refuses the lot with its index (``["body", "serials", 3]``), and so does
    a serial given twice (compared as serials are)."""
    found = run_queue.Units()
    lot, runs = run_queue.queue_lot(
        session, job_id=job_id, serials=body.serials, name=body.name, rig_name=body.rig,
        control_rate_hz=settings.control_rate_hz, operator=principal.name,
        register_units=settings.register_units_on_the_fly, found=found,
        override_sizing=body.override_sizing, override_stability=body.override_stability,
        override_reason=body.override_reason)
    overridden = runs[0].snapshot["checks"]["overridden"]
    audit.target("lots", lot.id, job_id=job_id, rig=lot.rig.name, size=lot.size,
                 run_ids=[r.id for r in runs],
                 **({"overridden": overridden, "override_reason": body.override_reason}
                    if overridden else {}))
    _audit_registered(session, audit, principal, found, job_id)
    response.headers["Location"] = f"/api/v1/lots/{lot.id}"
    return lot_public(lot, runs)


@router.get("/{job_id}/checks", response_model=JobChecks, dependencies=[require("viewer")])
def job_checks(job_id: IdPath, session: SessionDep, settings: SettingsDep,
               rig: str | None = None) -> JobChecks:
    """Sizing, stability and calibration checks of a run of the job on ``rig`` (default: the
    only registered rig), as queueing would make them; ``refused`` lists what would refuse
    the run without an override."""
    row = svc.get(session, job_id)
    try:
        rig_row = runs_svc.pick_rig(session, rig)
    except ServiceError as err:
        err.where = "query"  # here the rig is a query parameter, not a body field
        raise
    return JobChecks.model_validate(checks_svc.job_checks(
        session, job=row, rig=rig_row, control_rate_hz=settings.control_rate_hz))


@router.post("/sequence-preview", response_model=SequencePreview,
             dependencies=[require("technician")])
def sequence_preview(body: SequencePreviewRequest, session: SessionDep) -> SequencePreview:
    """The sequence expanded for the profile's run: its segments and total duration, known
    before any run (the job editor previews it; technicians, who edit jobs). Stores
    nothing. A sequence beyond 200,000 segments is refused (422 naming the step and field)
    before it is expanded."""
    return SequencePreview.model_validate(svc.preview(session, profile_id=body.profile_id,
                                                      sequence=body.sequence))
