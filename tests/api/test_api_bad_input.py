"""Bad input never gives a 500 nor a partial write (property-based where it pays)."""

from __future__ import annotations

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers.api_builders import demo_ids, device_body, job_body, profile_body
from valverig.db import profiles as svc
from valverig.db.errors import InvalidError, TooLargeError
from valverig.physics.profiles import MAX_POINTS

HYP = settings(max_examples=40, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture])

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
curve = st.fixed_dictionaries({"angle_deg": st.lists(floats, max_size=12),
                               "torque_nm": st.lists(floats, max_size=12)})
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                 max_size=4),
    max_leaves=12,
)


@given(opening=curve, closing=curve)
@settings(max_examples=300, deadline=None)
def test_profile_validation_accepts_only_valid_curves(opening, closing):
    try:
        p = svc.build_profile(name="p", description="", valve_type="ball",
                              opening_angle_deg=opening["angle_deg"],
                              opening_torque_nm=opening["torque_nm"],
                              closing_angle_deg=closing["angle_deg"],
                              closing_torque_nm=closing["torque_nm"])
    except (InvalidError, TooLargeError) as err:
        assert err.issues and all(i.reason for i in err.issues)
        assert all(i.loc and i.loc[0] in ("opening", "closing", "name") for i in err.issues)
        return
    for c in (p.opening, p.closing):
        assert c.angle_deg[0] == 0.0 and 60.0 <= c.angle_deg[-1] <= 100.0
        assert (c.angle_deg[1:] > c.angle_deg[:-1]).all() and (c.torque_nm >= 0).all()
        assert len(c.angle_deg) <= MAX_POINTS


@given(scale=st.floats(0.0, 5.0), run=st.floats(60.0, 100.0), n=st.integers(2, 300))
@settings(max_examples=60, deadline=None)
def test_profile_validation_accepts_every_well_formed_profile(scale, run, n):
    b = profile_body(n=n, run_deg=run, scale=scale)
    p = svc.build_profile(name="p", description="", valve_type="ball",
                          opening_angle_deg=b["opening"]["angle_deg"],
                          opening_torque_nm=b["opening"]["torque_nm"],
                          closing_angle_deg=b["closing"]["angle_deg"],
                          closing_torque_nm=b["closing"]["torque_nm"])
    assert p.run_deg == run


@given(body=st.dictionaries(st.sampled_from(
    ["name", "opening", "closing", "description", "valve_type", "serial", "x"]), json_values,
    max_size=5))
@HYP
def test_random_json_bodies_never_500(client, body):
    for path in ("/api/v1/profiles", "/api/v1/devices", "/api/v1/jobs", "/api/v1/jobs/1/runs"):
        # json.dumps writes inf as Infinity, which the service must refuse
        r = client.post(path, content=json.dumps(body),
                        headers={"content-type": "application/json"})
        assert r.status_code < 500, (path, body, r.text)
        if r.status_code == 422:
            assert all({"loc", "msg", "type"} <= set(d) for d in r.json()["detail"])


@given(text=st.text(alphabet=st.sampled_from("0123456789.,;-\n\r\t eE+abc\ufeff"), max_size=120))
@HYP
def test_random_csv_never_500(client, text):
    r = client.post("/api/v1/profiles/import", params={"name": "fuzz"}, content=text.encode(),
                    headers={"content-type": "text/csv"})
    assert r.status_code in (201, 409, 413, 422), r.text
    if r.status_code == 422:
        assert r.json()["detail"][0]["msg"]


@given(raw=st.binary(max_size=64))
@HYP
def test_garbage_bytes_as_json_never_500(client, raw):
    r = client.post("/api/v1/devices", content=raw, headers={"content-type": "application/json"})
    assert 400 <= r.status_code < 500


def test_failed_request_writes_nothing(client):
    ids = demo_ids(client)
    before = {p: client.get(p).json()["total"] for p in ("/api/v1/profiles", "/api/v1/devices",
                                                         "/api/v1/jobs", "/api/v1/runs")}
    bad_profile = profile_body()
    bad_profile["closing"]["torque_nm"][3] = -1
    assert client.post("/api/v1/profiles", json=bad_profile).status_code == 422
    assert client.post("/api/v1/devices", json=device_body(serial="DEMO-SY-5000")).status_code \
        == 409
    job = client.post("/api/v1/jobs", json=job_body(ids["profile:table1-max"], ids["device"]))
    assert client.post(f"/api/v1/jobs/{job.json()['id']}/runs").status_code == 422
    after = {p: client.get(p).json()["total"] for p in before}
    assert after == {**before, "/api/v1/jobs": before["/api/v1/jobs"] + 1}


def test_wrong_content_type_and_methods(client):
    r = client.post("/api/v1/devices", content=json.dumps(device_body()),
                    headers={"content-type": "text/plain"})
    assert r.status_code == 422
    assert client.delete("/api/v1/profiles/1").status_code == 405
    assert client.get("/api/v1/nothing-here").status_code == 404


def test_bad_if_match_is_422(client):
    pid = demo_ids(client)["profile:paper-nominal"]
    r = client.put(f"/api/v1/profiles/{pid}", json=profile_body(name="paper-nominal"),
                   headers={"If-Match": "banana"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["header", "If-Match"]


def test_unexpected_errors_are_a_json_500_without_traceback(app, db):
    from fastapi.testclient import TestClient

    from valverig.api.routing import StrictJSONRoute

    def boom() -> None:
        raise RuntimeError("secret internals")

    app.router.routes.append(StrictJSONRoute("/api/v1/_boom_for_test", boom, methods=["GET"]))
    try:
        with TestClient(app, raise_server_exceptions=False) as c:
            r = c.get("/api/v1/_boom_for_test")
        assert r.status_code == 500
        assert r.json() == {"detail": [{"loc": [], "msg": "internal server error",
                                        "type": "internal"}]}
        assert "secret" not in r.text
    finally:
        app.router.routes.pop()


def test_chunked_body_over_the_limit_is_413(client):
    def gen():
        for _ in range(600):
            yield b"x" * 8192

    r = client.post("/api/v1/profiles/import", params={"name": "big"}, content=gen(),
                    headers={"content-type": "text/csv"})
    assert r.status_code == 413
