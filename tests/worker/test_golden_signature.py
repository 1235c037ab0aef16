"""A job's golden run end to end (issue 17, item 5): two lockstep runs of the demo job on the
in-process simulated worker, the first marked golden; the second reports
``signature_deviation_pct`` (the same simulation: zero) and a criterion limiting it is
judged. A golden run whose trace is gone gives the metric no number, with the reason, and
the criterion fails as for any metric not measured."""

from __future__ import annotations

import pytest
from sqlalchemy import delete

from valverig.db.models import RunTraceChunk
from valverig.db.session import transaction
from valverig.worker.process import Worker, WorkerOptions

pytestmark = pytest.mark.timeout(900)

LIMIT = {"max": 1.0, "marginal": 0.5}


def _run_one(client, db, job_id: int) -> dict:
    r = client.post(f"/api/v1/jobs/{job_id}/runs", json={"rig": "sim-1"})
    assert r.status_code == 202, r.text
    run_id = r.json()["id"]
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep", max_runs=1))
    w.open()
    w.serve_forever()  # executes the one queued run, then closes
    run = client.get(f"/api/v1/runs/{run_id}").json()
    assert run["status"] == "finished", run["abort_reason"]
    return run


def _criterion(run: dict) -> dict:
    (c,) = [c for c in run["criteria_results"] if c["name"] == "signature_deviation_pct"]
    return c


def test_a_later_run_reports_its_signature_deviation_from_the_golden_run(client, db):
    demo = client.get("/api/v1/jobs/1").json()
    body = {k: demo[k] for k in ("profile_id", "device_id", "strategy", "sequence")}
    body.update(name="demo with a signature limit",
                criteria={**demo["criteria"],
                          "metrics": {"signature_deviation_pct": LIMIT}})
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 201, r.text
    job_id = r.json()["id"]

    first = _run_one(client, db, job_id)
    # no golden run yet: the metric is not measured (the criterion asks for it, so the run
    # says why), and its criterion fails as for any metric missing
    assert first["metrics"]["signature_deviation_pct"] is None
    assert first["metrics"]["signature_deviation"]["reason"] == (
        "the job had no golden run when this run was queued")
    assert first["metrics"]["signature_deviation"]["golden_run_id"] is None
    assert _criterion(first)["value"] is None and _criterion(first)["outcome"] == "fail"
    r = client.post(f"/api/v1/runs/{first['id']}/golden")
    assert r.status_code == 200, r.text

    second = _run_one(client, db, job_id)
    assert second["snapshot"]["golden_run_id"] == first["id"]
    m = second["metrics"]
    # lockstep with the same seed: the very same trace, so no deviation at all
    assert m["signature_deviation_pct"] == pytest.approx(0.0, abs=1e-9)
    details = m["signature_deviation"]
    assert details["golden_run_id"] == first["id"] and details["reason"] is None
    assert details["opening_pct"] == pytest.approx(0.0, abs=1e-9)
    assert details["closing_pct"] == pytest.approx(0.0, abs=1e-9)
    assert details["bins"] > 300 and details["bin_deg"] == 0.5  # both strokes over 90 deg
    c = _criterion(second)
    assert c["outcome"] == "pass" and c["value"] == pytest.approx(0.0, abs=1e-9)
    assert c["limit"] == LIMIT
    assert second["verdict"] in ("pass", "marginal")
    # the unit's history lists both, with the metric
    device = client.get(f"/api/v1/devices/{second['device_id']}").json()
    items = {x["id"]: x for x in device["runs"]["items"]}
    assert items[first["id"]]["golden"] is True
    assert items[second["id"]]["metrics"]["signature_deviation_pct"] == pytest.approx(
        0.0, abs=1e-9)

    # the golden run's trace gone: no number, the reason, and the criterion fails
    with transaction(db.sessionmaker) as s:
        s.execute(delete(RunTraceChunk).where(RunTraceChunk.run_id == first["id"]))
    third = _run_one(client, db, job_id)
    assert third["metrics"]["signature_deviation_pct"] is None
    assert "has no torque-angle trace" in third["metrics"]["signature_deviation"]["reason"]
    assert _criterion(third)["value"] is None and _criterion(third)["outcome"] == "fail"
    assert third["verdict"] == "fail"
