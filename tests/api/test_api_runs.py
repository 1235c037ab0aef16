"""Queueing runs, snapshots, the archive and cancellation."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest
from sqlalchemy import update

from helpers.api_builders import demo_ids, device_body, job_body, profile_body
from valverig.db.models import Run
from valverig.physics.parameters import ControllerSettings, RigParameters

J, RUNS = "/api/v1/jobs", "/api/v1/runs"


def test_queue_demo_job_on_the_only_rig(client):
    job = client.get(J).json()["items"][0]
    r = client.post(f"{J}/{job['id']}/runs")
    assert r.status_code == 202, r.text
    run = r.json()
    assert run["status"] == "queued" and run["rig"] == "sim-1" and run["verdict"] is None
    assert r.headers["location"] == f"/api/v1/runs/{run['id']}"
    snap = run["snapshot"]
    assert snap["profile"]["name"] == "paper-nominal" and snap["profile"]["version"] == 1
    assert len(snap["profile"]["opening"]["angle_deg"]) == 181
    assert snap["device"]["serial"] == "DEMO-SY-5000"
    assert snap["rig"]["parameters"] == RigParameters().model_dump(mode="json")
    assert snap["controller"] == ControllerSettings().model_dump(mode="json")
    assert snap["sequence"]["duration_s"] == pytest.approx(run["expected_duration_s"])
    assert snap["dbc_version"] is None and snap["strategy"] == "pressure_limitation"
    assert snap["criteria"]["torque_rms_error_pct"] == {"max": 5.0, "marginal_above": 4.0}
    assert client.get(f"{RUNS}/{run['id']}").json() == run


def test_table1_max_is_refused_on_sim1_with_the_pressure_needed(client):
    ids = demo_ids(client)
    job = client.post(J, json=job_body(ids["profile:table1-max"], ids["device"])).json()
    r = client.post(f"{J}/{job['id']}/runs", json={"rig": "sim-1"})
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "rig"] and d["type"] == "rig_cannot_reach"
    assert d["ctx"]["pressure_needed_bar"] == pytest.approx(305.6, abs=0.1)
    assert "305.6 bar" in d["msg"]
    assert client.get(RUNS).json()["total"] == 0
    # the job's checks say the same before anybody queues it
    checks = client.get(f"{J}/{job['id']}/checks", params={"rig": "sim-1"}).json()
    assert checks["reach"]["ok"] is False and "reach" in checks["refused"]
    assert checks["reach"]["pressure_needed_bar"] == pytest.approx(305.6, abs=0.1)
    assert checks["reach"]["pressure_limit_bar"] == 250
    # a 400-bar rig reaches it; the 7000-N·m demo device is undersized for 10 kN·m (issue 7:
    # the sizing check), so the run is queued with an override
    client.put("/api/v1/rigs/rig-400", json={"parameters": {"pressure_limit_bar": 400}})
    r = client.post(f"{J}/{job['id']}/runs", json={"rig": "rig-400"})
    assert r.status_code == 422 and r.json()["detail"][0]["type"] == "undersized_device"
    r = client.post(f"{J}/{job['id']}/runs", json={"rig": "rig-400", "override_sizing": True,
                                                    "override_reason": "reach test"})
    assert r.status_code == 202
    assert r.json()["snapshot"]["pressure_needed_bar"] == pytest.approx(305.6, abs=0.1)


def test_rig_must_be_named_when_several_exist(client):
    client.put("/api/v1/rigs/rig-2", json={})
    job = client.get(J).json()["items"][0]
    r = client.post(f"{J}/{job['id']}/runs", json={})
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "rig"] and "rig-2, sim-1" in d["msg"]
    assert d["ctx"]["choices"] == ["rig-2", "sim-1"]
    r = client.post(f"{J}/{job['id']}/runs", json={"rig": "nope"})
    assert r.status_code == 422 and "unknown rig 'nope'" in r.json()["detail"][0]["msg"]
    r = client.post(f"{J}/{job['id']}/runs", json={"rig": "rig-2", "extra": 1})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "extra"]
    assert client.post(f"{J}/999/runs").status_code == 404


def test_controller_rate_and_overrides_are_merged_into_the_snapshot(client):
    ids = demo_ids(client)
    job = client.post(J, json=job_body(ids["profile:paper-nominal"], ids["device"],
                                       controller_overrides={"reversal_hold_s": 0.5})).json()
    snap = client.post(f"{J}/{job['id']}/runs").json()["snapshot"]
    assert snap["controller"]["reversal_hold_s"] == 0.5
    assert snap["controller"]["rate_hz"] == 500.0
    assert snap["controller_overrides"] == {"reversal_hold_s": 0.5}


def test_snapshot_unchanged_after_job_device_and_profile_are_edited(client):
    ids = demo_ids(client)
    prof = client.post("/api/v1/profiles", json=profile_body()).json()
    dev = client.post("/api/v1/devices", json=device_body()).json()
    job = client.post(J, json=job_body(prof["id"], dev["id"])).json()
    run = client.post(f"{J}/{job['id']}/runs").json()
    before = client.get(f"{RUNS}/{run['id']}").json()
    # edit everything the run refers to
    new_prof = client.put(f"/api/v1/profiles/{prof['id']}", json=profile_body(scale=0.5)).json()
    client.put(f"/api/v1/devices/{dev['id']}", json=device_body(model="changed",
                                                                 rated_torque_nm=100,
                                                                 max_allowable_torque_nm=200))
    client.put(f"{J}/{job['id']}", json=job_body(new_prof["id"], ids["device"],
                                                  strategy="flow_control", criteria={}))
    client.put("/api/v1/rigs/sim-1", json={"parameters": {"pressure_limit_bar": 300}})
    after = client.get(f"{RUNS}/{run['id']}").json()
    assert after["snapshot"] == before["snapshot"]
    assert after["profile_id"] == prof["id"] and after["strategy"] == "pressure_limitation"


def _many_runs(client, db, n: int = 6) -> list[int]:
    job = client.get(J).json()["items"][0]
    ids = [client.post(f"{J}/{job['id']}/runs").json()["id"] for _ in range(n)]
    t0 = datetime(2025, 1, 1, tzinfo=UTC)
    verdicts = ["pass", "fail", "marginal", None, "pass", None]
    statuses = ["finished", "finished", "finished", "aborted", "finished", "queued"]
    with db.engine.begin() as conn:
        for i, rid in enumerate(ids):
            conn.execute(update(Run).where(Run.id == rid).values(
                queued_at=t0 + timedelta(hours=i), status=statuses[i % 6],
                verdict=verdicts[i % 6]))
    return ids


def test_archive_filters_sort_and_paging(client, db):
    ids = _many_runs(client, db)
    page = client.get(RUNS, params={"limit": 2}).json()
    assert page["total"] == 6 and [r["id"] for r in page["items"]] == ids[::-1][:2]
    assert "snapshot" not in page["items"][0]
    page2 = client.get(RUNS, params={"limit": 2, "offset": 2}).json()
    assert [r["id"] for r in page2["items"]] == ids[::-1][2:4]
    asc = client.get(RUNS, params={"sort": "queued_at"}).json()
    assert [r["id"] for r in asc["items"]] == ids
    q = client.get(RUNS, params={"verdict": "pass"}).json()
    assert q["total"] == 2
    q = client.get(RUNS, params=[("status", "finished"), ("status", "aborted")]).json()
    assert q["total"] == 5
    assert client.get(RUNS, params={"status": "finished,aborted"}).json()["total"] == 5
    since = "2025-01-01T02:00:00+00:00"
    q = client.get(RUNS, params={"since": since, "until": "2025-01-01T04:00:00Z"}).json()
    assert [r["id"] for r in q["items"]] == [ids[3], ids[2]]
    # an unencoded '+' arrives as a space; it is read as the offset it was meant to be
    q = client.get(f"{RUNS}?since=2025-01-01T05:00:00+00:00").json()
    assert q["total"] == 1
    assert q["items"][0]["queued_at"] == "2025-01-01T05:00:00+00:00"
    for key, value, total in [("rig", "sim-1", 6), ("rig", "other", 0),
                              ("job", client.get(J).json()["items"][0]["id"], 6),
                              ("device", demo_ids(client)["device"], 6), ("device", 999, 0),
                              ("profile_name", "paper-nominal", 6)]:
        assert client.get(RUNS, params={key: value}).json()["total"] == total, key


@pytest.mark.parametrize("params, loc", [
    ({"limit": 501}, ["query", "limit"]), ({"limit": 0}, ["query", "limit"]),
    ({"offset": -1}, ["query", "offset"]), ({"sort": "snapshot"}, ["query", "sort"]),
    ({"status": "exploded"}, ["query", "status"]), ({"verdict": "meh"}, ["query", "verdict"]),
    ({"since": "yesterday"}, ["query", "since"]),
    ({"since": "2025-01-01T00:00:00"}, ["query", "since"]),
    ({"device": "x"}, ["query", "device"]),
])
def test_archive_bad_query_is_422(client, params, loc):
    r = client.get(RUNS, params=params)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == loc


def test_cancel_queued_and_running(client, db):
    job = client.get(J).json()["items"][0]
    a = client.post(f"{J}/{job['id']}/runs").json()["id"]
    b = client.post(f"{J}/{job['id']}/runs").json()["id"]
    r = client.post(f"{RUNS}/{a}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert r.json()["finished_at"] is not None
    assert client.post(f"{RUNS}/{a}/cancel").status_code == 409
    with db.engine.begin() as conn:
        conn.execute(update(Run).where(Run.id == b).values(
            status="running", started_at=datetime.now(UTC)))
    r = client.post(f"{RUNS}/{b}/cancel")
    assert r.status_code == 200
    assert r.json()["status"] == "running" and r.json()["cancel_requested"] is True
    assert client.post(f"{RUNS}/999/cancel").status_code == 404


def test_retired_job_cannot_be_queued(client):
    before = client.get(J).json()["total"]
    job = client.get(J).json()["items"][0]
    client.post(f"{J}/{job['id']}/retire")
    assert client.get(J).json()["total"] == before - 1
    r = client.post(f"{J}/{job['id']}/runs")
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["path", "job_id"]


def test_referenced_rows_cannot_be_deleted(client, db):
    from sqlalchemy import text
    from sqlalchemy.exc import IntegrityError

    job = client.get(J).json()["items"][0]
    client.post(f"{J}/{job['id']}/runs")
    for table, key in [("profiles", job["profile_id"]), ("devices", job["device_id"]),
                       ("jobs", job["id"])]:
        with pytest.raises(IntegrityError), db.engine.begin() as conn:
            conn.execute(text(f"DELETE FROM {table} WHERE id = :k"), {"k": key})
