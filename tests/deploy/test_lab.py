"""The lab of docker-compose.yml, started natively: the commands of its `migrate`, `service`
and rig-worker services, read from the compose file, as subprocesses on a PostgreSQL schema
of their own (the workers in lockstep instead of real time, so the test is quick). A worker
started before the migration refuses the schema; after it, sim-2 is registered through the
API, a job runs on each rig, and both runs finish with their traces and CAN logs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from helpers.compose import command_of, load_compose
from helpers.served import free_port
from helpers.waiting import wait_for
from valverig.physics.simulate import warm_up

ADMIN_PASSWORD = "lab-admin-password-for-tests"
SECRET_KEY = "lab-secret-key-for-tests-0123456789abcdef"




class Lab:
    def __init__(self, url: str, tmp: Path) -> None:
        self.env = {**os.environ, "VALVERIG_DATABASE_URL": url,
                    "VALVERIG_ADMIN_PASSWORD": ADMIN_PASSWORD, "VALVERIG_SECRET_KEY": SECRET_KEY,
                    "VALVERIG_SIM_PACING": "lockstep"}
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def argv(self, args: list[str]) -> list[str]:
        return [sys.executable, "-m", "valverig.cli", *args]

    def run(self, name: str, args: list[str], timeout: float = 120
            ) -> subprocess.CompletedProcess[str]:
        return subprocess.run(self.argv(args), env=self.env, capture_output=True, text=True,
                              timeout=timeout)

    def start(self, name: str, args: list[str]) -> subprocess.Popen[bytes]:
        log = (self.tmp / f"{name}.log").open("wb")
        p = subprocess.Popen(self.argv(args), env=self.env, stdout=log, stderr=subprocess.STDOUT)
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")[-3000:]

    def stop(self) -> None:
        for p in self.procs.values():  # workers and service stop on SIGINT/SIGTERM
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


@pytest.fixture()
def lab(fresh_postgres, tmp_path) -> Iterator[Lab]:
    url, _schema = fresh_postgres
    lab = Lab(url, tmp_path)
    try:
        yield lab
    finally:
        lab.stop()


def _lockstep(cmd: list[str]) -> list[str]:
    assert "--realtime" in cmd
    return [("--lockstep" if a == "--realtime" else a) for a in cmd]


def test_the_compose_lab_runs_natively_a_job_on_each_rig(lab):
    services = load_compose()["services"]
    # a worker on the empty database refuses it: migrate first, from one place
    early = lab.run("early-worker", _lockstep(command_of(services["worker-sim-1"])))
    assert early.returncode == 2, early.stderr
    assert "run `valverig db upgrade` once, from one place" in " ".join(early.stderr.split())

    migrate = lab.run("migrate", command_of(services["migrate"]))
    assert migrate.returncode == 0, migrate.stderr
    assert "schema revision" in migrate.stdout

    port = free_port()
    serve = command_of(services["service"])
    serve[serve.index("--host") + 1] = "127.0.0.1"
    serve[serve.index("--port") + 1] = str(port)
    service = lab.start("service", serve)
    health_cmd = services["service"]["healthcheck"]["test"]
    assert health_cmd[0] == "CMD"
    probe = [sys.executable if a == "python" else a.replace(":8000/", f":{port}/")
             for a in health_cmd[1:]]

    def healthy() -> bool:
        assert service.poll() is None, lab.log("service")
        return subprocess.run(probe, capture_output=True, timeout=10).returncode == 0

    wait_for(healthy, 90, "the service's health check")  # the compose file's own probe
    base = f"http://127.0.0.1:{port}/api/v1"
    health = httpx.get(f"{base}/health", timeout=5).json()
    assert health["database"]["backend"] == "postgresql" and health["schema"]["up_to_date"]
    tok = httpx.post(f"{base}/auth/token", data={"username": "admin",
                                                 "password": ADMIN_PASSWORD}, timeout=10)
    assert tok.status_code == 200, tok.text
    c = httpx.Client(base_url=base, timeout=30,
                     headers={"Authorization": f"Bearer {tok.json()['access_token']}"})
    r = c.put("/rigs/sim-2", json={"description": "second simulated rig"})
    assert r.status_code == 201, r.text

    # compile the plant and controllers once here (numba writes its cache beside the sources),
    # so the two worker processes load it instead of both compiling on a cold cache at once
    warm_up()
    for rig in ("sim-1", "sim-2"):
        lab.start(f"worker-{rig}", _lockstep(command_of(services[f"worker-{rig}"])))
    # the compute worker, exactly as the compose file runs it (local executor: no scheduler)
    lab.start("worker-campaigns", command_of(services["worker-campaigns"]))

    runs = {}
    for rig in ("sim-1", "sim-2"):
        r = c.post("/jobs/1/runs", json={"rig": rig})
        assert r.status_code == 202, r.text
        runs[rig] = r.json()["id"]

    def finished() -> dict[str, dict] | None:
        for name, p in lab.procs.items():
            assert p.poll() is None, f"{name} exited:\n{lab.log(name)}"
        try:
            got = {rig: c.get(f"/runs/{rid}").json() for rig, rid in runs.items()}
        except httpx.TimeoutException:  # a loaded machine: ask again
            return None
        if all(g["status"] in ("finished", "aborted", "cancelled") for g in got.values()):
            return got
        return None

    done = wait_for(finished, 240, "a run on each rig")
    for rig, run in done.items():
        assert run["status"] == "finished", (rig, run.get("abort_reason"), lab.log(f"worker-{rig}"))
        assert run["verdict"] == "pass"
        assert run["rig"] == rig
        trace = c.get(f"/runs/{run['id']}/trace", params={"max_points": 100}).json()
        assert trace["samples"] > 10_000
        blf = c.get(f"/runs/{run['id']}/can.blf")
        assert blf.status_code == 200 and len(blf.content) > 10_000
    # a small campaign on the compute worker (short sequence, few samples)
    r = c.post("/campaigns", json={"strategies": ["pressure_limitation"],
                                   "perturbations": ["V-valve-bandwidth"], "samples_per_row": 2,
                                   "sequence": [{"type": "ramp", "target_deg": 10.0}]})
    assert r.status_code == 201, r.text
    cid = r.json()["id"]

    def campaign_done() -> dict | None:
        got = c.get(f"/campaigns/{cid}").json()
        return got if got["status"] not in ("queued", "running") else None

    camp = wait_for(campaign_done, 120, "the campaign")
    assert camp["status"] == "finished", lab.log("worker-campaigns")
    assert camp["progress"]["units_done"] == camp["progress"]["units_total"] == 3 + 6 + 2
    rigs = {r["name"]: r for r in c.get("/rigs").json()["items"]}
    assert {"sim-1", "sim-2"} <= set(rigs)
    assert all(rigs[n]["status"] == "idle" for n in ("sim-1", "sim-2")), rigs
