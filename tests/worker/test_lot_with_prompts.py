"""Issue 17 end to end: a technician's day with one job. A lot of three serials of the
job's device model is queued through the API; the lockstep worker (its simulated rig in
this process) runs them in order; each run stops at the job's operator prompt and is
confirmed through the API; every unit is registered on the fly, has its own history, and the
lot's counts and yield say how the day went."""

from __future__ import annotations

import threading

import pytest

from helpers.waiting import wait_for
from valverig.worker.process import Worker, WorkerOptions

SERIALS = ["SN-0101", "SN-0102", "SN-0103"]
PROMPT = "Mount the unit and close the guard door"
SEQUENCE = [{"type": "prompt", "message": PROMPT, "timeout_s": 600.0},
            {"type": "ramp", "target_deg": 15.0}, {"type": "ramp", "target_deg": 0.0}]


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_a_lot_of_three_units_with_a_prompt_each_confirmed_through_the_api(client, db):
    base = client.get("/api/v1/jobs/1").json()
    r = client.post("/api/v1/jobs", json={
        "name": "acceptance, one prompt", "profile_id": base["profile_id"],
        "device_model_id": base["device_model_id"], "strategy": base["strategy"],
        "sequence": SEQUENCE, "criteria": {"metrics": {"torque_rms_error_pct": {"max": 50}}}})
    assert r.status_code == 201, r.text
    job = r.json()
    assert job["device_id"] is None  # no pinned unit: each run names its serial
    r = client.post(f"/api/v1/jobs/{job['id']}/lots", json={"serials": SERIALS,
                                                            "name": "Friday lot"})
    assert r.status_code == 201, r.text
    lot = r.json()
    assert [run["serial"] for run in lot["runs"]] == SERIALS
    assert lot["counts"]["pending"] == 3 and lot["yield_pct"] is None
    run_ids = [run["id"] for run in lot["runs"]]

    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep",
                             max_runs=3))
    w.open()
    t = threading.Thread(target=w.serve_forever, name="production-worker", daemon=True)
    t.start()
    try:
        for run_id in run_ids:  # in the lot's order: each waits for its confirmation
            run = wait_for(lambda run_id=run_id: (g if (g := client.get(
                f"/api/v1/runs/{run_id}").json())["status"] == "waiting_for_operator" else None),
                180, f"run {run_id} at its prompt")
            assert run["prompt"]["message"] == PROMPT and run["prompt"]["step"] == 0
            later = [i for i in run_ids if i > run_id]
            assert all(client.get(f"/api/v1/runs/{i}").json()["status"] == "queued"
                       for i in later)
            r = client.post(f"/api/v1/runs/{run_id}/confirm", json={"step": 0})
            assert r.status_code == 200, r.text
            wait_for(lambda run_id=run_id: client.get(f"/api/v1/runs/{run_id}").json()[
                "status"] in ("finished", "aborted", "cancelled"), 180, f"run {run_id}")
    finally:
        w.stop.set()
        t.join(timeout=60)
    runs = [client.get(f"/api/v1/runs/{i}").json() for i in run_ids]
    assert [(r["status"], r["verdict"]) for r in runs] == [("finished", "pass")] * 3, \
        [r["abort_reason"] for r in runs]
    assert [r["serial"] for r in runs] == SERIALS
    assert [r["snapshot"]["device"]["serial"] for r in runs] == SERIALS
    assert {r["lot_id"] for r in runs} == {lot["id"]}
    got = client.get(f"/api/v1/lots/{lot['id']}").json()
    assert got["counts"] == {"pass": 3, "marginal": 0, "fail": 0, "no_verdict": 0,
                             "pending": 0}
    assert got["yield_pct"] == 100.0
    # each unit was registered on the fly, of the job's model, with its own history
    for r, serial in zip(runs, SERIALS, strict=True):
        unit = client.get(f"/api/v1/devices/{r['device_id']}").json()
        assert unit["serial"] == serial
        assert unit["device_model_id"] == base["device_model_id"]
        assert [x["id"] for x in unit["runs"]["items"]] == [r["id"]]
    # the archive finds the day by lot and by serial prefix
    assert [x["id"] for x in client.get("/api/v1/runs", params={
        "lot": lot["id"], "sort": "id"}).json()["items"]] == run_ids
    assert [x["id"] for x in client.get("/api/v1/runs", params={
        "serial": "sn-010", "sort": "id"}).json()["items"]] == run_ids
    # each confirmation is audited with who confirmed
    audit = client.get("/api/v1/audit", params={"action": "confirm_run"}).json()["items"]
    assert sorted(int(a["target_id"]) for a in audit) == run_ids
