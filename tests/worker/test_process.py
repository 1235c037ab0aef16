"""The control worker process against the database: a job end to end through the API in
lockstep (both strategies, both databases), a worker killed mid-run, and many workers on
PostgreSQL."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from sqlalchemy import select, update

from valverig.db import traces
from valverig.db.models import Run
from valverig.physics import RunSpec, simulate
from valverig.worker.process import Worker, WorkerOptions


def _worker(db, rig: str = "sim-1", **kw) -> Worker:
    w = Worker(WorkerOptions(rig=rig, database_url=db.url, pacing="lockstep", **kw))
    w.open()
    return w


def _job(client, strategy: str) -> int:
    base = client.get("/api/v1/jobs/1").json()
    if base["strategy"] == strategy:
        return 1
    body = {k: base[k] for k in ("profile_id", "device_id", "sequence", "criteria")}
    body.update(name=f"demo, {strategy}", strategy=strategy)
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 201, r.text
    return r.json()["id"]


@pytest.mark.parametrize("strategy", ["pressure_limitation", "flow_control"])
def test_a_job_runs_end_to_end_through_the_api_in_lockstep(client, db, strategy):
    job = _job(client, strategy)
    r = client.post(f"/api/v1/jobs/{job}/runs", json={})
    assert r.status_code == 202, r.text
    run_id = r.json()["id"]
    w = _worker(db, max_runs=1)
    w.serve_forever()
    run = client.get(f"/api/v1/runs/{run_id}").json()
    assert run["status"] == "finished", run.get("abort_reason")
    m = run["metrics"]
    offline = simulate(RunSpec(strategy=strategy))
    assert m["torque_rms_error_pct"] == pytest.approx(offline.metrics.torque_rms_error_pct)
    assert m["torque_rms_error_pct"] < (3.0 if strategy == "pressure_limitation" else 5.0)
    names = {c["name"] for c in run["criteria_results"]}
    assert {"torque_rms_error_pct", "torque_peak_error_pct", "final_position_error_deg"} <= names
    assert all(c["outcome"] in ("pass", "marginal", "fail") for c in run["criteria_results"])
    if strategy == "pressure_limitation":
        assert run["verdict"] == "pass"
    else:
        assert run["verdict"] in ("pass", "marginal", "fail")
    with db.sessionmaker() as s:
        tr = traces.read_trace(s, run_id=run_id)
    assert len(tr["time_s"]) == int(np.floor(24.96918 * 500)) + 1
    np.testing.assert_array_equal(tr["torque_nm"], offline.trace["torque_nm"])
    blf = client.get(f"/api/v1/runs/{run_id}/can.blf")
    assert blf.status_code == 200, blf.text
    assert len(blf.content) > 10_000


def _queue(client, n: int, sequence: list[dict], rig: str = "sim-1") -> list[int]:
    base = client.get("/api/v1/jobs/1").json()
    body = {k: base[k] for k in ("profile_id", "device_id", "strategy", "criteria")}
    body.update(name="short", sequence=sequence)
    job = client.post("/api/v1/jobs", json=body).json()["id"]
    ids = []
    for _ in range(n):
        r = client.post(f"/api/v1/jobs/{job}/runs", json={"rig": rig})
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    return ids


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_a_killed_worker_leaves_an_honest_aborted_run_and_frees_the_rig(client, db, tmp_path):
    long_run, next_run = _queue(client, 2, [{"type": "hold", "duration_s": 600.0}])
    env = {**os.environ, "VALVERIG_DATABASE_URL": db.url}
    log = tmp_path / "worker.log"
    proc = subprocess.Popen([sys.executable, "-m", "valverig.cli", "worker", "--rig", "sim-1",
                             "--simulated", "--realtime", "--lease-s", "3"], env=env,
                            stdout=subprocess.DEVNULL, stderr=log.open("wb"))
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with db.sessionmaker() as s:
                n = traces.last_seq(s, run_id=long_run)
            if n >= 5:
                break
            time.sleep(0.2)
        assert n >= 5, log.read_text()[-3000:]
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        killed_at = time.monotonic()
        w = _worker(db, lease_s=3.0, standby=True)  # a live worker (or the service) reaps
        aborted = None
        while time.monotonic() - killed_at < 3.0 + 2.0 + 1.0:
            w.store.reap_expired()
            with db.sessionmaker() as s:
                run = s.get(Run, long_run)
                if run.status == "aborted":
                    aborted = time.monotonic() - killed_at
                    break
            time.sleep(0.2)
        assert aborted is not None and aborted <= 3.0 + 2.0 + 1.0
        with db.sessionmaker() as s:
            run = s.get(Run, long_run)
            assert run.abort_reason == "worker lost"
            tr = traces.read_trace(s, run_id=long_run)
        assert len(tr["time_s"]) >= 5 * 50  # the trace so far is intact
        assert np.all(np.diff(tr["time_s"]) > 0)
        with db.sessionmaker() as s:  # the next queued run gets the rig (a short one now)
            s.execute(update(Run).where(Run.id == next_run).values(status="cancelled"))
            s.commit()
        (short,) = _queue(client, 1, [{"type": "hold", "duration_s": 0.2}])
        w.opts = WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep", max_runs=1,
                               standby=True)
        w.serve_forever()
        with db.sessionmaker() as s:
            assert s.get(Run, short).status == "finished"
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize("db_kind", ["postgresql"], indirect=True)
def test_four_workers_on_two_rigs_run_each_of_forty_runs_exactly_once(client, db):
    # claiming under contention is the PostgreSQL case (SKIP LOCKED)
    r = client.put("/api/v1/rigs/sim-2", json={})
    assert r.status_code in (200, 201), r.text
    seq = [{"type": "hold", "duration_s": 0.05}]
    ids = _queue(client, 20, seq, "sim-1") + _queue(client, 20, seq, "sim-2")
    # two workers per rig: one holds the rig, the other stands by for it
    live = [_worker(db, rig=rig, standby=True) for rig in ("sim-1", "sim-1", "sim-2", "sim-2")]
    assert sum(w.registered for w in live) == 2
    threads = [threading.Thread(target=w.serve_forever, daemon=True) for w in live]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        with db.sessionmaker() as s:
            left = s.execute(select(Run.id).where(Run.id.in_(ids),
                                                  Run.status.in_(("queued", "running"))))
            if not left.first():
                break
        time.sleep(0.5)
    for w in live:
        w.stop.set()
    for t in threads:
        t.join(timeout=30)
    with db.sessionmaker() as s:
        runs = s.execute(select(Run).where(Run.id.in_(ids))).scalars().all()
    assert all(r.status == "finished" for r in runs), [(r.id, r.status, r.abort_reason)
                                                        for r in runs]
    for rig_id in {r.rig_id for r in runs}:  # never two at once on one rig
        spans = sorted((r.started_at, r.finished_at) for r in runs if r.rig_id == rig_id)
        for (_, end), (start, _) in itertools.pairwise(spans):
            assert start >= end


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_a_worker_that_lost_its_rigs_registration_registers_again_and_serves(client, db,
                                                                            caplog):
    """Heartbeats lost to a locked database let the rig's registration run out; the next
    claim finds the rig not registered to this worker. The worker registers again and runs
    the queued run; it used to exit with LeaseLostError (and be restarted by serve)."""
    from valverig.db.models import Rig

    (run_id,) = _queue(client, 1, [{"type": "ramp", "target_deg": 5.0}])
    w = _worker(db, max_runs=1)
    with db.sessionmaker() as s, s.begin():
        s.execute(update(Rig).where(Rig.name == "sim-1").values(worker_id=None,
                                                                lease_expires_at=None))
    assert w.serve_forever() == 0
    assert client.get(f"/api/v1/runs/{run_id}").json()["status"] == "finished"
    assert "registering the rig again" in caplog.text
