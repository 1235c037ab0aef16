"""/jobs: test jobs, and queueing a run of one."""

from __future__ import annotations

from dataclasses import asdict
from typing import Annotated, Any

from fastapi import APIRouter, Query, Response, status

from valverig.api.audit_trail import AuditDep
from valverig.api.deps import IdPath, IfMatchDep, OffsetQuery, SessionDep, SettingsDep, etag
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
from valverig.api.schemas.runs import RunCreate, RunPublic
from valverig.api.security import CurrentPrincipal, require
from valverig.criteria import Criteria
from valverig.db import jobs as svc
from valverig.db import runs as runs_svc
from valverig.db.errors import ServiceError
from valverig.db.models import Job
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
            "id", "name", "description", "profile_id", "device_id", "strategy",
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


@router.post("/{job_id}/runs", status_code=status.HTTP_202_ACCEPTED, response_model=RunPublic,
             dependencies=[require("technician")])
def queue_run(job_id: IdPath, session: SessionDep, settings: SettingsDep, response: Response,
              principal: CurrentPrincipal, audit: AuditDep,
              body: RunCreate | None = None) -> RunPublic:
    """Queue a run with its snapshot (202). Without ``rig``: the only registered rig, else 422
    naming the choices; 422 with the pressure needed when the rig cannot reach the profile;
    422 ``undersized_device`` / ``unstable_job`` when the sizing or stability check refuses
    it, unless overridden (``override_sizing``/``override_stability`` with an
    ``override_reason``; audited, and kept in the snapshot's ``checks``)."""
    body = body or RunCreate()
    run = run_queue.queue(session, job_id=job_id, rig_name=body.rig,
                          control_rate_hz=settings.control_rate_hz, operator=principal.name,
                          override_sizing=body.override_sizing,
                          override_stability=body.override_stability,
                          override_reason=body.override_reason)
    overridden = run.snapshot["checks"]["overridden"]
    audit.target("runs", run.id, job_id=job_id, rig=run.rig.name,
                 **({"overridden": overridden, "override_reason": body.override_reason}
                    if overridden else {}))
    response.headers["Location"] = f"/api/v1/runs/{run.id}"
    return run_public(run)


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
