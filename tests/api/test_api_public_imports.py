"""The API is built on the public APIs of FastAPI, pydantic and Starlette only (issue 16):
no private import, no patched validator; what the route class (api.routing, api.strict_json)
does with public features instead keeps the checks of its docstring."""

from __future__ import annotations

import ast
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
from fastapi import APIRouter, Body, Depends, FastAPI, Query
from fastapi.testclient import TestClient
from pydantic import BaseModel

from helpers.api_builders import device_body
from valverig.api import admission
from valverig.api.routing import StrictJSONRoute
from valverig.api.security import PUBLIC

BACKEND = Path(__file__).resolve().parents[2] / "backend"
LIBRARIES = ("fastapi", "pydantic", "pydantic_core", "pydantic_settings", "starlette")


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _library(module: str) -> bool:
    return module.split(".")[0] in LIBRARIES


def private_uses(source: str, where: str = "<source>") -> list[str]:
    """Each use in ``source`` of a private name of the libraries, or of a patched
    ``validate``: ``from fastapi.routing import _x``, ``import starlette._utils``,
    ``from pydantic._internal import x``, ``getattr(field, "_type_adapter")``,
    ``field.validate = ...``."""
    found: list[str] = []
    for node in ast.walk(ast.parse(source)):
        at = f"{where}:{getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Import):
            found += [f"{at}: import {a.name}" for a in node.names
                      if _library(a.name) and any(map(_private, a.name.split(".")))]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and _library(node.module):
            if any(map(_private, node.module.split("."))):
                found.append(f"{at}: from {node.module} import ...")
            found += [f"{at}: from {node.module} import {a.name}" for a in node.names
                      if _private(a.name)]
        elif isinstance(node, ast.Assign | ast.AugAssign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            found += [f"{at}: assigns .validate" for t in targets
                      if isinstance(t, ast.Attribute) and t.attr == "validate"]
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id == "setattr" and len(node.args) >= 2 \
                and isinstance(node.args[1], ast.Constant) and node.args[1].value == "validate":
            found.append(f"{at}: setattr(..., 'validate', ...)")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in ("getattr", "hasattr", "setattr") and len(node.args) >= 2 \
                and isinstance(node.args[1], ast.Constant) \
                and isinstance(node.args[1].value, str) and _private(node.args[1].value):
            # an attribute named in a string is how a private one is reached unnoticed
            found.append(f"{at}: {node.func.id}(..., {node.args[1].value!r})")
    return found


def test_no_module_of_the_backend_uses_a_private_api_of_its_libraries():
    modules = sorted(BACKEND.rglob("*.py"))
    assert len(modules) > 100
    found = [use for path in modules
             for use in private_uses(path.read_text(), str(path.relative_to(BACKEND)))]
    assert found == []


@pytest.mark.parametrize("source", [
    "from fastapi.routing import _effective_route_context_var",
    "from fastapi.routing import APIRoute, _effective_route_context_var as v",
    "import starlette._utils",
    "from pydantic._internal._model_construction import ModelMetaclass",
    "from fastapi._compat import ModelField",
    "def f(field):\n    field.validate = strict",
    "setattr(field, 'validate', strict)",
    "adapter = getattr(field, '_type_adapter', None)",
])
def test_the_check_finds_what_it_is_meant_to(source):
    assert private_uses(source)


@pytest.mark.parametrize("source", [
    "from fastapi.routing import APIRoute, iter_route_contexts",
    "from fastapi import __version__",
    "from valverig._private import x",  # our own modules are ours to organise
    "self._adapter = None",
    "name = getattr(endpoint, '__name__', '')",
    "from __future__ import annotations",
])
def test_the_check_leaves_public_names_alone(source):
    assert private_uses(source) == []


# --- what the public route class keeps -------------------------------------------------------

def test_body_and_path_errors_are_answered_together(client):
    """The strict body check is FastAPI's own body validation: its errors come with the
    path's, in one 422 (as with the patched validator)."""
    r = client.put("/api/v1/devices/not-an-id",
                   json=device_body(serial="X-1", rated_torque_nm="7000"))
    assert r.status_code == 422, r.text
    locs = [d["loc"] for d in r.json()["detail"]]
    assert locs[0] == ["path", "device_id"] and ["body", "rated_torque_nm"] in locs, locs


def test_an_unknown_query_parameter_names_the_operation_with_its_prefix(client):
    r = client.post("/api/v1/devices?dry_run=1", json=device_body(serial="Q-2"))
    assert r.status_code == 422, r.text
    assert "POST /api/v1/devices accepts" in r.json()["detail"][0]["msg"]


def test_the_strict_body_is_documented_as_its_model(app):
    schema = app.openapi()["paths"]["/api/v1/devices"]["post"]["requestBody"]
    assert schema["content"]["application/json"]["schema"] == {
        "$ref": "#/components/schemas/DeviceCreate"}
    assert app.openapi()["paths"]["/api/v1/devices"]["post"]["operationId"] == \
        "create_device_api_v1_devices_post"


class _Point(BaseModel):
    x_mm: float
    n: int


def _small_app() -> FastAPI:
    """Public routes of the route class, one router included twice."""
    router = APIRouter(route_class=StrictJSONRoute, dependencies=[PUBLIC])

    @router.get("/points")
    def points(limit: int = Query(10)) -> dict[str, int]:
        return {"limit": limit}

    @router.post("/points")
    def add_point(point: _Point) -> dict[str, float]:
        """Add a point."""
        return {"x_mm": point.x_mm, "n": point.n}

    app = FastAPI()
    app.state.admission = admission.Admission(unauthenticated_per_address=50,
                                              sse_per_address=5)
    app.include_router(router, prefix="/a")
    app.include_router(router, prefix="/b")
    return app


def test_a_router_included_twice_names_each_inclusion():
    with TestClient(_small_app()) as c:
        assert c.get("/a/points", params={"limit": "3"}).json() == {"limit": 3}
        for prefix in ("/a", "/b"):
            r = c.get(f"{prefix}/points", params={"bogus": "1"})
            assert r.status_code == 422, r.text
            assert f"GET {prefix}/points accepts: limit" in r.json()["detail"][0]["msg"]


def test_the_endpoint_gets_the_strictly_validated_body():
    with TestClient(_small_app()) as c:
        r = c.post("/b/points", json={"x_mm": 2, "n": 3})
        assert r.status_code == 200 and r.json() == {"x_mm": 2.0, "n": 3}
        r = c.post("/b/points", json={"x_mm": "2", "n": 3.0})
        assert r.status_code == 422
        assert [d["loc"] for d in r.json()["detail"]] == [["body", "x_mm"], ["body", "n"]]


def test_a_json_body_in_a_dependency_is_refused_not_read_laxly():
    def reads_a_body(point: _Point = Body()) -> _Point:
        return point

    router = APIRouter(route_class=StrictJSONRoute)
    with pytest.raises(TypeError, match="declare JSON bodies as parameters of the endpoint"):
        @router.post("/points")
        def add(point: _Point = Depends(reads_a_body)) -> None:
            return None


def test_a_streaming_endpoint_with_a_json_body_is_refused():
    router = APIRouter(route_class=StrictJSONRoute)
    with pytest.raises(TypeError, match="streaming endpoint"):
        @router.post("/points")
        async def stream(point: _Point) -> AsyncIterator[_Point]:
            yield point


def test_an_endpoint_is_made_strict_once():
    from valverig.api.strict_json import strict_json_endpoint

    def add(point: _Point) -> None:
        return None

    strict = strict_json_endpoint("/points", add)
    assert strict is not add and strict.__name__ == "add"
    assert strict_json_endpoint("/points", strict) is strict  # a route copied on include
