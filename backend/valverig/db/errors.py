"""Errors of the service layer; the API maps each to one HTTP status.

    ServiceError (valverig.errors.ValverigError)
     ├── NotFoundError     the addressed resource does not exist        -> 404
     ├── ConflictError     duplicate key, stale If-Match, wrong state    -> 409
     ├── InvalidError      the input is invalid (carries physics Issues) -> 422
     ├── TooLargeError     the input is larger than the service accepts  -> 413
     ├── UnauthorizedError no valid credentials (WWW-Authenticate)       -> 401
     ├── ForbiddenError    authenticated, but not allowed                -> 403
     ├── ThrottledError    too many failed sign-ins or requests at once  -> 429
     │                      (Retry-After)
     └── UnavailableError  the service is saturated; retry (Retry-After)  -> 503

``loc`` paths are relative to the request body (``("sequence", 0, "target_deg")``); the API
prefixes them with ``"body"``, ``"query"`` or ``"path"``. A physics error becomes a 422 in
one way, :func:`invalid`.
"""

from __future__ import annotations

from valverig.errors import Issue, ValverigError


class ServiceError(ValverigError):
    status_code = 400
    type = "error"

    def __init__(self, issues: list[Issue] | str, *, where: str = "body",
                 type: str | None = None, ctx: dict | None = None):
        super().__init__(issues)
        self.where = where
        if type is not None:
            self.type = type
        self.ctx = ctx
        self.headers: dict[str, str] | None = None


class NotFoundError(ServiceError):
    status_code = 404
    type = "not_found"


class ConflictError(ServiceError):
    status_code = 409
    type = "conflict"


class InvalidError(ServiceError):
    status_code = 422
    type = "value_error"


class TooLargeError(ServiceError):
    status_code = 413
    type = "too_large"


def prefixed(issues: list[Issue], *prefix: str | int) -> list[Issue]:
    """The issues with ``prefix`` put in front of their loc."""
    return [Issue((*prefix, *i.loc), i.reason, i.line, i.column) for i in issues]


def invalid(err: ValverigError, *prefix: str | int, at: tuple[str | int, ...] | None = None,
            says: str = "", where: str = "body", type: str | None = None,
            ctx: dict | None = None) -> InvalidError:
    """The 422 of a physics error (raise it ``from err``): each issue located in the
    request at ``prefix`` + its own loc, or at ``at`` instead of its loc (a field of the
    request that the model's input came from), its reason after ``says`` (``"job 3: "``); a
    CSV issue keeps its line and column."""
    return InvalidError([Issue(at if at is not None else (*prefix, *i.loc), says + i.reason,
                               i.line, i.column) for i in err.issues],
                        where=where, type=type, ctx=ctx)


class UnauthorizedError(ServiceError):
    status_code = 401
    type = "not_authenticated"

    def __init__(self, issues: list[Issue] | str, *, where: str = "header",
                 type: str | None = None, ctx: dict | None = None):
        super().__init__(issues, where=where, type=type, ctx=ctx)
        self.headers = {"WWW-Authenticate": 'Bearer realm="valverig"'}


class ForbiddenError(ServiceError):
    status_code = 403
    type = "forbidden"


class ThrottledError(ServiceError):
    status_code = 429
    type = "throttled"

    def __init__(self, issues: list[Issue] | str, *, retry_after: str, where: str = "body",
                 type: str | None = None):
        super().__init__(issues, where=where, type=type,
                         ctx={"retry_after_s": int(retry_after)})
        self.headers = {"Retry-After": retry_after}


class UnavailableError(ServiceError):
    status_code = 503
    type = "service_busy"

    def __init__(self, issues: list[Issue] | str, *, retry_after: str,
                 where: str = "request"):
        super().__init__(issues, where=where, ctx={"retry_after_s": int(retry_after)})
        self.headers = {"Retry-After": retry_after}
