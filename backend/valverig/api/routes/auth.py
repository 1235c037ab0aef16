"""/auth: sign-in for scripts (bearer token) and browsers (session cookie), sign-out, me."""

from __future__ import annotations

from datetime import timedelta
from typing import Annotated

from fastapi import APIRouter, Depends, Request, Response, status
from fastapi.security import OAuth2PasswordRequestForm

from valverig.api import audit_trail
from valverig.api.audit_trail import client_address, request_now
from valverig.api.deps import SessionDep, SettingsDep
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.accounts import LoginToken, Me, SessionPublic, SessionSignIn
from valverig.api.security import (
    PUBLIC,
    CurrentPrincipal,
    clear_session_cookies,
    issued,
    require,
    set_session_cookies,
)
from valverig.auth.principal import Principal
from valverig.db import accounts
from valverig.db.models import User
from valverig.db.session import transaction

router = APIRouter(prefix="/auth", tags=["auth"], route_class=StrictJSONRoute)
NO_STORE = {"Cache-Control": "no-store", "Pragma": "no-cache"}


def _principal(user: User, via: str, **ids: int) -> Principal:
    return Principal(user_id=user.id, name=user.name, role=user.role,  # type: ignore[arg-type]
                     user_role=user.role, via=via, **ids)  # type: ignore[arg-type]


def me_public(p: Principal) -> Me:
    return Me(id=p.user_id, name=p.name, role=p.role, user_role=p.user_role,
              via=p.via, token_id=p.token_id)  # type: ignore[arg-type]


def _sign_in(request: Request, username: str, password: str) -> int:
    """The user's id, or 401/429. A throttled attempt is audited by the service (the request
    has no principal, so the request's own audit row is never written for it)."""
    return accounts.sign_in(request.app.state.sessionmaker, username=username,
                            password=password, address=client_address(request) or "unknown",
                            now=request_now(request),
                            audit_details={"method": request.method,
                                           "path": request.url.path})


@router.post("/token", response_model=LoginToken, dependencies=[PUBLIC],
             responses={401: {"description": "wrong user name or password"},
                        429: {"description": "too many failed attempts (Retry-After); "
                                              "audited as sign_in_throttled"}})
def login_token(request: Request, response: Response, settings: SettingsDep,
                form: Annotated[OAuth2PasswordRequestForm, Depends()]) -> LoginToken:
    """OAuth2 password flow (form fields ``username``, ``password``): a bearer token of the
    user's role, valid ``VALVERIG_LOGIN_TOKEN_HOURS`` (12 h)."""
    user_id = _sign_in(request, form.username, form.password)
    now = request_now(request)
    with transaction(request.app.state.sessionmaker) as s:
        user = accounts.get_user(s, user_id)
        row, raw = accounts.create_token(
            s, user=user, name="login", role=user.role, kind="login", now=now,
            expires_at=now + timedelta(hours=settings.login_token_hours))
        ctx = audit_trail.pending(request)
        if ctx is not None:
            ctx.actor = _principal(user, "token", token_id=row.id)
            ctx.target("tokens", row.id, kind="login")
            audit_trail.write_pending(request, s)
    response.headers.update(NO_STORE)
    issued(request, raw)
    return LoginToken(access_token=raw, expires_at=row.expires_at)


@router.post("/session", response_model=SessionPublic, dependencies=[PUBLIC],
             responses={401: {"description": "wrong user name or password"},
                        429: {"description": "too many failed attempts (Retry-After); "
                                              "audited as sign_in_throttled"}})
def sign_in_session(body: SessionSignIn, request: Request, response: Response,
                    settings: SettingsDep) -> SessionPublic:
    """Sign a browser in: an HttpOnly, SameSite=Strict session cookie (Secure unless served
    over plain HTTP on loopback) and the CSRF token that every write must echo in
    ``X-CSRF-Token`` (also set as the readable ``valverig_csrf`` cookie)."""
    user_id = _sign_in(request, body.username, body.password.get_secret_value())
    now = request_now(request)
    with transaction(request.app.state.sessionmaker) as s:
        user = accounts.get_user(s, user_id)
        row, raw, csrf = accounts.create_session(
            s, user=user, address=client_address(request), now=now,
            ttl=timedelta(hours=settings.session_hours))
        principal = _principal(user, "session", session_id=row.id)
        ctx = audit_trail.pending(request)
        if ctx is not None:
            ctx.actor = principal
            ctx.target("sessions", row.id)
            audit_trail.write_pending(request, s)
    issued(request, raw)
    set_session_cookies(response, request, session_value=raw, csrf_token=csrf,
                        expires_at=row.expires_at, now=now)
    response.headers.update(NO_STORE)
    return SessionPublic(user=me_public(principal), expires_at=row.expires_at, csrf_token=csrf)


@router.delete("/session", status_code=status.HTTP_204_NO_CONTENT,
               dependencies=[require("viewer")])
def sign_out_session(request: Request, session: SessionDep,
                     principal: CurrentPrincipal) -> Response:
    """Sign out: the session is revoked at once and the cookies are cleared."""
    if principal.session_id is not None:
        accounts.revoke_session(session, principal.session_id, now=request_now(request))
        ctx = audit_trail.pending(request)
        if ctx is not None:
            ctx.target("sessions", principal.session_id)
    else:  # a bearer token has no session: nothing changed, nothing to record
        ctx = audit_trail.pending(request)
        if ctx is not None:
            ctx.done = True
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    clear_session_cookies(response, request)
    return response


@router.get("/me", response_model=Me, dependencies=[require("viewer")])
def me(principal: CurrentPrincipal) -> Me:
    """Who is signed in, and the role this request acts with."""
    return me_public(principal)
