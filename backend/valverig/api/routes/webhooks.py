"""/webhooks (admins): receivers of run, campaign and lot events, and each delivery's
record. The dispatcher that sends them is :mod:`valverig.services.webhooks`."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, status

from valverig.api import audit_trail
from valverig.api.audit_trail import request_now
from valverig.api.deps import IdPath, OffsetQuery, SessionDep
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.common import Page
from valverig.api.schemas.webhooks import DeliveryPublic, WebhookCreate, WebhookPublic
from valverig.api.security import CurrentPrincipal, require
from valverig.db import webhooks as repo
from valverig.db.errors import InvalidError
from valverig.errors import Issue
from valverig.webhook_targets import check_url, parse_allowed

router = APIRouter(prefix="/webhooks", tags=["webhooks"], route_class=StrictJSONRoute)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=WebhookPublic,
             dependencies=[require("admin")])
def create_webhook(body: WebhookCreate, request: Request, session: SessionDep,
                   principal: CurrentPrincipal) -> WebhookPublic:
    """Register a receiver: each of ``events`` is POSTed to ``url`` as JSON, signed with
    ``secret`` (``X-Valverig-Signature``), retried with back-off for up to an hour. A URL
    on a host the setting ``VALVERIG_WEBHOOK_ALLOWED_HOSTS`` does not allow is refused."""
    allowed = parse_allowed(request.app.state.settings.webhook_allowed_hosts)
    why = check_url(body.url, allowed)
    if why is not None:
        raise InvalidError([Issue(("url",), why)], type="url_not_allowed")
    row = repo.create(session, url=body.url, events=list(body.events), secret=body.secret,
                      description=body.description, created_by=principal.name,
                      now=request_now(request))
    ctx = audit_trail.pending(request)
    if ctx is not None:
        ctx.target("webhooks", row.id, url=row.url, events=row.events)
    return WebhookPublic.model_validate(row)


@router.get("", response_model=Page[WebhookPublic], dependencies=[require("admin")])
def list_webhooks(session: SessionDep, limit: Annotated[int, Query(ge=1, le=500)] = 50,
                  offset: OffsetQuery = 0) -> Page[WebhookPublic]:
    rows, total = repo.list_(session, limit=limit, offset=offset)
    return Page(items=[WebhookPublic.model_validate(r) for r in rows], total=total,
                limit=limit, offset=offset)


@router.get("/{webhook_id}", response_model=WebhookPublic, dependencies=[require("admin")])
def get_webhook(webhook_id: IdPath, session: SessionDep) -> WebhookPublic:
    return WebhookPublic.model_validate(repo.get(session, webhook_id))


@router.delete("/{webhook_id}", response_model=WebhookPublic, dependencies=[require("admin")])
def delete_webhook(webhook_id: IdPath, request: Request, session: SessionDep) -> WebhookPublic:
    """Stop sending to the receiver; its delivery record stays."""
    row = repo.deactivate(session, webhook_id)
    ctx = audit_trail.pending(request)
    if ctx is not None:
        ctx.target("webhooks", row.id, url=row.url)
    return WebhookPublic.model_validate(row)


@router.get("/{webhook_id}/deliveries", response_model=Page[DeliveryPublic],
            dependencies=[require("admin")])
def list_deliveries(
    webhook_id: IdPath, session: SessionDep,
    delivery_status: Annotated[Literal["pending", "delivered", "failed"] | None,
                               Query(alias="status")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50, offset: OffsetQuery = 0,
) -> Page[DeliveryPublic]:
    """Every delivery to the receiver, newest first, with each attempt's outcome."""
    rows, total = repo.deliveries(session, webhook_id, status=delivery_status, limit=limit,
                                  offset=offset)
    return Page(items=[DeliveryPublic.model_validate(r) for r in rows], total=total,
                limit=limit, offset=offset)
