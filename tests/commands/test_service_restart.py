"""The service restarted mid-run (issue 9): the worker is independent of the web service, so
the run completes; an SSE client reconnects with Last-Event-ID and resumes without a gap or a
repeat."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import httpx

PASSWORD = "restart-test-password"


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(env: dict, port: int, log) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "valverig.cli", "serve", "--no-worker",
                             "--port", str(port)], env=env, stdout=log, stderr=subprocess.STDOUT)


def _up(base: str, timeout: float = 60) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if httpx.get(f"{base}/health", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError("service did not come up")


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
    port = _port()
    base = f"http://127.0.0.1:{port}/api/v1"
    env = {**os.environ, "VALVERIG_DATABASE_URL": f"sqlite:///{tmp_path / 'v.db'}",
           "VALVERIG_ADMIN_PASSWORD": PASSWORD}
    log = (tmp_path / "serve.log").open("wb")
    serve = _serve(env, port, log)
    worker = None
    try:
        _up(base)
        tok = httpx.post(f"{base}/auth/token", data={"username": "admin", "password": PASSWORD})
        h = {"Authorization": f"Bearer {tok.json()['access_token']}"}
        c = httpx.Client(base_url=base, headers=h, timeout=10)
        job = c.get("/jobs/1").json()
        body = {k: job[k] for k in ("profile_id", "device_id", "strategy", "criteria")}
        body.update(name="restart", sequence=[{"type": "hold", "duration_s": 60.0}])
        jid = c.post("/jobs", json=body).json()["id"]
        run_id = c.post(f"/jobs/{jid}/runs", json={}).json()["id"]
        worker = subprocess.Popen([sys.executable, "-m", "valverig.cli", "worker", "--rig",
                                   "sim-1", "--simulated", "--lockstep"], env=env,
                                  stdout=log, stderr=subprocess.STDOUT)
        end = time.monotonic() + 90
        while c.get(f"/runs/{run_id}").json()["status"] != "running":
            assert time.monotonic() < end, "the worker did not start the run"
            time.sleep(0.2)
        seqs: list[int] = []
        last, final = _read_events(base, h, run_id, None, 1.5, seqs)
        assert seqs, "no samples before the restart"
        serve.send_signal(signal.SIGTERM)  # the service goes away mid-run ...
        serve.wait(timeout=30)
        serve = _serve(env, port, log)  # ... and comes back
        _up(base)
        end = time.monotonic() + 60
        while final is None and time.monotonic() < end:
            last, final = _read_events(base, h, run_id, last, 30.0, seqs)
        assert final == "finished"
        assert c.get(f"/runs/{run_id}").json()["status"] == "finished"
        assert seqs == list(range(len(seqs))), "gap or repeat after reconnecting"
        rows = c.get(f"/runs/{run_id}/trace.csv").text.strip().splitlines()
        assert len(rows) - 1 == 60 * 500 + 1  # the whole trace, no gap
    finally:
        for p in (worker, serve):
            if p is not None and p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
