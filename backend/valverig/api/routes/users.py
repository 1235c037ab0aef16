"""/users (admin): accounts and their roles. Users are disabled, never deleted."""

from __future__ import annotations

from dataclasses import asdict
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response, status

from valverig.api import audit_trail
from valverig.api.audit_trail import request_now
from valverig.api.deps import IdPath, OffsetQuery, SessionDep
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.accounts import UserCreate, UserPublic, UserUpdate
from valverig.api.schemas.common import Page
from valverig.api.security import CurrentPrincipal, require
from valverig.db import accounts

router = APIRouter(prefix="/users", tags=["users"], route_class=StrictJSONRoute)


@router.get("", response_model=Page[UserPublic], dependencies=[require("admin")])
def list_users(session: SessionDep, limit: Annotated[int, Query(ge=1, le=500)] = 50,
               offset: OffsetQuery = 0) -> Page[UserPublic]:
    rows, total = accounts.list_users(session, limit=limit, offset=offset)
    return Page(items=[UserPublic.model_validate(r) for r in rows], total=total, limit=limit,
                offset=offset)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=UserPublic,
             dependencies=[require("admin")])
def create_user(body: UserCreate, request: Request, response: Response,
                session: SessionDep) -> UserPublic:
    user = accounts.create_user(session, name=body.name, role=body.role,
                                password=body.password.get_secret_value(),
                                now=request_now(request))
    ctx = audit_trail.pending(request)
    if ctx is not None:
        ctx.target("users", user.id, name=user.name, role=user.role)
    response.headers["Location"] = f"/api/v1/users/{user.id}"
    return UserPublic.model_validate(user)


@router.get("/{user_id}", response_model=UserPublic, dependencies=[require("admin")])
def get_user(user_id: IdPath, session: SessionDep) -> UserPublic:
    return UserPublic.model_validate(accounts.get_user(session, user_id))


@router.patch("/{user_id}", response_model=UserPublic, dependencies=[require("admin")])
def update_user(user_id: IdPath, body: UserUpdate, request: Request, session: SessionDep,
                principal: CurrentPrincipal) -> UserPublic:
    """Change the role; disable (signs the user out and revokes all their API tokens for
    good); or set a new password (signs them out and revokes their API tokens unless
    ``keep_tokens``; your own password change keeps the credential of this request). The
    last enabled admin stays one. The audit row counts what was revoked."""
    change = accounts.update_user(
        session, user_id, now=request_now(request), role=body.role, disabled=body.disabled,
        password=None if body.password is None else body.password.get_secret_value(),
        keep_tokens=body.keep_tokens, acting=principal)
    user = change.user
    ctx = audit_trail.pending(request)
    if ctx is not None:
        changed = body.model_dump(exclude_unset=True, exclude={"password"})
        if body.password is not None:
            changed["password"] = "changed"
        if change.revoked is not None:
            changed["revoked"] = asdict(change.revoked)
        ctx.target("users", user.id, name=user.name, **changed)
    return UserPublic.model_validate(user)
