"""The input contract at the edges (README "Conventions", issues 3 and 4): every invalid
request answers a 4xx ``{"detail": [{loc, msg, type}]}`` naming what is wrong, never a 500 or
a bare string; credentials and the role are checked before the body is read; JSON bodies are
validated strictly; every response carries the security headers, a 500 too."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest
from sqlalchemy import event
from test_api_access import _ops, dummy_path

from helpers.api_builders import demo_ids, device_body, job_body, profile_body
from helpers.auth import make_client
from valverig.api.security import declared_access
from valverig.auth.roles import RANK

RUNS = "/api/v1/runs"
AUDIT = "/api/v1/audit"
JSON = {"content-type": "application/json"}


def _detail(r: Any) -> list[dict[str, Any]]:
    assert r.headers["content-type"].startswith("application/json"), r.text
    detail = r.json()["detail"]
    assert isinstance(detail, list) and detail, r.text
    for d in detail:
        assert {"loc", "msg", "type"} <= set(d), d
        assert isinstance(d["loc"], list) and d["msg"], d
    return detail


def _only(r: Any, status: int, loc: list[Any], type_: str | None = None) -> dict[str, Any]:
    assert r.status_code == status, r.text
    detail = _detail(r)
    assert [d["loc"] for d in detail] == [loc], detail
    if type_ is not None:
        assert detail[0]["type"] == type_, detail
    return detail[0]


# --- 1. times in the query -------------------------------------------------------------------

OUT_OF_RANGE = [
    ("since", "9999-12-31T23:59:59-14:00"),  # the year 10000 in UTC
    ("until", "0001-01-01T00:00:00+14:00"),  # the year 0 in UTC
    ("since", "0001-01-01T00:00:00+00:01"),
]


@pytest.mark.parametrize("path", [RUNS, AUDIT, "/api/v1/runs.csv"])
@pytest.mark.parametrize(("name", "value"), OUT_OF_RANGE)
def test_a_time_beyond_the_datetime_range_in_utc_is_422(client, path, name, value):
    d = _only(client.get(path, params={name: value}), 422, ["query", name])
    assert "out of range" in d["msg"]


@pytest.mark.parametrize("path", [RUNS, AUDIT])
@pytest.mark.parametrize("value", ["1700000000", "1700000000.5", "2025-01-01T00:00:00",
                                   "2025-01-01", "yesterday", "2025-01-01T00:00:00+01"])
def test_a_time_must_be_iso_8601_with_an_offset(client, path, value):
    d = _only(client.get(path, params={"since": value}), 422, ["query", "since"])
    assert "ISO 8601" in d["msg"] or "offset" in d["msg"]


@pytest.mark.parametrize("path", [RUNS, AUDIT])
def test_since_later_than_until_is_422(client, path):
    d = _only(client.get(path, params={"since": "2025-01-02T00:00:00Z",
                                       "until": "2025-01-02T00:30:00+01:00"}),
              422, ["query", "since"])
    assert "later than" in d["msg"]
    # the same instant is an empty range, not an error; an unencoded "+" is kept
    assert client.get(f"{path}?since=2025-01-02T00:00:00+00:00"
                      "&until=2025-01-02T01:00:00%2B01:00").status_code == 200


@pytest.mark.parametrize("path", [RUNS, AUDIT])
def test_the_ends_of_the_range_in_utc_are_accepted(client, path):
    r = client.get(path, params={"since": "0001-01-01T00:00:00Z",
                                 "until": "9999-12-31T23:59:59.999999+00:00"})
    assert r.status_code == 200, r.text
    r = client.get(path, params={"since": "0001-01-01T00:00:00-00:01"})
    assert r.status_code == 200, r.text


# --- 2. an oversized chunked body ------------------------------------------------------------

@pytest.fixture()
def small_limit_client(database, api_tokens) -> Iterator[Any]:
    from valverig.api.app import create_app
    from valverig.config import Settings

    app = create_app(Settings(database_url=database.url, max_body_bytes=64 * 1024))
    with make_client(app, api_tokens["admin"]) as c:
        yield c


def _chunks() -> Iterator[bytes]:
    yield b'{"name": "'
    for _ in range(20):
        yield b"x" * 8192


@pytest.mark.parametrize(("method", "path"), [
    ("POST", "/api/v1/profiles"), ("POST", "/api/v1/devices"), ("POST", "/api/v1/jobs/1/runs"),
    ("PUT", "/api/v1/rigs/sim-1"), ("POST", "/api/v1/profiles/import?name=big"),
    ("POST", "/api/v1/auth/session"),
])
def test_an_oversized_body_is_413_with_or_without_content_length(small_limit_client, method,
                                                                  path):
    chunked = small_limit_client.request(method, path, content=_chunks(), headers=JSON)
    d = _only(chunked, 413, ["body"], "too_large")
    assert "larger than 65536 bytes" in d["msg"]
    sized = small_limit_client.request(method, path, content=b"".join(_chunks()),
                                       headers=JSON)
    assert sized.status_code == 413 and _detail(sized) == [d]
    # nothing half-done: the rig and the lists are unchanged
    assert small_limit_client.get("/api/v1/devices").json()["total"] == 1


# --- 3. the format of every 4xx --------------------------------------------------------------

def test_an_integer_of_5000_digits_is_a_422_on_the_body(client):
    r = client.post("/api/v1/jobs", content=b'{"profile_id": ' + b"1" * 5000 + b"}",
                    headers=JSON)
    d = _only(r, 422, ["body"], "json_invalid")
    assert "too many digits" in d["msg"]


@pytest.mark.parametrize("depth", [300, 100_000])
def test_json_nested_too_deeply_is_a_422_on_the_body(client, depth):
    r = client.post("/api/v1/jobs", content=b"[" * depth + b"]" * depth, headers=JSON)
    d = _only(r, 422, ["body"], "json_invalid")
    assert "nested" in d["msg"]
    r = client.post("/api/v1/devices", content=b'{"simulation": ' + b"[" * depth
                    + b"]" * depth + b"}", headers=JSON)
    assert r.status_code == 422 and _detail(r)[0]["loc"][0] == "body"


def test_a_lone_surrogate_in_json_text_is_a_422_on_the_body(client):
    r = client.post("/api/v1/devices", content=b'{"serial": "\\ud800"}', headers=JSON)
    d = _only(r, 422, ["body"], "json_invalid")
    assert "Unicode" in d["msg"]


def test_malformed_json_names_the_body_and_the_position(client):
    d = _only(client.post("/api/v1/devices", content=b'{"serial": }', headers=JSON),
              422, ["body"], "json_invalid")
    assert d["ctx"]["position"] == 11 and "character 11" in d["msg"]


def test_multipart_without_a_boundary_names_the_body(client):
    r = client.post("/api/v1/profiles/import", params={"name": "x"}, content=b"a,b\n",
                    headers={"content-type": "multipart/form-data"})
    assert 400 <= r.status_code < 500
    d = _only(r, r.status_code, ["body"])
    assert "boundary" in d["msg"]


def test_method_not_allowed_is_in_the_format_and_keeps_allow(client):
    r = client.delete("/api/v1/profiles/1")
    d = _only(r, 405, ["method"], "method_not_allowed")
    assert "DELETE" in d["msg"]
    assert r.headers["allow"] == "GET, PUT" and "allowed: GET, PUT" in d["msg"]
    r = client.patch("/api/v1/devices")
    assert r.status_code == 405 and set(r.headers["allow"].split(", ")) == {"GET", "POST"}
    _detail(r)


@pytest.mark.parametrize("path", ["/api/v1/nothing-here", "/api/v1/runs/1/nothing",
                                  "/api", "/no-such-file.js", "/css/none.css"])
def test_unknown_paths_are_404_in_the_format(client, path):
    _only(client.get(path), 404, ["path"], "not_found")


# --- 4. strict JSON bodies -------------------------------------------------------------------

@pytest.mark.parametrize(("field", "value"), [
    ("rated_torque_nm", "7000"), ("rated_torque_nm", True), ("supply_pressure_bar", "6"),
    ("model", 12345), ("simulation", {"spring_rate_n_m": "60000"}),
])
def test_device_fields_take_json_types_only(client, field, value):
    r = client.post("/api/v1/devices", json=device_body(serial="STRICT-1", **{field: value}))
    assert r.status_code == 422, r.text
    locs = [d["loc"] for d in _detail(r)]
    assert any(loc[:2] == ["body", field] for loc in locs), locs


@pytest.mark.parametrize("value", ["1", True, 1.0, [1], None])
def test_an_id_must_be_a_json_integer(client, value):
    ids = demo_ids(client)
    body = job_body(ids["profile:paper-nominal"], ids["device"])
    body["profile_id"] = value
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 422, r.text
    assert ["body", "profile_id"] in [d["loc"] for d in _detail(r)]


@pytest.mark.parametrize(("angles", "bad"), [([0, "30", 60, 90], 1), ([0, 30, 60, True], 3)])
def test_curve_points_must_be_json_numbers(client, angles, bad):
    body = profile_body(name="strict-curve", n=4)
    body["opening"]["angle_deg"] = angles
    r = client.post("/api/v1/profiles", json=body)
    assert r.status_code == 422, r.text
    assert [d["loc"] for d in _detail(r)] == [["body", "opening", "angle_deg", bad]]


def test_what_json_naturally_carries_stays_accepted(client):
    # integers for float fields, strings for literals, ISO 8601 text for dates
    r = client.post("/api/v1/devices", json=device_body(
        serial="STRICT-OK", rated_torque_nm=5000, max_allowable_torque_nm=7000,
        supply_pressure_bar=6, simulation={"spring_rate_n_m": 60000}))
    assert r.status_code == 201, r.text
    ids = demo_ids(client)
    body = job_body(ids["profile:paper-nominal"], r.json()["id"], safety_factor=1,
                    sequence=[{"type": "hold", "duration_s": 1}])
    assert client.post("/api/v1/jobs", json=body).status_code == 201
    r = client.post("/api/v1/rigs/sim-1/calibrations", json={
        "sensor": "angle_encoder", "certificate_id": "C-1", "calibrated_on": "2025-01-01",
        "due_on": "2099-01-01"})
    assert r.status_code == 201, r.text
    # query parameters stay text, read laxly
    assert client.get(RUNS, params={"limit": "5", "device": "1"}).status_code == 200


def test_form_fields_stay_lax(anon_client, api_tokens):
    from helpers.auth import TEST_PASSWORD

    r = anon_client.post("/api/v1/auth/token", data={"username": "test-viewer",
                                                     "password": TEST_PASSWORD})
    assert r.status_code == 200, r.text


# --- 5. NUL in the query string and the path -------------------------------------------------

@pytest.mark.parametrize(("path", "name"), [
    ("/api/v1/profiles?name=%00", "name"), ("/api/v1/runs?rig=%00", "rig"),
    ("/api/v1/runs?profile_name=a%00b", "profile_name"), ("/api/v1/audit?user=%00", "user"),
    ("/api/v1/runs?status=fin%00ished", "status"), ("/api/v1/tokens?user=%00", "user"),
    ("/api/v1/runs.csv?rig=%00", "rig"),
])
def test_a_nul_in_a_query_parameter_is_422_naming_it(client, path, name):
    d = _only(client.get(path), 422, ["query", name])
    assert "NUL" in d["msg"]


@pytest.mark.parametrize(("path", "name"), [
    ("/api/v1/rigs/sim%00", "name"), ("/api/v1/runs/1%00", "run_id"),
    ("/api/v1/rigs/%00/calibrations", "name"),
])
def test_a_nul_in_a_path_parameter_is_422_naming_it(client, path, name):
    d = _only(client.get(path), 422, ["path", name])
    assert "NUL" in d["msg"]


# --- 6. unknown query parameters -------------------------------------------------------------

@pytest.mark.parametrize(("method", "path", "name", "accepts"), [
    ("GET", "/api/v1/runs?bogus=1", "bogus", "profile_name"),
    ("GET", "/api/v1/profiles?sort=bogus", "sort", "latest"),
    ("GET", "/api/v1/devices?_=1700000000", "_", "include_retired"),
    ("GET", "/api/v1/runs/1?limit=1", "limit", "none"),
    ("GET", "/api/v1/health?verbose=1", "verbose", "none"),
    ("POST", "/api/v1/devices?dry_run=1", "dry_run", "none"),
])
def test_an_unknown_query_parameter_is_422_listing_the_accepted(client, method, path, name,
                                                                accepts):
    d = _only(client.request(method, path, json=device_body(serial="Q-1")), 422,
              ["query", name], "extra_forbidden")
    assert accepts in d["msg"]
    assert client.get("/api/v1/devices", params={"serial": "Q-1"}).status_code == 422
    assert client.get("/api/v1/devices").json()["total"] == 1  # nothing stored


def test_every_operation_refuses_an_unknown_query_parameter(app, client):
    """Generic: derived from each route's declared parameters, so routes added later are
    covered without listing them."""
    checked = 0
    for method, path, _route in _ops(app):
        if (method, path) == ("DELETE", "/api/v1/auth/session"):
            continue
        r = client.request(method, dummy_path(path) + "?valverig_unknown=1")
        assert r.status_code == 422, (method, path, r.status_code, r.text)
        assert ["query", "valverig_unknown"] in [d["loc"] for d in _detail(r)], (method, path)
        checked += 1
    assert checked >= 30


@pytest.mark.parametrize("sort", ["--id", "-+id", "+-queued_at", "id,id", "nothing", "-"])
def test_a_malformed_sort_is_422(client, sort):
    _only(client.get(RUNS, params={"sort": sort}), 422, ["query", "sort"])


def test_the_csv_export_checks_the_sort_the_same(client):
    _only(client.get("/api/v1/runs.csv", params={"sort": "--id"}), 422, ["query", "sort"])


@pytest.mark.parametrize("sort", ["id", "-id", "queued_at,-id", " -started_at , id", ""])
def test_a_well_formed_sort_is_accepted(client, sort):
    assert client.get(RUNS, params={"sort": sort}).status_code == 200


# --- 7. If-Match with a list of entity tags --------------------------------------------------

def _device(client: Any) -> dict[str, Any]:
    r = client.post("/api/v1/devices", json=device_body(serial="ETAG-1"))
    assert r.status_code == 201, r.text
    return r.json()


@pytest.mark.parametrize("tags", ['"1", "2"', '"7","1"', 'W/"1"', 'W/"5", W/"1"', '"1", ',
                                  '*'])
def test_if_match_takes_a_list_of_tags_and_matches_any(client, tags):
    dev = _device(client)
    r = client.put(f"/api/v1/devices/{dev['id']}", json=device_body(serial="ETAG-1",
                                                                      model="SY-2"),
                   headers={"If-Match": tags})
    assert r.status_code == 200, r.text
    assert r.headers["etag"] == '"2"'


def test_if_match_with_no_current_tag_in_the_list_is_409(client):
    dev = _device(client)
    r = client.put(f"/api/v1/devices/{dev['id']}", json=device_body(serial="ETAG-1"),
                   headers={"If-Match": '"2", "3"'})
    d = _only(r, 409, ["header", "If-Match"], "stale")
    assert "2 or 3" in d["msg"]


@pytest.mark.parametrize("tags", ['"1", banana', '""', ",", '"1" "2"', '"-1"', '"1", *'])
def test_a_malformed_if_match_list_is_422(client, tags):
    dev = _device(client)
    r = client.put(f"/api/v1/devices/{dev['id']}", json=device_body(serial="ETAG-1"),
                   headers={"If-Match": tags})
    _only(r, 422, ["header", "If-Match"])


def test_if_match_lists_on_profiles_jobs_and_rigs(client):
    ids = demo_ids(client)
    pid = ids["profile:paper-nominal"]
    r = client.put(f"/api/v1/profiles/{pid}", json=profile_body(name="paper-nominal"),
                   headers={"If-Match": '"9", "1"'})
    assert r.status_code == 201, r.text
    r = client.put(f"/api/v1/profiles/{pid}", json=profile_body(name="paper-nominal"),
                   headers={"If-Match": '"1", "3"'})
    assert r.status_code == 409, r.text
    job = client.get(f"/api/v1/jobs/{ids['job']}")
    body = {k: job.json()[k] for k in ("name", "description", "profile_id", "device_id",
                                       "strategy", "sequence", "criteria",
                                       "controller_overrides", "safety_factor")}
    r = client.put(f"/api/v1/jobs/{ids['job']}", json=body,
                   headers={"If-Match": f'"0", {job.headers["etag"]}'})
    assert r.status_code == 200, r.text
    rig = client.get("/api/v1/rigs/sim-1")
    r = client.put("/api/v1/rigs/sim-1", json={"description": "edited"},
                   headers={"If-Match": f'W/{rig.headers["etag"]}, "99"'})
    assert r.status_code == 200, r.text
    r = client.put("/api/v1/rigs/sim-1", json={"description": "again"},
                   headers={"If-Match": f'{rig.headers["etag"]}, "99"'})
    assert r.status_code == 409, r.text


# --- 8. credentials and the role before the body ---------------------------------------------

def test_malformed_json_is_401_without_credentials_and_403_below_the_role(
        anon_client, viewer_client, technician_client):
    for body in (b"{bad", b"[" * 10_000, b'{"profile_id": ' + b"9" * 5000 + b"}"):
        r = anon_client.post("/api/v1/devices", content=body, headers=JSON)
        _only(r, 401, ["header", "Authorization"], "not_authenticated")
        assert r.headers["www-authenticate"].startswith("Bearer")
        _only(viewer_client.post("/api/v1/devices", content=body, headers=JSON), 403,
              ["role"], "forbidden")
        assert technician_client.post("/api/v1/devices", content=body,
                                      headers=JSON).status_code == 422
    # unknown query parameters and a NUL are refused after the role check too
    assert anon_client.get("/api/v1/runs?bogus=%00").status_code == 401
    assert viewer_client.get("/api/v1/users?bogus=1").status_code == 403


def test_every_write_checks_the_role_before_the_body(app, anon_client, viewer_client):
    checked = 0
    for method, path, route in _ops(app):
        access = declared_access(route)
        if method == "GET" or access == "public":
            continue
        url = dummy_path(path) + "?valverig_unknown=%00"
        r = anon_client.request(method, url, content=b"{not json", headers=JSON)
        assert r.status_code == 401, (method, path, r.status_code, r.text)
        if RANK["viewer"] < RANK[access]:  # type: ignore[index]
            r = viewer_client.request(method, url, content=b"{not json", headers=JSON)
            assert r.status_code == 403, (method, path, r.status_code, r.text)
        checked += 1
    assert checked >= 15


def test_a_request_has_one_transaction_for_its_work_and_one_short_lookup(app, client,
                                                                        anon_client,
                                                                        technician_client):
    """One transaction per request for its work, on the routes' pool, opened only once the
    request is admitted (a refused one opens none); its credential is looked up in a short
    transaction of its own on the credential pool (api.admission); without credentials,
    neither."""
    engines = {"routes": app.state.engine, "credentials": app.state.auth_engine}
    begins: dict[str, list[int]] = {k: [] for k in engines}
    listeners = {k: (lambda _conn, k=k: begins[k].append(1)) for k in engines}

    client.get("/api/v1/devices")  # a token's first use may record its last use: not counted
    technician_client.get("/api/v1/devices")
    for k, engine in engines.items():
        event.listen(engine, "begin", listeners[k])
    try:
        def count(c: Any, method: str, path: str, **kw: Any) -> tuple[int, int]:
            for b in begins.values():
                b.clear()
            c.request(method, path, **kw)
            return len(begins["routes"]), len(begins["credentials"])

        assert count(client, "GET", "/api/v1/devices") == (1, 1)
        assert count(client, "GET", "/api/v1/runs?bogus=1") == (0, 1)
        assert count(technician_client, "POST", "/api/v1/devices",
                     json=device_body(serial="TX-1")) == (1, 1)
        assert count(technician_client, "POST", "/api/v1/devices", content=b"{bad",
                     headers=JSON) in ((0, 1), (1, 1))
        assert count(anon_client, "POST", "/api/v1/devices", content=b"{bad",
                     headers=JSON) == (0, 0)
        assert count(anon_client, "GET", "/api/v1/devices") == (0, 0)
    finally:
        for k, engine in engines.items():
            event.remove(engine, "begin", listeners[k])
    assert client.get("/api/v1/devices", params={"include_retired": "true"}).json()[
        "total"] == 2


def test_a_refused_request_leaves_no_transaction_open(client, technician_client, viewer_client):
    # a write refused after the access check opened (and locked, on SQLite) its transaction:
    # the next write must not wait for it
    for _ in range(3):
        assert viewer_client.post("/api/v1/devices", json=device_body()).status_code == 403
        assert technician_client.post("/api/v1/devices?x=1", json=device_body()
                                      ).status_code == 422
        assert technician_client.post("/api/v1/devices", content=b"{bad",
                                      headers=JSON).status_code == 422
    r = client.post("/api/v1/devices", json=device_body(serial="AFTER-1"))
    assert r.status_code == 201, r.text


# --- 9. security headers on everything, a 500 too --------------------------------------------

SECURITY_HEADERS = ("content-security-policy", "x-content-type-options", "referrer-policy",
                    "x-frame-options")


def _has_security_headers(r: Any) -> None:
    for h in SECURITY_HEADERS:
        assert h in r.headers, (h, r.status_code, dict(r.headers))
    assert r.headers["x-content-type-options"] == "nosniff"
    assert "unsafe-inline" not in r.headers["content-security-policy"].split("script-src")[1] \
        .split(";")[0]


def test_a_500_carries_the_security_headers_and_no_traceback(app, db):
    from fastapi.testclient import TestClient

    from valverig.api.routing import StrictJSONRoute

    def boom() -> None:
        raise RuntimeError("secret internals")

    app.router.routes.append(StrictJSONRoute("/api/v1/_boom_headers", boom, methods=["GET"]))
    try:
        with TestClient(app, raise_server_exceptions=False) as c:
            r = c.get("/api/v1/_boom_headers")
        assert r.status_code == 500
        assert r.json() == {"detail": [{"loc": [], "msg": "internal server error",
                                        "type": "internal"}]}
        assert "secret" not in r.text and "Traceback" not in r.text
        _has_security_headers(r)
    finally:
        app.router.routes.pop()


def test_every_kind_of_error_carries_the_security_headers(client, anon_client):
    for r in (anon_client.get("/api/v1/devices"), client.get("/api/v1/nothing"),
              client.delete("/api/v1/profiles/1"), client.get("/no-such-file.js"),
              client.get("/api/v1/runs?bogus=1"),
              client.post("/api/v1/devices", content=b"{bad", headers=JSON),
              client.post("/api/v1/profiles/import?name=x", content=b"x",
                          headers={"content-type": "multipart/form-data"}),
              client.get("/api/v1/health"), client.get("/")):
        _has_security_headers(r)
    body = json.dumps({"x": "y" * 5_000_000})
    _has_security_headers(client.post("/api/v1/devices", content=body, headers=JSON))


# profiles without a simulated actuator, a huge Last-Event-ID, passwords as typed, query
# parameters named as such in errors
P = "/api/v1/profiles"
J = "/api/v1/jobs"


def test_a_profile_without_torque_is_refused_at_queue_time_not_a_500(client):
    ids = demo_ids(client)
    body = profile_body(name="no-torque", scale=0.0)
    pid = client.post(P, json=body).json()["id"]
    dev = client.post("/api/v1/devices", json={
        "serial": "NOSIM-1", "model": "m", "manufacturer": "x", "actuator_type": "scotch_yoke",
        "rated_torque_nm": 5000.0, "max_allowable_torque_nm": 7000.0,
        "supply_pressure_bar": 6.0}).json()["id"]
    job = client.post(J, json=job_body(pid, dev)).json()["id"]
    for r in (client.get(f"{J}/{job}/checks"), client.post(f"{J}/{job}/runs", json={})):
        assert r.status_code == 422, r.text
        d = r.json()["detail"][0]
        assert d["type"] == "no_simulated_actuator" and "no torque" in d["msg"]
    assert client.get("/api/v1/runs").json()["total"] == 0
    assert ids["job"]


def test_a_huge_last_event_id_is_a_422(client):
    ids = demo_ids(client)
    run = client.post(f"{J}/{ids['job']}/runs", json={}).json()["id"]
    for bad in ("2147483648", "9223372036854775808", "-2"):
        r = client.get(f"/api/v1/runs/{run}/events", headers={"Last-Event-ID": bad})
        assert r.status_code == 422, bad
        assert r.json()["detail"][0]["loc"] == ["header", "Last-Event-ID"]


def test_a_password_is_taken_exactly_as_typed(app, client, anon_client):
    padded = "  padded-pw1  "
    assert client.post("/api/v1/users", json={"name": "pad", "role": "viewer",
                                              "password": padded}).status_code == 201
    form = anon_client.post("/api/v1/auth/token", data={"username": "pad", "password": padded})
    assert form.status_code == 200, form.text
    browser = make_client(app, base_url="https://testserver")
    assert browser.post("/api/v1/auth/session",
                        json={"username": "pad", "password": padded}).status_code == 200
    assert anon_client.post("/api/v1/auth/token", data={"username": "pad",
                                                        "password": padded.strip()}
                            ).status_code == 401
    r = client.post("/api/v1/users", json={"name": "nul", "role": "viewer",
                                           "password": "abcdefgh\u0000"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "password"]
    r = client.post("/api/v1/users", json={"name": "  spaced  ", "role": "viewer",
                                           "password": "a good password"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "name"]
    r = anon_client.post("/api/v1/auth/token", data={"username": "admin\u0000",
                                                     "password": "x"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "username"]


def test_query_parameters_are_named_as_query_parameters(client):
    ids = demo_ids(client)
    r = client.get(f"{J}/{ids['job']}/checks", params={"rig": "nosuch"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "rig"]
    r = client.get("/api/v1/tokens", params={"user": "nosuch"})
    assert r.status_code == 404 and r.json()["detail"][0]["loc"] == ["query", "user"]
    csv = "angle_deg,opening_torque_nm,closing_torque_nm\n0,100,100\n90,100,100\n"
    r = client.post(f"{P}/import", params={"name": "paper-nominal"}, content=csv,
                    headers={"content-type": "text/csv"})
    assert r.status_code == 409 and r.json()["detail"][0]["loc"] == ["query", "name"]
