"""/tokens: long-lived, revocable API tokens for scripts. Everyone manages their own;
admins see and revoke everybody's. A token's value is shown once, at creation."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response, status

from valverig.api import audit_trail
from valverig.api.audit_trail import request_now
from valverig.api.deps import IdPath, OffsetQuery, SessionDep
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.accounts import TokenCreate, TokenCreated, TokenPublic
from valverig.api.schemas.common import Page
from valverig.api.security import CurrentPrincipal, issued, require
from valverig.auth.roles import at_least
from valverig.db import accounts
from valverig.db.errors import ForbiddenError, ServiceError
from valverig.db.models import ApiToken
from valverig.errors import Issue

router = APIRouter(prefix="/tokens", tags=["tokens"], route_class=StrictJSONRoute)


def token_public(row: ApiToken, now: datetime) -> TokenPublic:
    return TokenPublic.model_validate({
        **{k: getattr(row, k) for k in ("id", "name", "kind", "role", "prefix", "created_at",
                                        "expires_at", "revoked_at", "last_used_at")},
        "user": row.user.name,
        "active": row.revoked_at is None and row.expires_at > now,
    })


@router.get("", response_model=Page[TokenPublic], dependencies=[require("viewer")])
def list_tokens(
    request: Request, session: SessionDep, principal: CurrentPrincipal,
    user: Annotated[str | None, Query(description="admins: one user's tokens")] = None,
    include_inactive: Annotated[bool, Query(description="also revoked and expired")] = False,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: OffsetQuery = 0,
) -> Page[TokenPublic]:
    """Your tokens; an admin sees everybody's (``user`` narrows to one)."""
    now = request_now(request)
    is_admin = at_least(principal.role, "admin")
    if user is not None and user != principal.name and not is_admin:
        raise ForbiddenError([Issue(("user",), "only an admin lists other users' tokens")],
                             where="query")
    if user is not None:
        try:
            user_id: int | None = accounts.get_user_by_name(session, user).id
        except ServiceError as err:
            err.where = "query"
            raise
    else:
        user_id = None if is_admin else principal.user_id
    rows, total = accounts.list_tokens(session, user_id=user_id,
                                       include_inactive=include_inactive, now=now,
                                       limit=limit, offset=offset)
    return Page(items=[token_public(r, now) for r in rows], total=total, limit=limit,
                offset=offset)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=TokenCreated,
             dependencies=[require("viewer")])
def create_token(body: TokenCreate, request: Request, response: Response,
                 session: SessionDep, principal: CurrentPrincipal) -> TokenCreated:
    """A new token, its role at most the one you act with (a token cannot mint a stronger
    one); shown once: store it now."""
    now = request_now(request)
    row, raw = accounts.mint_token(session, creator=principal, name=body.name, role=body.role,
                                   expires_days=body.expires_days, now=now,
                                   user_name=body.user)
    ctx = audit_trail.pending(request)
    if ctx is not None:
        ctx.target("tokens", row.id, name=row.name, role=row.role, user=row.user.name,
                   expires_at=row.expires_at.isoformat())
    response.headers["Cache-Control"] = "no-store"
    issued(request, raw)
    return TokenCreated.model_validate({**token_public(row, now).model_dump(), "token": raw})


@router.delete("/{token_id}", response_model=TokenPublic, dependencies=[require("viewer")])
def revoke_token(token_id: IdPath, request: Request, session: SessionDep,
                 principal: CurrentPrincipal) -> TokenPublic:
    """Revoke one of your tokens (admins: anybody's); refused from the next request on."""
    now = request_now(request)
    owner = None if at_least(principal.role, "admin") else principal.user_id
    row = accounts.revoke_token(session, token_id, now=now, owner_id=owner)
    return token_public(row, now)
