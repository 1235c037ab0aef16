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
method but GET/HEAD/OPTIONS) must echo the session's CSRF token in ``X-CSRF-Token`` and come
from a page of this service's origin (``Origin``); a bearer token needs neither (browsers
never attach it on their own).

Credentials are looked up within the admission limits of :mod:`valverig.api.admission`: on
a connection pool of their own, a few at a time, a refused credential remembered so that
repeating it costs no lookup.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from datetime import datetime
from typing import Annotated, Any, Literal
from urllib.parse import urlsplit

from fastapi import Depends, Request, Response
from fastapi.dependencies.models import Dependant
from fastapi.params import Depends as DependsParam
from fastapi.routing import APIRoute
from fastapi.security import APIKeyCookie, OAuth2PasswordBearer
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from valverig.auth import credentials
from valverig.auth.principal import Principal
from valverig.auth.roles import RANK, ROLES, Role, at_least
from valverig.config import is_loopback
from valverig.db import accounts
from valverig.db.errors import ForbiddenError, UnauthorizedError
from valverig.errors import Issue

from . import audit_trail
from .audit_trail import client_address, request_now
from .deps import READ_METHODS, SessionDep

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


@dataclass(frozen=True)
class _Credential:
    kind: Literal["token", "session"]
    value: str
    digest: str


def _credential(request: Request) -> _Credential:
    """The request's credential, read from its headers (no database); 401 without one."""
    header = request.headers.get("authorization")
    if header is not None:
        scheme, _, value = header.partition(" ")
        value = value.strip()
        if scheme.lower() != "bearer" or not value:
            raise _unauthenticated("send the credentials as Authorization: Bearer <token>",
                                   error="invalid_request")
        return _Credential("token", value, credentials.digest(value))
    cookie = request.cookies.get(SESSION_COOKIE)
    if not cookie:
        raise _unauthenticated("not authenticated: send Authorization: Bearer <token> "
                               "or sign in (POST /api/v1/auth/session)")
    return _Credential("session", cookie, credentials.digest(cookie))


def _refused(cred: _Credential) -> UnauthorizedError:
    if cred.kind == "token":
        return _unauthenticated("the token is unknown, revoked or expired",
                                type_="invalid_token", error="invalid_token")
    return _unauthenticated("the session is unknown, signed out or expired; sign in again",
                            type_="invalid_session")


def _own_origin_hosts(request: Request) -> set[str]:
    hosts = {h for h in (request.headers.get("host"),) if h}
    server = request.scope.get("server")
    if server:
        hosts.add(f"{server[0]}:{server[1]}")
    return {h.lower() for h in hosts}


def check_origin(request: Request) -> None:
    """A write with the session cookie from a page of another origin is refused (403),
    beside the CSRF token: a browser names the page's origin in ``Origin``. Allowed: no
    ``Origin`` (not a cross-origin browser request), this service's own origin, and the
    origins of ``VALVERIG_CORS_ORIGINS``."""
    origin = request.headers.get("origin")
    if origin is None:
        return
    allowed = set(getattr(request.app.state.settings, "cors_origins", None) or [])
    if origin in allowed:
        return
    parsed = urlsplit(origin) if origin != "null" else None
    if parsed is not None and parsed.scheme in ("http", "https") and \
            parsed.netloc.lower() in _own_origin_hosts(request):
        return
    raise ForbiddenError([Issue(("Origin",), f"a write with the session cookie from the "
                                f"origin {origin!r} is refused: only this service's own pages "
                                "(or VALVERIG_CORS_ORIGINS) may write with it")],
                         where="header", type="foreign_origin")


@dataclass(frozen=True)
class _Found:
    """What the database says of a credential: its principal (None: refused), whether a
    token's last use is due for recording, and a session's CSRF digest."""

    principal: Principal | None
    due: bool = False
    csrf_hash: str | None = None


def _find(request: Request, cred: _Credential, touch: bool) -> _Found:
    """Look the credential up on the credential pool (``app.state.auth_sessionmaker``): its
    own short session, closed before this returns, so a refused request holds a
    connection only for its own lookup. ``touch``: record a due token use now (a read's).
    Runs in a thread."""
    now = request_now(request)
    with request.app.state.auth_sessionmaker() as session:
        if cred.kind == "token":
            found = accounts.principal_for_token(session, cred.value, now=now)
            if found is None:
                return _Found(None)
            principal, due = found
            if due and touch and principal.token_id is not None:
                _touch_now(session, principal.token_id, now)
                due = False
            return _Found(principal, due)
        check = accounts.principal_for_session(session, cred.value, now=now)
        if check is None:
            return _Found(None)
        return _Found(check.principal, csrf_hash=check.csrf_hash)


def _accept(request: Request, cred: _Credential, found: _Found) -> Principal:
    """The request's principal from the lookup, with the checks that are the request's own:
    a refusal remembered, a browser write's CSRF token and origin, a write's record of a
    token's use (in the write's own transaction)."""
    admission = request.app.state.admission
    if found.principal is None:
        admission.refused.add(cred.digest)
        raise _refused(cred)
    write = request.method not in READ_METHODS
    if cred.kind == "session" and write:
        sent = request.headers.get(CSRF_HEADER)
        if not sent or found.csrf_hash is None or not credentials.matches(sent,
                                                                           found.csrf_hash):
            raise ForbiddenError([Issue((CSRF_HEADER,), "a write with the session cookie "
                                        f"needs the {CSRF_HEADER} header: the csrf_token of "
                                        "the sign-in (also in the valverig_csrf cookie)")],
                                 where="header", type="csrf")
        check_origin(request)
    if found.due and write and found.principal.token_id is not None:
        # a write holds the write lock for its whole transaction (SQLite): the touch commits
        # with it, or not at all when the write is refused
        request.state.touch_token = (found.principal.token_id, request_now(request))
    admission.known.add(cred.digest)
    request.state.principal = found.principal
    return found.principal


def _touch_now(session: Session, token_id: int, now: datetime) -> None:
    """Record a read's use of a token, if the database takes it at once: the credential
    pool waits only briefly for a lock, and a use not recorded now is recorded by a later
    request (it stays due)."""
    try:
        accounts.touch_token(session, token_id, now=now)
        session.commit()
    except OperationalError as err:
        session.rollback()
        log.debug("last use of token %s not recorded now: %s", token_id, err)


def issued(request: Request, raw: str) -> None:
    """A credential this service just issued (a sign-in, a new token): known from the start,
    so its first requests are not counted as unauthenticated (api.admission)."""
    request.app.state.admission.known.add(credentials.digest(raw))


def authenticate(request: Request) -> Principal:
    """The request's principal (once per request), or UnauthorizedError/ForbiddenError,
    without the admission limits (for the rare caller outside the route class)."""
    cached: Principal | None = getattr(request.state, "principal", None)
    if cached is not None:
        return cached
    cred = _credential(request)
    return _accept(request, cred, _find(request, cred, request.method in READ_METHODS))


async def authenticate_admitted(request: Request) -> Principal:
    """The request's principal, within the admission limits (:mod:`api.admission`): no
    credential or a credential refused before: 401 at once, no database. Else one lookup on
    the credential pool, shared by the concurrent requests with that credential, a few at
    a time (429 or 503 after a bounded wait); a lookup of a credential not accepted before
    takes one of the client address's unauthenticated slots (429 beyond)."""
    cached: Principal | None = getattr(request.state, "principal", None)
    if cached is not None:
        return cached
    cred = _credential(request)
    admission = request.app.state.admission
    if cred.digest in admission.refused:
        raise _refused(cred)
    touch = request.method in READ_METHODS
    if admission.checking(cred.digest) is not None:  # the same credential, being checked
        found = await admission.check_once(cred.digest, _never)
    elif cred.digest in admission.known:
        # accepted before: its own lookups, not counted as unauthenticated (still looked
        # up: a revocation takes effect at once)
        async def check_known() -> _Found:
            async with admission.known_lookups.slot():
                return await run_in_threadpool(_find, request, cred, touch)

        found = await admission.check_once(cred.digest, check_known)
    else:
        with admission.unauthenticated.slot(client_address(request) or "unknown"):
            async def check() -> _Found:
                async with admission.lookups.slot():
                    return await run_in_threadpool(_find, request, cred, touch)

            found = await admission.check_once(cred.digest, check)
    return _accept(request, cred, found)


async def _never() -> _Found:  # pragma: no cover - check_once found the running lookup
    raise AssertionError("a credential check under way was expected")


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
            principal = await authenticate_admitted(request)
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
    return await authenticate_admitted(request)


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


async def authorize_before_body(request: Request, access: str | None) -> None:
    """Authenticate and check the declared role before the route's body and parameters are
    read (called by the route class, api.routing): 401/403 before any 422 or 404. The
    lookup has a session of its own, on the credential pool; the route's session is opened
    only once the request is admitted. Public routes and routes without a declaration are
    left to the app's guard."""
    if access is None or access == "public":
        return
    _check_role(await authenticate_admitted(request), access)  # type: ignore[arg-type]


async def enforce_declared_access(request: Request) -> None:
    """The app-wide first dependency: refuse a route without a declared role; open the
    audit record of a write. A coroutine: it runs on every request and needs no thread of
    the pool (only a route without a declaration authenticates, in a thread)."""
    route = request.scope.get("route")
    access = declared_access(route)
    if access is None:
        await authenticate_admitted(request)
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
