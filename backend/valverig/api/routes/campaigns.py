"""/campaigns: robustness campaigns (physics.md sec. 8.6), their progress (also as SSE),
results and PDF report. Compute workers run them; the service only stores and reads."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, Response, status
from fastapi.responses import StreamingResponse
from sqlalchemy.orm import Session

from valverig.api.audit_trail import AuditDep, write_pending
from valverig.api.campaign_events import campaign_events
from valverig.api.deps import IdPath, OffsetQuery, SessionDep, SettingsDep
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.campaigns import (
    CampaignCreate,
    CampaignDetail,
    CampaignProgress,
    CampaignPublic,
)
from valverig.api.schemas.common import Page
from valverig.api.security import CurrentPrincipal, require
from valverig.api.streaming import event_stream
from valverig.db import campaigns as svc
from valverig.db.models import Campaign
from valverig.db.session import begin_write
from valverig.services import campaign_setup

router = APIRouter(prefix="/campaigns", tags=["campaigns"], route_class=StrictJSONRoute)
_NOT_FOUND = {404: {"description": "no such campaign"}}
PDF = "application/pdf"


def campaign_public(session: Session, row: Campaign) -> CampaignPublic:
    p = svc.progress(session, row)
    return CampaignPublic.model_validate({
        **{k: getattr(row, k) for k in (
            "id", "name", "description", "status", "profile_id", "builtin_profile",
            "device_id", "job_id", "strategies", "samples_per_row", "seed", "chunk_size",
            "error", "created_by", "software_version", "created_at", "started_at",
            "finished_at")},
        "progress": CampaignProgress.model_validate(p.__dict__),
    })


def campaign_detail(session: Session, row: Campaign) -> CampaignDetail:
    pub = campaign_public(session, row)
    return CampaignDetail.model_validate({**pub.model_dump(),
                                          "results": svc.results(session, row),
                                          "definition": row.definition,
                                          "nominal_traces": row.nominal_traces})


@router.get("", response_model=Page[CampaignPublic], dependencies=[require("viewer")])
def list_campaigns(session: SessionDep,
                   status_: Annotated[Literal["queued", "running", "finished", "cancelled",
                                              "failed"] | None, Query(alias="status")] = None,
                   limit: Annotated[int, Query(ge=1, le=500)] = 50,
                   offset: OffsetQuery = 0) -> Page[CampaignPublic]:
    """Campaigns, newest first (``status`` filters)."""
    rows, total = svc.list_(session, status=status_, limit=limit, offset=offset)
    return Page(items=[campaign_public(session, r) for r in rows], total=total, limit=limit,
                offset=offset)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=CampaignDetail,
             dependencies=[require("technician")])
def create_campaign(body: CampaignCreate, request: Request, session: SessionDep,
                    settings: SettingsDep, response: Response, principal: CurrentPrincipal,
                    audit: AuditDep) -> CampaignDetail:
    """Queue a campaign (201): its definition is stored as it will run; the compute workers
    take its units in chunks. 422 names the field of anything wrong."""
    # A write request's session takes SQLite's one write lock as it opens, and planning a
    # big campaign takes seconds, which every worker's lease renewal would wait out: end
    # that transaction, validate while only reading, then write the one row (and its audit
    # record, which commits with it) in a short transaction of its own.
    session.commit()
    seq = [s.model_dump() for s in body.sequence] if body.sequence is not None else None
    prepared = campaign_setup.prepare(
        session, description=body.description, profile_id=body.profile_id,
        builtin=body.builtin_profile, device_id=body.device_id, job_id=body.job_id,
        strategies=list(body.strategies), perturbations=body.perturbations,
        samples_per_row=body.samples_per_row, seed=body.seed, sequence=seq, rig_name=body.rig,
        rig_parameters=body.rig_parameters, chunk_size=body.chunk_size,
        control_rate_hz=settings.control_rate_hz)
    session.commit()
    begin_write(session)
    row = svc.store(session, prepared, name=body.name or prepared.default_name,
                    created_by=principal.name)
    audit.target("campaigns", row.id, units=row.total_units)
    write_pending(request, session)
    session.commit()
    response.headers["Location"] = f"/api/v1/campaigns/{row.id}"
    detail = campaign_detail(session, svc.get(session, row.id, full=True))
    # whatever the request's end still writes (get_session) goes in a short writing
    # transaction, not in the reading one above (SQLite cannot upgrade a stale reader)
    session.commit()
    begin_write(session)
    return detail


@router.get("/{campaign_id}", response_model=CampaignDetail, dependencies=[require("viewer")],
            responses=_NOT_FOUND)
def get_campaign(campaign_id: IdPath, session: SessionDep) -> CampaignDetail:
    """Status, progress (units done / total, ETA), the results per row and strategy so far,
    the comparison with the paper's Tables IV and V, the nominal traces."""
    return campaign_detail(session, svc.get(session, campaign_id, full=True))


@router.post("/{campaign_id}/cancel", response_model=CampaignPublic,
             dependencies=[require("technician")],
             responses={**_NOT_FOUND, 409: {"description": "the campaign has ended"}})
def cancel_campaign(campaign_id: IdPath, session: SessionDep,
                    audit: AuditDep) -> CampaignPublic:
    """Cancel a queued or running campaign (its chunks not done are dropped)."""
    row = svc.cancel(session, campaign_id)
    audit.target("campaigns", campaign_id)
    return campaign_public(session, row)


@router.get("/{campaign_id}/events", response_class=StreamingResponse, dependencies=[
    require("viewer")], responses={200: {"content": {"text/event-stream": {}}}, **_NOT_FOUND,
                                   429: {"description": "too many streams from this address"}})
def get_campaign_events(campaign_id: IdPath, request: Request,
                        session: SessionDep) -> StreamingResponse:
    """Server-Sent Events: ``progress`` on connect and on every change, until the campaign
    ends (format: :mod:`valverig.api.campaign_events`). At most
    ``VALVERIG_MAX_SSE_PER_ADDRESS`` streams per client address (429 beyond)."""
    svc.get(session, campaign_id)  # 404 before the stream starts
    stream = campaign_events(request.app.state.sessionmaker, campaign_id,
                             is_disconnected=request.is_disconnected,
                             hub=request.app.state.event_hubs)
    return event_stream(request, stream)


@router.get("/{campaign_id}/report.pdf", response_class=Response,
            dependencies=[require("viewer")],
            responses={200: {"content": {PDF: {}}}, **_NOT_FOUND})
def get_campaign_report(campaign_id: IdPath, session: SessionDep) -> Response:
    """The campaign as a PDF: Tables IV and V in the paper's layout with our verdicts beside
    the paper's, the degradation box plots and the nominal traces (the results so far while
    it runs)."""
    from valverig.reports.campaign_report import campaign_pdf

    row = svc.get(session, campaign_id, full=True)
    detail = campaign_detail(session, row)
    pdf = campaign_pdf(detail.model_dump(mode="json"))
    return Response(pdf, media_type=PDF, headers={
        "Content-Disposition": f'inline; filename="campaign-{campaign_id}-report.pdf"'})
