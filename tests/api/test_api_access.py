"""Who may call what: every operation of the app, found by walking its routes and its
OpenAPI schema, so that routes added later are covered without editing this file.

- without credentials every operation but the public ones answers 401 (WWW-Authenticate);
- every route declares its role; a route without a declaration is refused;
- a viewer gets 403 on every write, a technician 403 on every admin operation, and the 403
  comes before any lookup (the path ids here are dummies that exist nowhere: 404 would leak);
- every write goes through the request's session, where its audit row is written.
"""

from __future__ import annotations

import re
from typing import Any

import pytest
from fastapi import APIRouter, FastAPI
from fastapi.routing import APIRoute

from valverig.api.deps import get_session
from valverig.api.security import declared_access
from valverig.auth.roles import RANK

PUBLIC_OPERATIONS = {("POST", "/api/v1/auth/token"), ("POST", "/api/v1/auth/session"),
                     ("GET", "/api/v1/health")}
# writes that any signed-in user makes for themselves (DESIGN.md: tokens, own)
SELF_SERVICE_WRITES = {("POST", "/api/v1/tokens"), ("DELETE", "/api/v1/tokens/{token_id}"),
                       ("DELETE", "/api/v1/auth/session")}
# whatever is added under these later is for admins only
# webhooks: their secrets and the hosts they reach are an admin's (issue 21)
ADMIN_PREFIXES = ("/api/v1/users", "/api/v1/audit", "/api/v1/webhooks")
ADMIN_OPERATIONS = {("PUT", "/api/v1/rigs/{name}")}
# public writes that authenticate the user themselves and write their audit row themselves
SELF_AUDITED = {("POST", "/api/v1/auth/token"), ("POST", "/api/v1/auth/session")}
READS = {"GET", "HEAD", "OPTIONS"}


def api_operations(app: FastAPI) -> list[tuple[str, str, APIRoute]]:
    """(method, path, route) of every FastAPI route of the app."""
    try:  # FastAPI that includes routers lazily
        from fastapi.routing import iter_route_contexts

        pairs = [(rc.original_route, rc.path, rc.methods)
                 for rc in iter_route_contexts(app.routes)]
    except ImportError:  # pragma: no cover - older FastAPI
        pairs = [(r, getattr(r, "path", None), getattr(r, "methods", None))
                 for r in app.routes]
    out = []
    for route, path, methods in pairs:
        if isinstance(route, APIRoute):
            for m in sorted(methods or ()):
                out.append((m, path, route))
    return out


def _ops(app: FastAPI) -> list[tuple[str, str, APIRoute]]:
    return [op for op in api_operations(app) if op[1].startswith("/api/")]


def dummy_path(path: str) -> str:
    # ids that exist nowhere; digits also fit the name patterns (rigs)
    return re.sub(r"\{[^}]+\}", "987654", path)


def call(client: Any, method: str, path: str) -> Any:
    return client.request(method, dummy_path(path))


def test_the_walk_and_the_openapi_schema_agree(app):
    walked = {(m, p) for m, p, r in _ops(app) if r.include_in_schema}
    schema = app.openapi()["paths"]
    documented = {(m.upper(), p) for p, item in schema.items() for m in item
                  if m in {"get", "post", "put", "patch", "delete"}}
    assert walked == documented
    assert len(walked) >= 30


def test_every_route_declares_its_role(app):
    undeclared = [(m, p) for m, p, r in _ops(app) if declared_access(r) is None]
    assert undeclared == [], "declare dependencies=[require(ROLE)] or [PUBLIC] on these"
    public = {(m, p) for m, p, r in _ops(app) if declared_access(r) == "public"}
    assert public == PUBLIC_OPERATIONS


def test_the_role_policy(app):
    """The declarations follow the roles of DESIGN.md sec. 3."""
    for method, path, route in _ops(app):
        access = declared_access(route)
        if (method, path) in PUBLIC_OPERATIONS:
            continue
        admin_only = path.startswith(ADMIN_PREFIXES) or (method, path) in ADMIN_OPERATIONS
        if admin_only:
            assert access == "admin", (method, path, access)
        elif method in READS or (method, path) in SELF_SERVICE_WRITES:
            assert access == "viewer", (method, path, access)
        else:
            assert access is not None and RANK[access] >= RANK["technician"], (method, path)


def test_every_write_is_audited_through_the_request_session(app):
    """A write's audit row is added by the session dependency; a write route without it
    would change data without a record."""
    def uses_session(dependant: Any) -> bool:
        return any(d.call is get_session or uses_session(d) for d in dependant.dependencies)

    missing = [(m, p) for m, p, r in _ops(app)
               if m not in READS and (m, p) not in SELF_AUDITED and not uses_session(r.dependant)]
    assert missing == []


def test_without_credentials_every_operation_answers_401(app, anon_client):
    for method, path, _route in _ops(app):
        if (method, path) in PUBLIC_OPERATIONS:
            continue
        r = call(anon_client, method, path)
        assert r.status_code == 401, (method, path, r.status_code, r.text)
        assert r.headers["www-authenticate"].startswith("Bearer")
        d = r.json()["detail"][0]
        assert d["type"] == "not_authenticated" and d["loc"] == ["header", "Authorization"]


def test_public_operations_answer_without_credentials(anon_client):
    assert anon_client.get("/api/v1/health").status_code == 200
    # wrong credentials: 401 from the sign-in itself, not from an access check
    r = anon_client.post("/api/v1/auth/token", data={"username": "x", "password": "y"})
    assert r.status_code == 401 and r.json()["detail"][0]["type"] == "invalid_credentials"


def test_a_bad_token_answers_401_everywhere(app, anon_client):
    for method, path, _route in _ops(app):
        if (method, path) in PUBLIC_OPERATIONS:
            continue
        r = anon_client.request(method, dummy_path(path),
                                headers={"Authorization": "Bearer vr_not-a-token"})
        assert r.status_code == 401, (method, path)
        assert 'error="invalid_token"' in r.headers["www-authenticate"]


@pytest.mark.parametrize("role", ["viewer", "technician", "admin"])
def test_the_role_matrix(app, role, viewer_client, technician_client, admin_client):
    """Below the declared role: 403 (before any lookup: the ids are dummies). At or above
    it: anything but 401/403 (404 for the dummy ids, 422 for a missing body, ...)."""
    client = {"viewer": viewer_client, "technician": technician_client,
              "admin": admin_client}[role]
    checked = 0
    for method, path, route in _ops(app):
        access = declared_access(route)
        if access == "public" or (method, path) == ("DELETE", "/api/v1/auth/session"):
            continue  # signing out would end this client's credentials for the next calls
        r = call(client, method, path)
        if RANK[role] < RANK[access]:  # type: ignore[index]
            assert r.status_code == 403, (role, method, path, r.status_code, r.text)
            d = r.json()["detail"][0]
            assert d["type"] == "forbidden" and access in d["msg"]
        else:
            assert r.status_code not in (401, 403), (role, method, path, r.status_code, r.text)
        checked += 1
    assert checked >= 25


def test_viewer_is_refused_every_write_and_technician_every_admin_operation(
        app, viewer_client, technician_client):
    for method, path, route in _ops(app):
        if (method, path) in PUBLIC_OPERATIONS | SELF_SERVICE_WRITES:
            continue
        if method not in READS:
            assert call(viewer_client, method, path).status_code == 403, (method, path)
        if declared_access(route) == "admin":
            assert call(technician_client, method, path).status_code == 403, (method, path)


def test_forbidden_comes_before_not_found_and_validation(viewer_client, technician_client,
                                                        anon_client):
    # the role is checked before the body is parsed (api.routing, api.security)
    for body in (b"{not json at all", b'{"serial": 1}'):
        for headers in ({"content-type": "application/json"}, {}):
            r = viewer_client.put("/api/v1/devices/987654", content=body, headers=headers)
            assert r.status_code == 403, r.text
            assert r.json()["detail"][0]["type"] == "forbidden"
            r = anon_client.put("/api/v1/devices/987654", content=body, headers=headers)
            assert r.status_code == 401, r.text
    assert technician_client.put("/api/v1/devices/987654", content=b"{not json at all",
                                 headers={"content-type": "application/json"}
                                 ).status_code == 422
    assert viewer_client.put("/api/v1/devices/987654").status_code == 403
    assert viewer_client.post("/api/v1/runs/abc/cancel").status_code == 403
    assert technician_client.get("/api/v1/users/987654").status_code == 403
    assert technician_client.put("/api/v1/rigs/no-such-rig", json={}).status_code == 403


def test_a_route_without_a_declared_role_is_refused(database, api_tokens):
    from helpers.auth import make_client
    from valverig.api.app import create_app
    from valverig.api.routing import StrictJSONRoute
    from valverig.config import Settings

    app = create_app(Settings(database_url=database.url))
    router = APIRouter(route_class=StrictJSONRoute)

    @router.get("/api/v1/forgotten")
    def forgotten() -> dict[str, str]:
        return {"secret": "data"}

    app.include_router(router)
    assert make_client(app).get("/api/v1/forgotten").status_code == 401
    r = make_client(app, api_tokens["admin"]).get("/api/v1/forgotten")
    assert r.status_code == 403
    assert r.json()["detail"][0]["type"] == "undeclared_role"
