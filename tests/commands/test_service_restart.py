"""The service restarted mid-run (issue 9): the worker is independent of the web service, so
the run completes; an SSE client reconnects with Last-Event-ID and resumes without a gap or a
repeat."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import httpx

from helpers.served import launch
from helpers.waiting import wait_for


def _read_events(base: str, headers: dict, run_id: int, last_id: str | None, seconds: float,
                 seqs: list[int]) -> tuple[str | None, str | None]:
    """Read samples events for up to ``seconds``; returns (last event id, final status)."""
    h = dict(headers)
    if last_id is not None:
        h["Last-Event-ID"] = last_id
    end = time.monotonic() + seconds
    final = None
    try:
        with httpx.stream("GET", f"{base}/runs/{run_id}/events", headers=h,
                          timeout=httpx.Timeout(10, read=5)) as r:
            ev = None
            for line in r.iter_lines():
                if line.startswith("event:"):
                    ev = line[6:].strip()
                elif line.startswith("id:"):
                    last_id = line[3:].strip()
                elif line.startswith("data:") and ev == "samples":
                    d = json.loads(line[5:])
                    seqs.extend(range(d["seq_from"], d["seq_to"] + 1))
                elif line.startswith("data:") and ev == "status":
                    st = json.loads(line[5:])["status"]
                    if st in ("finished", "aborted", "cancelled"):
                        final = st
                if time.monotonic() > end:
                    break
    except httpx.HTTPError:
        pass  # the service went away mid-stream: reconnect
    return last_id, final


def test_service_restart_mid_run_the_run_completes_and_sse_resumes(tmp_path):
    serve = launch(tmp_path, log_name="serve")
    port, base = serve.port, serve.api
    env = {**os.environ, "VALVERIG_DATABASE_URL": serve.database_url}
    worker = None
    try:
        h = {"Authorization": f"Bearer {serve.admin_token()}"}
        c = httpx.Client(base_url=base, headers=h, timeout=10)
        job = c.get("/jobs/1").json()
        body = {k: job[k] for k in ("profile_id", "device_id", "strategy", "criteria")}
        body.update(name="restart", sequence=[{"type": "hold", "duration_s": 60.0}])
        jid = c.post("/jobs", json=body).json()["id"]
        run_id = c.post(f"/jobs/{jid}/runs", json={}).json()["id"]
        with (tmp_path / "worker.log").open("wb") as log:
            worker = subprocess.Popen([sys.executable, "-m", "valverig.cli", "worker", "--rig",
                                       "sim-1", "--simulated", "--lockstep"], env=env,
                                      stdout=log, stderr=subprocess.STDOUT)
        wait_for(lambda: c.get(f"/runs/{run_id}").json()["status"] == "running", 90,
                 "the worker to start the run")
        seqs: list[int] = []
        last, final = _read_events(base, h, run_id, None, 1.5, seqs)
        assert seqs, "no samples before the restart"
        serve.proc.send_signal(signal.SIGTERM)  # the service goes away mid-run ...
        serve.proc.wait(timeout=30)
        serve = launch(tmp_path, port=port, log_name="serve")  # ... and comes back
        end = time.monotonic() + 60
        while final is None and time.monotonic() < end:
            last, final = _read_events(base, h, run_id, last, 30.0, seqs)
        assert final == "finished"
        assert c.get(f"/runs/{run_id}").json()["status"] == "finished"
        assert seqs == list(range(len(seqs))), "gap or repeat after reconnecting"
        rows = c.get(f"/runs/{run_id}/trace.csv").text.strip().splitlines()
        assert len(rows) - 1 == 60 * 500 + 1  # the whole trace, no gap
    finally:
        if worker is not None and worker.poll() is None:
            worker.terminate()
            try:
                worker.wait(timeout=20)
            except subprocess.TimeoutExpired:
                worker.kill()
        serve.stop()
