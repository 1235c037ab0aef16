"""Found by the second audit of the service: non-Latin-1 download names, profiles without a
simulated actuator, a huge Last-Event-ID, passwords taken as typed, query parameters named
as such in errors."""

from __future__ import annotations

from urllib.parse import unquote

import pytest
from api_builders import demo_ids, job_body, profile_body

from auth_helpers import make_client

P = "/api/v1/profiles"
J = "/api/v1/jobs"


@pytest.mark.parametrize("name", ["阀门 DN100", "Клапан", "valve 😀", "a\u202eb", 'q"uote;x'])
def test_a_profile_csv_downloads_whatever_its_name(client, name):
    r = client.post(P, json=profile_body(name=name))
    assert r.status_code == 201, r.text
    csv = client.get(f"{P}/{r.json()['id']}/csv")
    assert csv.status_code == 200
    disposition = csv.headers["content-disposition"]
    assert disposition.isascii()
    assert unquote(disposition.split("filename*=UTF-8''")[1]) == f"{name}-v1.csv"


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


@pytest.mark.parametrize("name", ["../../etc/passwd", "a/b\\c", "..\\..\\boot.ini"])
def test_a_download_name_never_names_a_directory(client, name):
    """Issue 14, item 8: ``/`` was kept in the plain ``filename=`` (``\\`` was replaced)."""
    r = client.post(P, json=profile_body(name=name))
    assert r.status_code == 201, r.text
    disposition = client.get(f"{P}/{r.json()['id']}/csv").headers["content-disposition"]
    plain = disposition.split('filename="')[1].split('"')[0]
    extended = unquote(disposition.split("filename*=UTF-8''")[1])
    for shown in (plain, extended):
        assert "/" not in shown and "\\" not in shown, disposition
    assert extended == name.replace("/", "_").replace("\\", "_") + "-v1.csv"
