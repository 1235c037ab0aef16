"""Operator prompts (issue 17) end to end: a lockstep worker with its simulated rig in this
process, the run confirmed, timed out and cancelled through the API, on both databases."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from helpers.waiting import wait_for
from valverig.bus.codec import Mode
from valverig.db import traces
from valverig.physics import RunSpec, parse_sequence, simulate
from valverig.physics.state import U_DIST, U_I, U_PREF
from valverig.worker.process import Worker, WorkerOptions

RUNS = "/api/v1/runs"
MESSAGE = "Check the flange bolts, then confirm"
WAIT_S = 120.0  # generous: the suite runs on loaded machines


def _sequence(timeout_s: float = 600.0) -> list[dict]:
    return [{"type": "hold", "duration_s": 0.5},
            {"type": "ramp", "target_deg": 10.0},
            {"type": "prompt", "message": MESSAGE, "timeout_s": timeout_s},
            {"type": "ramp", "target_deg": 0.0},
            {"type": "hold", "duration_s": 0.5}]


def _queue(client, sequence: list[dict], strategy: str | None = None) -> int:
    base = client.get("/api/v1/jobs/1").json()
    body = {k: base[k] for k in ("profile_id", "device_id", "strategy", "criteria")}
    body.update(name="with a prompt", sequence=sequence)
    if strategy is not None:
        body["strategy"] = strategy
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 201, r.text
    r = client.post(f"/api/v1/jobs/{r.json()['id']}/runs", json={})
    assert r.status_code == 202, r.text
    return r.json()["id"]


@contextmanager
def _serving(db) -> Iterator[Worker]:
    """A lockstep worker serving one run in a thread of its own."""
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep", max_runs=1))
    w.open()
    t = threading.Thread(target=w.serve_forever, name="prompt-worker", daemon=True)
    t.start()
    try:
        yield w
    finally:
        w.stop.set()
        t.join(timeout=60.0)
        assert not t.is_alive()


def _waiting(client, run_id: int) -> dict:
    def waits() -> dict | None:
        run = client.get(f"{RUNS}/{run_id}").json()
        assert run["status"] not in ("finished", "aborted", "cancelled"), run["abort_reason"]
        return run if run["status"] == "waiting_for_operator" else None
    return wait_for(waits, WAIT_S, f"run {run_id} to wait for the operator")


def _ended(client, run_id: int) -> dict:
    def ended() -> dict | None:
        run = client.get(f"{RUNS}/{run_id}").json()
        return run if run["status"] in ("finished", "aborted", "cancelled") else None
    return wait_for(ended, WAIT_S, f"run {run_id} to end")


@pytest.mark.parametrize("strategy", ["pressure_limitation", "flow_control"])
def test_a_run_waits_in_the_safe_hold_until_the_operator_confirms(
        client, technician_client, db, strategy):
    run_id = _queue(client, _sequence(), strategy)
    with _serving(db) as w:
        run = _waiting(client, run_id)
        assert run["prompt"]["message"] == MESSAGE and run["prompt"]["step"] == 2
        assert run["prompt"]["timeout_s"] == 600.0 and run["prompt"]["since"] is not None
        listed = client.get(RUNS, params={"status": "waiting_for_operator"}).json()
        assert [r["id"] for r in listed["items"]] == [run_id]
        # the rig's last command is the safe hold: no pressure reference, valve and
        # distributor centred; the node stays armed in RUN mode, and its watchdog (300 ms)
        # does not trip while the worker waits (its heartbeat goes on)
        node = w.node
        time.sleep(1.0)
        assert node._pending[U_PREF] == 0.0 and node._pending[U_I] == 0.0
        assert node._pending[U_DIST] == 0.0
        assert node.mode == Mode.RUN and not node.watchdog_tripped
        periods = node.periods
        time.sleep(0.5)
        assert node.periods == periods  # lockstep: the rig stands still while waiting
        assert _waiting(client, run_id)["status"] == "waiting_for_operator"
        r = technician_client.post(f"{RUNS}/{run_id}/confirm", json={"step": 2})
        assert r.status_code == 200, r.text
        assert r.json()["status"] == "running" and r.json()["prompt"] is None
        run = _ended(client, run_id)
    assert run["status"] == "finished", run["abort_reason"]
    assert run["prompt"] is None and run["metrics"] is not None
    with db.sessionmaker() as s:
        tr = traces.read_trace(s, run_id=run_id)
    # the wait is not in the trace: its time goes on from the prompt's instant
    dt = np.diff(tr["time_s"])
    assert np.allclose(dt, dt[0])
    assert tr["setpoint_deg"].max() == pytest.approx(10.0, abs=0.05)
    # offline the prompt takes no time; in lockstep the rig spent one period in its safe hold
    # (and a pressure-limitation run charged its node again): nearly the same numbers
    offline = simulate(RunSpec(strategy=strategy, sequence=tuple(parse_sequence(_sequence()))))
    assert len(tr["time_s"]) == len(offline.trace["time_s"])
    assert run["metrics"]["torque_rms_error_pct"] == pytest.approx(
        offline.metrics.torque_rms_error_pct, rel=0.05)
    audit = client.get("/api/v1/audit", params={"action": "confirm_run"}).json()["items"]
    (entry,) = [a for a in audit if a["target_id"] == str(run_id)]
    assert entry["actor"] == "test-technician"
    assert entry["details"]["step"] == 2 and entry["details"]["message"] == MESSAGE


def test_an_unanswered_prompt_aborts_the_run_after_its_timeout(client, db):
    run_id = _queue(client, _sequence(timeout_s=1.0))
    with _serving(db) as w:
        _waiting(client, run_id)
        run = _ended(client, run_id)
        assert w.node.mode != Mode.RUN  # the rig was made safe
    assert run["status"] == "aborted"
    assert run["abort_reason"].startswith("operator prompt not confirmed within 1 s")
    assert MESSAGE in run["abort_reason"] and run["prompt"] is None
    r = client.post(f"{RUNS}/{run_id}/confirm")
    assert r.status_code == 409
    assert "is aborted, not waiting for the operator" in r.json()["detail"][0]["msg"]


def test_a_run_cancelled_while_it_waits_ends_cancelled(client, technician_client, db):
    run_id = _queue(client, _sequence())
    with _serving(db) as w:
        _waiting(client, run_id)
        r = technician_client.post(f"{RUNS}/{run_id}/cancel")
        assert r.status_code == 200 and r.json()["cancel_requested"] is True
        run = _ended(client, run_id)
        assert w.node.mode != Mode.RUN
    assert run["status"] == "cancelled", run["abort_reason"]
    assert run["abort_reason"] == "cancelled by the operator" and run["prompt"] is None
