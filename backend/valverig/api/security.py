"""Authentication and the role of each operation, failing closed.

Credentials: ``Authorization: Bearer <token>`` (scripts; tokens from ``POST /auth/token``
or ``POST /tokens``) or the HttpOnly session cookie of a signed-in browser. Tokens never
travel in a URL: no query parameter is ever read as a credential.

Each route declares who may call it, in its decorator::

    @router.post("", dependencies=[require("technician")])
    @router.get("/health", dependencies=[PUBLIC])

and the app carries one dependency, :func:`enforce_declared_access`, that runs before
everything else on every route. It finds the route's declaration; a route without one is
refused (401 without credentials, else 403) and logged: a forgotten declaration can only
lock an operation, never open it. The role check itself runs before the route's body and
parameters are read (:func:`authorize_before_body`, called by the route class
``api.routing.StrictJSONRoute``), so a 401/403 comes before any 422 or 404: neither a
malformed body nor an id tells an unauthorised client anything. A browser's write (any
method but GET/HEAD/OPTIONS) must echo the session's CSRF token in ``X-CSRF-Token``; a bearer
token needs none (browsers never attach it on their own).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from datetime import datetime
from typing import Annotated, Any

from fastapi import Depends, Request, Response
from fastapi.dependencies.models import Dependant
from fastapi.params import Depends as DependsParam
from fastapi.routing import APIRoute
from fastapi.security import APIKeyCookie, OAuth2PasswordBearer
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from valverig.auth import credentials
from valverig.auth.principal import Principal
from valverig.auth.roles import RANK, ROLES, Role, at_least
from valverig.config import is_loopback
from valverig.db import accounts
from valverig.db.errors import ForbiddenError, UnauthorizedError
from valverig.db.session import transaction
from valverig.physics.errors import Issue

from . import audit_trail
from .audit_trail import request_now
from .deps import READ_METHODS, SessionDep, request_session

log = logging.getLogger("valverig.api.security")

TOKEN_URL = "/api/v1/auth/token"
SESSION_COOKIE = "valverig_session"
CSRF_COOKIE = "valverig_csrf"
CSRF_HEADER = "X-CSRF-Token"

bearer_scheme = OAuth2PasswordBearer(
    tokenUrl=TOKEN_URL, auto_error=False, scheme_name="bearer",
    description="a token from POST /auth/token (user name and password) or POST /tokens")
cookie_scheme = APIKeyCookie(
    name=SESSION_COOKIE, auto_error=False, scheme_name="session",
    description="the browser's session cookie from POST /auth/session; writes also need "
                f"the {CSRF_HEADER} header")


def _unauthenticated(msg: str, *, type_: str = "not_authenticated",
                     error: str | None = None) -> UnauthorizedError:
    err = UnauthorizedError([Issue(("Authorization",), msg)], type=type_)
    if error:
        err.headers = {"WWW-Authenticate": f'Bearer realm="valverig", error="{error}"'}
    return err


def authenticate(request: Request,
                 session: Session | Callable[[], Session] | None = None) -> Principal:
    """The request's principal (once per request), or UnauthorizedError/ForbiddenError.

    ``session``: the request's own session (the role check shares it with the route, so a
    request opens one transaction, not two), or a function that opens it when it is first
    needed (a request without any credentials is refused without touching the database);
    without it a short one of its own."""
    cached: Principal | None = getattr(request.state, "principal", None)
    if cached is not None:
        return cached
    if session is None:
        with request.app.state.sessionmaker() as own:
            return authenticate(request, own)
    now = request_now(request)
    header = request.headers.get("authorization")
    if header is not None:
        scheme, _, value = header.partition(" ")
        value = value.strip()
        if scheme.lower() != "bearer" or not value:
            raise _unauthenticated("send the credentials as Authorization: Bearer <token>",
                                   error="invalid_request")
    elif not request.cookies.get(SESSION_COOKIE):
        raise _unauthenticated("not authenticated: send Authorization: Bearer <token> "
                               "or sign in (POST /api/v1/auth/session)")
    if callable(session):  # credentials to look up: now the session is needed
        session = session()
    if header is not None:
        found = accounts.principal_for_token(session, value, now=now)
        if found is None:
            raise _unauthenticated("the token is unknown, revoked or expired",
                                   type_="invalid_token", error="invalid_token")
        principal, due = found
        if due and principal.token_id is not None:
            if request.method in READ_METHODS:
                # the request's own transaction only reads: the touch commits on its own
                with transaction(request.app.state.sessionmaker) as s:
                    accounts.touch_token(s, principal.token_id, now=now)
            else:
                # a write already holds the write lock (SQLite): a second transaction would
                # wait for it; the touch commits with the write
                accounts.touch_token(session, principal.token_id, now=now)
    else:
        cookie = request.cookies[SESSION_COOKIE]
        check = accounts.principal_for_session(session, cookie, now=now)
        if check is None:
            raise _unauthenticated("the session is unknown, signed out or expired; sign in "
                                   "again", type_="invalid_session")
        if request.method not in READ_METHODS:
            sent = request.headers.get(CSRF_HEADER)
            if not sent or not credentials.matches(sent, check.csrf_hash):
                raise ForbiddenError([Issue((CSRF_HEADER,), "a write with the session cookie "
                                            f"needs the {CSRF_HEADER} header: the csrf_token "
                                            "of the sign-in (also in the valverig_csrf "
                                            "cookie)")], where="header", type="csrf")
        principal = check.principal
    request.state.principal = principal
    return principal


def _check_role(principal: Principal, role: Role) -> None:
    if not at_least(principal.role, role):
        raise ForbiddenError([Issue((), f"this operation needs the role {role}; "
                                    f"{principal.name!r} acts as {principal.role}")],
                             where="role")


class RoleRequirement:
    """A dependency: the request must be authenticated with at least ``role``.

    The check itself already ran before the body was parsed (:func:`authorize_before_body`,
    from the route class): here the principal is cached and this costs nothing. A
    coroutine, so it needs no thread of the pool for that."""

    def __init__(self, role: Role) -> None:
        self.role = role

    def __repr__(self) -> str:
        return f"require({self.role!r})"

    async def __call__(
        self,
        request: Request,
        _bearer: Annotated[str | None, Depends(bearer_scheme)],
        _cookie: Annotated[str | None, Depends(cookie_scheme)],
        session: SessionDep,
    ) -> Principal:
        principal: Principal | None = getattr(request.state, "principal", None)
        if principal is None:
            principal = await run_in_threadpool(authenticate, request, session)
        _check_role(principal, self.role)
        return principal


_REQUIREMENTS = {r: RoleRequirement(r) for r in ROLES}


def require(role: Role) -> Any:
    """The declaration of an operation's role, for a route's ``dependencies=[...]``."""
    return Depends(_REQUIREMENTS[role])


def _public() -> None:
    """No credentials needed (only sign-in and /health)."""


PUBLIC: Any = Depends(_public)

Viewer = Annotated[Principal, Depends(_REQUIREMENTS["viewer"])]
Technician = Annotated[Principal, Depends(_REQUIREMENTS["technician"])]
Admin = Annotated[Principal, Depends(_REQUIREMENTS["admin"])]


async def current_principal(request: Request) -> Principal:
    """The authenticated principal (for routes whose declaration already checked it: no
    thread of the pool is needed to read it)."""
    cached: Principal | None = getattr(request.state, "principal", None)
    if cached is not None:
        return cached
    return await run_in_threadpool(authenticate, request)


CurrentPrincipal = Annotated[Principal, Depends(current_principal)]


def _walk(dependant: Dependant) -> list[Any]:
    out: list[Any] = []
    for d in dependant.dependencies:
        out.append(d.call)
        out.extend(_walk(d))
    return out


def dependant_access(dependant: Dependant) -> str | None:
    """``"public"``, the strongest role a dependant (a route's, with its dependencies)
    requires, or None (nothing declared)."""
    calls = _walk(dependant)
    roles = [c.role for c in calls if isinstance(c, RoleRequirement)]
    if roles:
        return max(roles, key=RANK.__getitem__)
    if _public in calls:
        return "public"
    return None


def declared_access(route: object) -> str | None:
    """``"public"``, the strongest role a route requires, or None (nothing declared)."""
    if not isinstance(route, APIRoute):
        return None
    cached = route.__dict__.get("_valverig_access", "?")
    if cached != "?":
        return cached
    access = dependant_access(route.dependant)
    route.__dict__["_valverig_access"] = access
    return access


def _authorize(request: Request, role: Role) -> None:
    _check_role(authenticate(request, lambda: request_session(request)), role)


async def authorize_before_body(request: Request, access: str | None) -> None:
    """Authenticate and check the declared role before the route's body and parameters are
    read (called by the route class, api.routing): 401/403 before any 422 or 404. It opens
    the request's session (a write's takes the write lock), which the route's session
    dependency then takes over: one transaction per request, as before. Public routes and
    routes without a declaration are left to the app's guard."""
    if access is None or access == "public":
        return
    await run_in_threadpool(_authorize, request, access)  # type: ignore[arg-type]


async def enforce_declared_access(request: Request) -> None:
    """The app-wide first dependency: refuse a route without a declared role; open the
    audit record of a write. A coroutine: it runs on every request and needs no thread of
    the pool (only a route without a declaration authenticates, in a thread)."""
    route = request.scope.get("route")
    access = declared_access(route)
    if access is None:
        await run_in_threadpool(authenticate, request)
        log.error("%s %s declares no role: refused (declare require(...) or PUBLIC)",
                  request.method, getattr(route, "path", request.url.path))
        raise ForbiddenError([Issue((), "this operation declares no role and is refused")],
                             where="role", type="undeclared_role")
    if request.method not in READ_METHODS:
        assert isinstance(route, APIRoute)
        target = route.tags[0] if route.tags else route.path.strip("/").split("/")[0]
        audit_trail.open_context(request, action=route.name, target_type=str(target))


AppGuard: DependsParam = Depends(enforce_declared_access)


# --- cookies -------------------------------------------------------------------------------

def cookies_secure(request: Request) -> bool:
    """Secure cookies unless the service is reached over plain HTTP on a loopback address."""
    server = request.scope.get("server")
    host = server[0] if server else request.url.hostname or ""
    return request.url.scheme == "https" or not is_loopback(str(host))


def set_session_cookies(response: Response, request: Request, *, session_value: str,
                        csrf_token: str, expires_at: datetime, now: datetime) -> None:
    max_age = max(0, int((expires_at - now).total_seconds()))
    secure = cookies_secure(request)
    response.set_cookie(SESSION_COOKIE, session_value, max_age=max_age, path="/",
                        httponly=True, secure=secure, samesite="strict")
    # readable by the page's script, which echoes it in X-CSRF-Token
    response.set_cookie(CSRF_COOKIE, csrf_token, max_age=max_age, path="/",
                        httponly=False, secure=secure, samesite="strict")


def clear_session_cookies(response: Response, request: Request) -> None:
    secure = cookies_secure(request)
    for name, http_only in ((SESSION_COOKIE, True), (CSRF_COOKIE, False)):
        response.delete_cookie(name, path="/", httponly=http_only, secure=secure,
                               samesite="strict")
