"""`valverig serve`: migrates, seeds, serves, and supervises two embedded worker child
processes, the rig worker for sim-1 and one compute worker for campaigns (each restarted when
it dies, both stopped with the service)."""

from __future__ import annotations

import os
import signal
import subprocess

import httpx
import pytest

from helpers.served import serve
from helpers.waiting import wait_for


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return [int(x) for x in out.stdout.split()]


def _cmdline(pid: int) -> list[str]:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().decode().split("\0")
    except OSError:
        return []


def _kind(pid: int) -> str:
    cmd = _cmdline(pid)
    return ("node" if "rig-node" in cmd else "rig" if "--rig" in cmd
            else "campaigns" if "--campaigns" in cmd else "?")




@pytest.fixture
def served(tmp_path):
    with serve(tmp_path, worker=True) as app:
        headers = {"Authorization": f"Bearer {app.admin_token()}"}
        with httpx.Client(base_url=app.api, headers=headers, timeout=30) as c:
            yield app.proc, c, tmp_path


def _run_to_end(c: httpx.Client) -> dict:
    r = c.post("/jobs/1/runs", json={})
    assert r.status_code == 202, r.text
    rid = r.json()["id"]

    def done():
        run = c.get(f"/runs/{rid}").json()
        return run if run["status"] in ("finished", "aborted", "cancelled") else None

    return wait_for(done, 120, f"run {rid}")


def test_serve_runs_the_demo_job_on_its_embedded_worker_and_restarts_it(served):
    proc, c, _ = served
    run = _run_to_end(c)
    assert run["status"] == "finished", run.get("abort_reason")
    assert run["verdict"] == "pass"
    kids = wait_for(lambda: (k if len(k := _children(proc.pid)) == 3 else None), 30,
                 "the embedded workers")
    # the simulated rig is a rig-node process and the worker that drives it (issue 15)
    assert sorted(_kind(k) for k in kids) == ["campaigns", "node", "rig"]
    for kind in ("rig", "node"):
        (child,) = [k for k in _children(proc.pid) if _kind(k) == kind]
        os.kill(child, signal.SIGKILL)  # the rig worker (then the node) dies ...
        new = wait_for(lambda child=child, kind=kind: [p for p in _children(proc.pid)
                                                    if p != child and _kind(p) == kind],
                    30, f"a restart of the {kind}")
        assert new  # ... and is started again
        run = _run_to_end(c)
        assert run["status"] == "finished", run.get("abort_reason")
    # the compute worker runs a campaign
    r = c.post("/campaigns", json={"strategies": ["pressure_limitation"],
                                   "perturbations": ["V-valve-bandwidth"], "samples_per_row": 1,
                                   "sequence": [{"type": "ramp", "target_deg": 10.0}]})
    assert r.status_code == 201, r.text
    camp = wait_for(lambda: (g if (g := c.get(f"/campaigns/{r.json()['id']}").json())["status"]
                          not in ("queued", "running") else None), 120, "the campaign")
    assert camp["status"] == "finished"
    new = _children(proc.pid)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    assert _children(proc.pid) == []
    for pid in new:  # the worker stopped with the service
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
