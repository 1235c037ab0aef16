"""The golden run of a job and a unit's history over the API (issue 17, item 5; item 7's
refusals): marking (technician, audited, one per job), the refusals that store nothing, the
golden run recorded in the snapshots of runs queued afterwards, and `GET /devices/{id}`
listing the unit's runs."""

from __future__ import annotations

import numpy as np
from sqlalchemy import update

from valverig.db import traces
from valverig.db.models import Run, utcnow
from valverig.db.session import transaction

RUNS = "/api/v1/runs"


def _queue(client, job_id: int | None = None) -> int:
    job = job_id or client.get("/api/v1/jobs").json()["items"][0]["id"]
    r = client.post(f"/api/v1/jobs/{job}/runs", json={"rig": "sim-1"})
    assert r.status_code == 202, r.text
    return r.json()["id"]


def _signature_trace(n: int = 400) -> dict[str, np.ndarray]:
    sp = np.concatenate([np.linspace(0.0, 90.0, n), np.linspace(90.0, 0.0, n)])
    return {"time_s": np.arange(2 * n) / 100.0, "setpoint_deg": sp, "angle_deg": sp,
            "torque_nm": 3000.0 + 1000.0 * np.cos(np.radians(sp))}


def _end(db, run_id: int, status: str = "finished", *, trace: bool = True,
         metrics: dict | None = None, abort_reason: str | None = None) -> None:
    """The run as a worker would have left it: ended, with its trace."""
    with transaction(db.sessionmaker) as s:
        if trace:
            data = _signature_trace()
            traces.append_chunk(s, run_id=run_id, seq=0, channels=data)
            s.execute(update(Run).where(Run.id == run_id).values(trace_channels=list(data)))
        s.execute(update(Run).where(Run.id == run_id).values(
            status=status, started_at=utcnow(), finished_at=utcnow(), abort_reason=abort_reason,
            metrics=metrics if metrics is not None else {"torque_rms_error_pct": 1.5}))


def _finished(client, db, **kw) -> int:
    run_id = _queue(client)
    _end(db, run_id, **kw)
    return run_id


def test_a_technician_marks_a_finished_run_golden_and_it_is_audited(client, technician_client,
                                                                    db):
    run_id = _finished(client, db)
    r = technician_client.post(f"{RUNS}/{run_id}/golden")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["id"] == run_id and body["golden"] is True and body["status"] == "finished"
    job_id = body["job_id"]
    assert client.get(f"/api/v1/jobs/{job_id}").json()["golden_run_id"] == run_id
    listed = {j["id"]: j for j in client.get("/api/v1/jobs").json()["items"]}
    assert listed[job_id]["golden_run_id"] == run_id
    assert client.get(f"{RUNS}/{run_id}").json()["golden"] is True
    archive = {r["id"]: r for r in client.get(RUNS).json()["items"]}
    assert archive[run_id]["golden"] is True
    rows = client.get("/api/v1/audit", params={"action": "mark_golden"}).json()["items"]
    assert len(rows) == 1
    row = rows[0]
    assert row["actor"] == "test-technician"
    assert (row["target_type"], row["target_id"]) == ("runs", str(run_id))
    assert row["details"]["job_id"] == job_id
    assert row["details"]["previous_golden_run_id"] is None


def test_one_golden_run_per_job_at_a_time(client, technician_client, db):
    first, second = _finished(client, db), _finished(client, db)
    assert technician_client.post(f"{RUNS}/{first}/golden").status_code == 200
    r = technician_client.post(f"{RUNS}/{second}/golden")
    assert r.status_code == 200, r.text
    job_id = r.json()["job_id"]
    assert client.get(f"/api/v1/jobs/{job_id}").json()["golden_run_id"] == second
    assert client.get(f"{RUNS}/{first}").json()["golden"] is False
    assert client.get(f"{RUNS}/{second}").json()["golden"] is True
    rows = client.get("/api/v1/audit", params={"action": "mark_golden"}).json()["items"]
    assert rows[0]["details"]["previous_golden_run_id"] == first
    # marking the golden run again changes nothing
    assert technician_client.post(f"{RUNS}/{second}/golden").json()["golden"] is True
    assert client.get(f"/api/v1/jobs/{job_id}").json()["golden_run_id"] == second


def test_a_run_that_did_not_finish_cannot_be_golden_and_nothing_is_stored(
        client, technician_client, db):
    queued = _queue(client)
    r = technician_client.post(f"{RUNS}/{queued}/golden")
    assert r.status_code == 409, r.text
    (d,) = r.json()["detail"]
    assert d["type"] == "not_finished" and d["loc"] == ["path", "run_id"]
    assert d["msg"] == (f"run {queued} is queued; only a finished run can be the golden run "
                        "of its job")
    aborted = _finished(client, db, status="aborted", abort_reason="over-pressure: 212 bar")
    r = technician_client.post(f"{RUNS}/{aborted}/golden")
    assert r.status_code == 409
    assert r.json()["detail"][0]["msg"] == (
        f"run {aborted} is aborted (over-pressure: 212 bar); only a finished run can be the "
        "golden run of its job")
    no_trace = _finished(client, db, trace=False)
    r = technician_client.post(f"{RUNS}/{no_trace}/golden")
    assert r.status_code == 409
    assert "without a torque-angle trace" in r.json()["detail"][0]["msg"]
    job = client.get("/api/v1/jobs").json()["items"][0]
    assert job["golden_run_id"] is None
    assert client.get("/api/v1/audit", params={"action": "mark_golden"}).json()["total"] == 0
    assert technician_client.post(f"{RUNS}/999999/golden").status_code == 404


def test_only_a_technician_or_admin_marks_a_golden_run(client, viewer_client, db):
    run_id = _finished(client, db)
    r = viewer_client.post(f"{RUNS}/{run_id}/golden")
    assert r.status_code == 403, r.text
    assert viewer_client.delete(f"{RUNS}/{run_id}/golden").status_code == 403
    assert client.get(f"{RUNS}/{run_id}").json()["golden"] is False
    assert client.post(f"{RUNS}/{run_id}/golden").status_code == 200  # the admin may


def test_unmarking_the_golden_run(client, technician_client, db):
    run_id = _finished(client, db)
    other = _finished(client, db)
    technician_client.post(f"{RUNS}/{run_id}/golden")
    r = technician_client.delete(f"{RUNS}/{other}/golden")
    assert r.status_code == 409, r.text
    assert r.json()["detail"][0]["msg"] == (
        f"run {other} is not the golden run of job {r_job(client, other)} (its golden run "
        f"is run {run_id})")
    r = technician_client.delete(f"{RUNS}/{run_id}/golden")
    assert r.status_code == 200, r.text
    assert r.json()["golden"] is False
    assert client.get(f"/api/v1/jobs/{r.json()['job_id']}").json()["golden_run_id"] is None
    rows = client.get("/api/v1/audit", params={"action": "unmark_golden"}).json()["items"]
    assert [x["target_id"] for x in rows] == [str(run_id)]


def r_job(client, run_id: int) -> int:
    return client.get(f"{RUNS}/{run_id}").json()["job_id"]


def test_runs_queued_after_the_mark_record_the_golden_run_in_their_snapshot(
        client, technician_client, db):
    before = _queue(client)
    assert "golden_run_id" not in client.get(f"{RUNS}/{before}").json()["snapshot"]
    _end(db, before)
    technician_client.post(f"{RUNS}/{before}/golden")
    after = _queue(client)
    assert client.get(f"{RUNS}/{after}").json()["snapshot"]["golden_run_id"] == before


def test_criteria_may_limit_the_signature_deviation(client):
    job = client.get("/api/v1/jobs").json()["items"][0]
    body = {k: job[k] for k in ("profile_id", "device_id", "strategy")}
    body.update(name="with a signature limit",
                criteria={"metrics": {"signature_deviation_pct": {"max": 5, "marginal": 1}}})
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 201, r.text
    assert r.json()["criteria"]["metrics"]["signature_deviation_pct"]["max"] == 5
    assert any("signature_deviation_pct" in t for t in r.json()["criteria_text"])


def test_a_device_lists_its_runs_newest_first(client, viewer_client, db):
    ids = [_queue(client) for _ in range(3)]
    _end(db, ids[0], metrics={"torque_rms_error_pct": 1.25, "signature_deviation_pct": None,
                              "strokes": [{"direction": "open"}], "stable": True})
    client.post(f"{RUNS}/{ids[0]}/golden")
    device_id = client.get(f"{RUNS}/{ids[0]}").json()["device_id"]
    r = viewer_client.get(f"/api/v1/devices/{device_id}")
    assert r.status_code == 200, r.text
    runs = r.json()["runs"]
    assert runs["total"] == 3 and runs["limit"] == 50
    assert [x["id"] for x in runs["items"]] == ids[::-1]
    oldest = runs["items"][-1]
    assert oldest["status"] == "finished" and oldest["golden"] is True
    # the scalar metrics criteria can limit, nothing else
    assert oldest["metrics"] == {"torque_rms_error_pct": 1.25, "signature_deviation_pct": None}
    assert runs["items"][0]["metrics"] == {} and runs["items"][0]["golden"] is False
    r = viewer_client.get(f"/api/v1/devices/{device_id}", params={"runs_limit": 1})
    assert [x["id"] for x in r.json()["runs"]["items"]] == [ids[-1]]
    assert r.json()["runs"]["total"] == 3
    assert r.json()["serial"]  # the device itself as before
