"""PostgreSQL restarted mid-run (issue 9): a throw-away cluster of this test's own, on
another port, never the shared server. The worker keeps the rig running, buffers its trace,
reconciles when the database returns; the lease is not reaped during the outage; the run
completes and its trace has no gap."""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import threading
import time

import numpy as np
import pytest

from valverig import demo
from valverig.db import traces
from valverig.db.migrate import upgrade
from valverig.db.models import Job, Run
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.services import run_queue as runs_svc
from valverig.worker.process import Worker, WorkerOptions


def _bin() -> str:
    dirs = sorted(glob.glob("/usr/lib/postgresql/*/bin"))
    if not dirs or os.geteuid() != 0:
        reason = "PostgreSQL server binaries (initdb, pg_ctl) and root are needed"
        if os.environ.get("VALVERIG_REQUIRE_POSTGRES") == "1":
            pytest.fail(reason)
        pytest.skip(reason)
    return dirs[-1]


def _as_postgres(*args: str) -> None:
    subprocess.run(["runuser", "-u", "postgres", "--", *args], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, timeout=120)


@pytest.fixture
def cluster():
    bindir = _bin()
    root = tempfile.mkdtemp(prefix="valverig-pg-")
    os.chmod(root, 0o777)
    data = os.path.join(root, "data")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    _as_postgres(f"{bindir}/initdb", "-D", data, "-U", "postgres", "--auth=trust", "-E", "UTF8")
    opts = f"-p {port} -k {root} -c listen_addresses=127.0.0.1"
    ctl = f"{bindir}/pg_ctl"

    def start() -> None:
        _as_postgres(ctl, "-D", data, "-o", opts, "-l", os.path.join(root, "log"), "-w",
                     "start")

    def stop() -> None:
        _as_postgres(ctl, "-D", data, "-m", "fast", "-w", "stop")

    start()
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/postgres", start, stop
    finally:
        subprocess.run(["runuser", "-u", "postgres", "--", ctl, "-D", data, "-m", "immediate",
                        "stop"], capture_output=True, timeout=60)
        shutil.rmtree(root, ignore_errors=True)


def test_a_database_restart_mid_run_loses_nothing(cluster):
    url, start, stop = cluster
    eng = make_engine(url)
    upgrade(eng)
    sm = make_sessionmaker(eng)
    with transaction(sm) as s:
        demo.seed(s)
    seq = [{"type": "hold", "duration_s": 2.0},
           {"type": "ramp", "target_deg": 30.0, "speed_deg_s": 8.0},
           {"type": "hold", "duration_s": 8.0}]
    with transaction(sm) as s:
        s.get(Job, 1).sequence = seq
    with transaction(sm) as s:
        run_id = runs_svc.queue(s, job_id=1, rig_name="sim-1", control_rate_hz=500.0).id
    eng.dispose()
    w = Worker(WorkerOptions(rig="sim-1", database_url=url, pacing="realtime", max_runs=1))
    w.open()
    t = threading.Thread(target=w.serve_forever, daemon=True)
    t.start()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait until the run is well under way
        with make_sessionmaker(make_engine(url))() as s:
            if (s.get(Run, run_id).status == "running"
                    and traces.last_seq(s, run_id=run_id) >= 20):
                break
        time.sleep(0.2)
    stop()  # the database goes away for 4 s ...
    time.sleep(4.0)
    start()  # ... and comes back
    t.join(timeout=120)
    assert not t.is_alive(), "the worker did not finish"
    eng = make_engine(url)
    with make_sessionmaker(eng)() as s:
        run = s.get(Run, run_id)
        assert run.status == "finished", run.abort_reason
        tr = traces.read_trace(s, run_id=run_id)
    dt = np.diff(tr["time_s"])
    assert np.allclose(dt, 0.002), "the trace has a gap"
    duration = 2.0 + 30.0 / 8.0 + 8.0
    assert len(tr["time_s"]) == int(np.floor(duration * 500 + 1e-9)) + 1
    eng.dispose()
