"""Issue 18 item 1: each run's validity, judged when its worker records its end, by the
limits its rig had when it was queued; a stalled real-time loop comes out degraded with
its reason, and the API and the archive say so beside the verdict."""

from __future__ import annotations

import csv
import io
import time

import pytest
from pypdf import PdfReader
from sqlalchemy import update

from valverig.db.models import Rig, Run
from valverig.db.session import transaction
from valverig.worker.process import Worker, WorkerOptions
from valverig.worker.store import RunStore

SHORT = [{"type": "ramp", "target_deg": 20.0}, {"type": "ramp", "target_deg": 0.0}]


def _job(client) -> int:
    base = client.get("/api/v1/jobs/1").json()
    body = {k: base[k] for k in ("profile_id", "device_id", "strategy")}
    body.update(name="short ramps", sequence=SHORT,
                criteria={"metrics": {"torque_rms_error_pct": {"max": 50.0}}})
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _queue(client, job: int) -> int:
    r = client.post(f"/api/v1/jobs/{job}/runs", json={})
    assert r.status_code == 202, r.text
    return r.json()["id"]


def _run(db, pacing: str, *, stall_every: int = 0, stall_s: float = 0.0) -> Worker:
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing=pacing, max_runs=1))
    w.open()
    if stall_every:
        sample, n = w.rig.sample, [0]

        def stalled():  # the loop stalls now and then, as on a host busy with other work
            n[0] += 1
            if n[0] % stall_every == 0:
                time.sleep(stall_s)
            return sample()

        w.rig.sample = stalled  # type: ignore[method-assign]
    w.serve_forever()
    return w


def test_a_lockstep_run_on_the_simulated_rig_is_valid(client, db):
    run_id = _queue(client, _job(client))
    _run(db, "lockstep")
    run = client.get(f"/api/v1/runs/{run_id}").json()
    assert run["status"] == "finished" and run["verdict"] == "pass", run["abort_reason"]
    assert run["validity"] == "valid" and run["validity_reasons"] == []
    assert run["verdict_label"] == "PASS"
    assert run["loop_timing"]["pacing"] == "lockstep"
    assert run["loop_timing"]["saturated"] == {}


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_a_stalled_real_time_loop_comes_out_degraded_with_its_reason(client, db):
    run_id = _queue(client, _job(client))
    _run(db, "realtime", stall_every=100, stall_s=0.03)
    run = client.get(f"/api/v1/runs/{run_id}").json()
    assert run["status"] == "finished", run["abort_reason"]
    assert run["validity"] in ("degraded", "invalid"), run["loop_timing"]
    reasons = " | ".join(run["validity_reasons"])
    assert "control-loop overruns" in reasons and "worst control period" in reasons
    assert run["verdict_label"].startswith(f"{run['verdict'].upper()} — {run['validity']}: ")
    # the report says it first, before the plots and the numbers
    r = client.get(f"/api/v1/runs/{run_id}/report.pdf")
    assert r.status_code == 200, r.text
    text = " ".join(PdfReader(io.BytesIO(r.content)).pages[0].extract_text().split())
    head = f"Verdict: {run['verdict'].upper()} — {run['validity']}: "
    assert head in text and text.index(head) < text.index("Metrics")
    assert f"Measurement validity: {run['validity']}" in text
    # the archive finds it by its validity, and not among the valid ones
    ids = [r["id"] for r in client.get("/api/v1/runs",
                                       params={"validity": run["validity"]}).json()["items"]]
    assert run_id in ids
    assert run_id not in [r["id"] for r in client.get(
        "/api/v1/runs", params={"validity": "valid"}).json()["items"]]


def test_the_rigs_limits_when_queued_are_the_ones_judged_by(client, db):
    """Outcomes recorded as a worker records them: the limits travel in the snapshot, so a
    rig's limits changed after queueing do not re-judge the run."""
    r = client.put("/api/v1/rigs/sim-1", json={"validity_limits": {
        "overrun_fraction_degraded": 0.0, "overrun_fraction_invalid": 0.0001}})
    assert r.status_code == 200, r.text
    assert r.json()["validity_limits"]["overrun_fraction_invalid"] == 0.0001
    assert r.json()["validity_limits"]["worst_period_invalid_ms"] == 150.0  # the default
    run_id = _queue(client, _job(client))
    snap = client.get(f"/api/v1/runs/{run_id}").json()["snapshot"]
    assert snap["rig"]["validity_limits"]["overrun_fraction_invalid"] == 0.0001
    client.put("/api/v1/rigs/sim-1", json={"validity_limits": {
        "overrun_fraction_degraded": 0.5, "overrun_fraction_invalid": 0.9}})
    store = RunStore(db.engine, worker_id="test-worker", lease_s=30)
    store.register_rig("sim-1")
    claimed = store.claim_next("sim-1")
    assert claimed.run_id == run_id
    stats = {"pacing": "realtime", "periods": 10_000, "samples": 10_000, "overruns": 5,
             "max_ms": 4.0, "error_p99_ms": 0.1, "link": {}}
    store.finish(run_id, status="finished", metrics={}, criteria_results=[], verdict="pass",
                 abort_reason=None, loop_stats=stats)
    run = client.get(f"/api/v1/runs/{run_id}").json()
    assert run["validity"] == "invalid"
    assert run["validity_reasons"] == ["5 control-loop overruns (0.05 % of 10000 periods)"]
    assert run["verdict_label"] == ("PASS — invalid: 5 control-loop overruns (0.05 % of "
                                    "10000 periods)")
    # the archive's CSV says it too, never a bare pass
    rows = list(csv.DictReader(io.StringIO(client.get(
        "/api/v1/runs.csv", params={"validity": "invalid"}).text)))
    assert [(r["id"], r["verdict"], r["validity"], r["verdict_label"]) for r in rows] == [
        (str(run_id), "pass", "invalid", run["verdict_label"])]


def test_runs_recorded_before_are_unjudged_and_filterable(client, db):
    run_id = _queue(client, _job(client))
    with transaction(db.sessionmaker) as s:
        s.execute(update(Run).where(Run.id == run_id).values(status="finished",
                                                              verdict="pass"))
    run = client.get(f"/api/v1/runs/{run_id}").json()
    assert run["validity"] is None and run["verdict_label"] == "PASS"
    got = client.get("/api/v1/runs", params={"validity": "unjudged"}).json()["items"]
    assert [r["id"] for r in got] == [run_id]


@pytest.mark.parametrize(("body", "loc", "says"), [
    ({"worst_period_degraded_ms": 500.0}, ["body", "validity_limits"], "is above"),
    ({"overrun_fraction_invalid": 2.0}, ["body", "validity_limits",
                                         "overrun_fraction_invalid"], "less than or equal"),
    ({"calibration_missing": "ignore"}, ["body", "validity_limits", "calibration_missing"],
     "'degraded' or 'invalid'"),
    ({"made_up": 1}, ["body", "validity_limits", "made_up"], "Extra inputs"),
])
def test_bad_limits_are_a_422_naming_the_field(client, db, body, loc, says):
    before = client.get("/api/v1/rigs/sim-1").json()
    r = client.put("/api/v1/rigs/sim-1", json={"validity_limits": body})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == loc and says in d["msg"], d
    assert client.get("/api/v1/rigs/sim-1").json()["revision"] == before["revision"]
    with db.sessionmaker() as s:
        assert s.get(Rig, before["id"]).validity_limits is None


def test_a_bad_validity_filter_is_a_422(client):
    r = client.get("/api/v1/runs", params={"validity": "great"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "validity"]
