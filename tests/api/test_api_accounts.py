"""/users, /tokens listing, /audit, and who started a run."""

from __future__ import annotations

import pytest
from sqlalchemy import text

from helpers.api_builders import demo_ids, device_body

U, T, A = "/api/v1/users", "/api/v1/tokens", "/api/v1/audit"


def test_admin_creates_lists_and_updates_users(client):
    r = client.post(U, json={"name": "jdoe", "role": "technician", "password": "long enough"})
    assert r.status_code == 201, r.text
    user = r.json()
    assert user["role"] == "technician" and user["disabled"] is False
    assert r.headers["location"] == f"{U}/{user['id']}"
    dup = client.post(U, json={"name": "jdoe", "role": "viewer", "password": "long enough"})
    assert dup.status_code == 409 and dup.json()["detail"][0]["loc"] == ["body", "name"]
    names = [u["name"] for u in client.get(U).json()["items"]]
    assert "jdoe" in names and client.get(U).json()["total"] == 4
    r = client.patch(f"{U}/{user['id']}", json={"role": "viewer", "disabled": True})
    assert r.json()["role"] == "viewer" and r.json()["disabled"] is True
    assert client.get(f"{U}/{user['id']}").json()["name"] == "jdoe"
    assert client.get(f"{U}/987654").status_code == 404


@pytest.mark.parametrize(("body", "loc"), [
    ({"name": "a b", "role": "viewer", "password": "long enough"}, ["body", "name"]),
    ({"name": "ab", "role": "root", "password": "long enough"}, ["body", "role"]),
    ({"name": "ab", "role": "viewer", "password": "short"}, ["body", "password"]),
    ({"name": "ab", "role": "viewer"}, ["body", "password"]),
])
def test_user_validation(client, body, loc):
    r = client.post(U, json=body)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == loc


def test_the_last_admin_stays_one(client):
    me = client.get("/api/v1/auth/me").json()
    r = client.patch(f"{U}/{me['id']}", json={"role": "technician"})
    assert r.status_code == 409 and r.json()["detail"][0]["type"] == "last_admin"
    assert client.patch(f"{U}/{me['id']}", json={"disabled": True}).status_code == 409
    client.post(U, json={"name": "second", "role": "admin", "password": "long enough"})
    assert client.patch(f"{U}/{me['id']}", json={"role": "technician"}).status_code == 200


def test_token_listing_is_per_user_for_non_admins(client, viewer_client, technician_client):
    mine = viewer_client.post(T, json={"name": "mine"}).json()
    theirs = technician_client.post(T, json={"name": "theirs"}).json()
    seen = {t["id"] for t in viewer_client.get(T).json()["items"]}
    assert mine["id"] in seen and theirs["id"] not in seen
    assert all(t["user"] == "test-viewer" for t in viewer_client.get(T).json()["items"])
    assert viewer_client.get(T, params={"user": "test-technician"}).status_code == 403
    # another user's token is "not found" to a non-admin: its existence does not leak
    assert viewer_client.delete(f"{T}/{theirs['id']}").status_code == 404
    every = {t["id"] for t in client.get(T).json()["items"]}
    assert {mine["id"], theirs["id"]} <= every
    only = client.get(T, params={"user": "test-technician"}).json()["items"]
    assert {t["user"] for t in only} == {"test-technician"}
    assert client.delete(f"{T}/{theirs['id']}").status_code == 200
    assert theirs["id"] not in {t["id"] for t in client.get(T).json()["items"]}
    revoked = client.get(T, params={"include_inactive": True}).json()["items"]
    assert any(t["id"] == theirs["id"] and t["revoked_at"] for t in revoked)
    assert all("token" not in t and "token_hash" not in t for t in revoked)


def test_admin_creates_a_token_for_another_user(client):
    r = client.post(T, json={"name": "ci", "user": "test-viewer", "role": "viewer"})
    assert r.status_code == 201 and r.json()["user"] == "test-viewer"
    r = client.post(T, json={"name": "ci", "user": "test-viewer", "role": "admin"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "role"]


def test_every_write_is_in_the_audit_log(client, technician_client, viewer_client):
    dev = technician_client.post("/api/v1/devices", json=device_body()).json()
    technician_client.put(f"/api/v1/devices/{dev['id']}", json=device_body(model="SY-9"))
    technician_client.post("/api/v1/devices", json=device_body())  # 409: not a change
    viewer_client.post("/api/v1/devices", json=device_body(serial="X"))  # 403
    page = client.get(A, params={"user": "test-technician", "target_type": "devices"}).json()
    assert page["total"] == 2
    update, create = page["items"]  # newest first
    assert create["action"] == "create_device" and create["target_id"] == str(dev["id"])
    assert create["actor"] == "test-technician" and create["via"] == "token"
    assert create["client_address"] == "testclient"
    assert create["details"]["serial"] == "SN-0001"
    assert update["action"] == "replace_device" and update["target_id"] == str(dev["id"])
    assert client.get(A, params={"action": "create_device"}).json()["total"] == 1
    assert client.get(A, params={"user": "test-viewer"}).json()["total"] == 0
    since = create["at"]
    assert client.get(A, params={"since": since, "action": "replace_device"}
                      ).json()["total"] == 1
    assert client.get(A, params={"until": since, "target_type": "devices",
                                 "user": "test-technician"}).json()["total"] == 0
    paged = client.get(A, params={"limit": 1, "offset": 1}).json()
    assert len(paged["items"]) == 1 and paged["total"] >= 2
    assert client.get(A, params={"since": "2020-01-01T00:00:00"}).status_code == 422


def test_a_run_records_its_operator(technician_client, client):
    ids = demo_ids(technician_client)
    r = technician_client.post(f"/api/v1/jobs/{ids['job']}/runs", json={})
    assert r.status_code == 202, r.text
    run = r.json()
    assert run["operator"] == "test-technician"
    assert technician_client.get(f"/api/v1/runs/{run['id']}").json()["operator"] == \
        "test-technician"
    entry = client.get(A, params={"action": "queue_run"}).json()["items"][0]
    assert entry["target_type"] == "runs" and entry["target_id"] == str(run["id"])
    assert entry["details"]["job_id"] == ids["job"]
    technician_client.post(f"/api/v1/runs/{run['id']}/cancel")
    cancel = client.get(A, params={"action": "cancel_run"}).json()["items"][0]
    assert cancel["target_id"] == str(run["id"])


def test_sign_in_and_token_changes_are_audited(client, anon_client):
    from helpers.auth import TEST_PASSWORD

    anon_client.post("/api/v1/auth/token", data={"username": "test-viewer",
                                                 "password": TEST_PASSWORD})
    entry = client.get(A, params={"action": "login_token"}).json()["items"][0]
    assert entry["actor"] == "test-viewer" and entry["target_type"] == "tokens"
    tok = client.post(T, json={"name": "x"}).json()
    client.delete(f"{T}/{tok['id']}")
    actions = [e["action"] for e in client.get(A, params={"target_id": str(tok["id"]),
                                                          "target_type": "tokens"}
                                                ).json()["items"]]
    assert actions == ["revoke_token", "create_token"]


def test_the_audit_log_is_append_only(client, db):
    client.post("/api/v1/devices", json=device_body())
    for stmt in ("UPDATE audit_log SET actor = 'someone else'", "DELETE FROM audit_log"):
        with pytest.raises(Exception, match="append-only"), db.engine.begin() as conn:
            conn.execute(text(stmt))
    assert client.get(A).json()["items"][0]["actor"] == "test-admin"


def test_a_token_for_another_user_defaults_to_their_role(client, technician_client):
    for user, role in (("test-viewer", "viewer"), ("test-technician", "technician")):
        r = client.post(T, json={"name": "ci", "user": user})
        assert r.status_code == 201, r.text
        assert r.json()["user"] == user and r.json()["role"] == role
    # a technician's own token, no role named: technician
    r = technician_client.post(T, json={"name": "mine"})
    assert r.status_code == 201 and r.json()["role"] == "technician"


def test_signing_out_with_a_bearer_token_records_nothing(client):
    before = client.get(A, params={"action": "sign_out_session"}).json()["total"]
    assert client.delete("/api/v1/auth/session").status_code == 204
    assert client.get(A, params={"action": "sign_out_session"}).json()["total"] == before


def test_no_run_through_a_job_whose_device_or_profile_is_retired(technician_client, client):
    ids = demo_ids(technician_client)
    job = f"/api/v1/jobs/{ids['job']}/runs"
    profile = technician_client.get(f"/api/v1/jobs/{ids['job']}").json()["profile_id"]
    for kind, key in (("devices", ids["device"]), ("profiles", profile)):
        assert technician_client.post(f"/api/v1/{kind}/{key}/retire", json={}
                                      ).status_code == 200
        r = technician_client.post(job, json={})
        assert r.status_code == 422, r.text
        d = r.json()["detail"][0]
        assert d["type"] == "retired" and "retired" in d["msg"] and kind[:-1] in d["msg"]
        assert technician_client.post(f"/api/v1/{kind}/{key}/retire",
                                      json={"retired": False}).status_code == 200
    assert technician_client.post(job, json={}).status_code == 202


def test_the_demo_data_is_in_the_audit_log(client):
    rows = client.get(A, params={"action": "seed_demo_data"}).json()["items"]
    assert {r["target_type"] for r in rows} == {"rigs", "profiles", "devices", "jobs"}
    assert all(r["actor"] == "system" and r["via"] == "system" for r in rows)
