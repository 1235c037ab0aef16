"""The audit row of a write request, written in the request's own transaction.

The access guard (:func:`valverig.api.security.enforce_declared_access`) opens an
:class:`AuditContext` for every write (POST, PUT, PATCH, DELETE) with defaults taken from
the route: action = the route's name (``create_device``), target type = its first tag
(``devices``), target id = its first path parameter. A route that creates something names
the new id (``audit.target("runs", run.id)``). The request's session dependency adds the row
just before it commits (:func:`write_pending`), so the change and its record commit or roll
back together. Request bodies are never copied into it (they may hold passwords).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Annotated, Any

from fastapi import Depends
from starlette.requests import Request

from valverig.auth.principal import Principal
from valverig.db import audit as audit_svc
from valverig.db.models import utcnow


def client_address(request: Request) -> str | None:
    """The peer's address (a reverse proxy in front makes this the proxy's address)."""
    return request.client.host if request.client else None


def request_now(request: Request) -> datetime:
    """The app's clock (injectable: ``app.state.clock``)."""
    clock = getattr(request.app.state, "clock", None)
    return clock() if clock is not None else utcnow()


@dataclass
class AuditContext:
    action: str
    target_type: str
    target_id: str | None
    client_address: str | None
    details: dict[str, Any] = field(default_factory=dict)
    # set by routes that authenticate a user themselves (sign-in); else the request's user
    actor: Principal | None = None
    done: bool = False

    def target(self, target_type: str, target_id: object, **details: Any) -> None:
        self.target_type = target_type
        self.target_id = None if target_id is None else str(target_id)
        self.details.update(details)


def open_context(request: Request, *, action: str, target_type: str) -> AuditContext:
    params = dict(request.path_params)
    first = next(iter(params.values()), None)
    details: dict[str, Any] = {"method": request.method, "path": request.url.path}
    if request.query_params:
        details["query"] = dict(request.query_params)
    ctx = AuditContext(action=action, target_type=target_type,
                       target_id=None if first is None else str(first),
                       client_address=client_address(request), details=details)
    request.state.audit = ctx
    return ctx


def pending(request: Request) -> AuditContext | None:
    return getattr(request.state, "audit", None)


def write_pending(request: Request, session: Any) -> None:
    """Add the request's audit row to ``session`` (once), if the request is a write."""
    ctx = pending(request)
    if ctx is None or ctx.done:
        return
    actor = ctx.actor or getattr(request.state, "principal", None)
    if actor is None:
        return
    audit_svc.record(session, actor=actor, action=ctx.action, target_type=ctx.target_type,
                     target_id=ctx.target_id, client_address=ctx.client_address,
                     at=request_now(request), details=ctx.details)
    ctx.done = True


def current(request: Request) -> AuditContext:
    """The request's audit context (a detached one for reads, which are not audited)."""
    ctx = pending(request)
    if ctx is None:
        ctx = AuditContext(action="", target_type="", target_id=None, client_address=None,
                           done=True)
    return ctx


AuditDep = Annotated[AuditContext, Depends(current)]
