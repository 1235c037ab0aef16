"""Operator prompts (issue 17) end to end: a lockstep worker with its simulated rig in this
process, the run confirmed, timed out and cancelled through the API, on both databases."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from sqlalchemy import select

from helpers.waiting import wait_for
from valverig.bus.codec import Mode
from valverig.db import runs as runs_svc
from valverig.db import traces
from valverig.db.errors import ConflictError
from valverig.db.leases import WORKER_LOST
from valverig.db.models import Job, Run
from valverig.db.session import transaction
from valverig.physics import RunSpec, parse_sequence, simulate
from valverig.physics.state import U_DIST, U_I, U_PREF
from valverig.services import run_queue
from valverig.worker.process import Worker, WorkerOptions
from valverig.worker.reaper import reap_expired
from valverig.worker.store import RUN_STOPPED_WITH_WORKER, LeaseLostError, RunStore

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
def _serving(db, pacing: str = "lockstep") -> Iterator[Worker]:
    """A worker serving one run in a thread of its own."""
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing=pacing, max_runs=1))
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


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_a_prompt_before_the_first_step_waits_before_the_sequence_starts(client, db):
    run_id = _queue(client, [{"type": "prompt", "message": MESSAGE},
                             {"type": "ramp", "target_deg": 5.0}])
    with _serving(db):
        run = _waiting(client, run_id)
        assert run["prompt"]["step"] == 0
        with db.sessionmaker() as s:
            assert traces.last_seq(s, run_id=run_id) == -1  # nothing measured yet
        assert client.post(f"{RUNS}/{run_id}/confirm", json={"step": 0}).status_code == 200
        run = _ended(client, run_id)
    assert run["status"] == "finished", run["abort_reason"]
    with db.sessionmaker() as s:
        tr = traces.read_trace(s, run_id=run_id)
    assert tr["time_s"][0] == 0.0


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


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_in_real_time_the_hold_is_kept_and_the_run_goes_on_after_the_confirmation(
        client, db):
    """Real time: the rig runs on its own clock; the worker repeats the safe hold's command
    while it waits, so the node's watchdog never trips, and the loop resumes on a new clock
    (the wait is no overrun in the loop statistics)."""
    run_id = _queue(client, [{"type": "hold", "duration_s": 0.5},
                             {"type": "prompt", "message": MESSAGE},
                             {"type": "hold", "duration_s": 1.0}])
    with _serving(db, pacing="realtime") as w:
        _waiting(client, run_id)
        node = w.node
        periods = node.periods
        time.sleep(1.0)
        assert node.periods > periods  # the rig's own clock goes on, in the safe hold
        assert node._u[U_PREF] == 0.0 and node._u[U_DIST] == 0.0
        assert node.mode == Mode.RUN and not node.watchdog_tripped
        assert client.post(f"{RUNS}/{run_id}/confirm").status_code == 200
        run = _ended(client, run_id)
    assert run["status"] == "finished", run["abort_reason"]
    lt = run["loop_timing"]
    assert lt["max_ms"] < 900.0, lt  # the second's wait is not one long period
    with db.sessionmaker() as s:
        tr = traces.read_trace(s, run_id=run_id)
    assert tr["time_s"][-1] == pytest.approx(1.5, abs=0.01)


# -- the store's side, without a rig ----------------------------------------------------------

def _claimed(db, store: RunStore) -> int:
    with transaction(db.sessionmaker) as s:
        job = s.scalars(select(Job)).first()
        run_id = run_queue.queue(s, job_id=job.id, rig_name=None, control_rate_hz=500.0).id
    store.register_rig("sim-1")
    assert store.claim_next("sim-1").run_id == run_id
    return run_id


def _row(db, run_id: int) -> Run:
    with db.sessionmaker() as s:
        return s.get(Run, run_id)


def test_a_waiting_run_is_held_like_a_running_one_and_reaped_when_its_worker_dies(db):
    store = RunStore(db.engine, worker_id="w1", lease_s=1.0)
    run_id = _claimed(db, store)
    store.await_operator(run_id, step=3, message=MESSAGE, timeout_s=60.0)
    row = _row(db, run_id)
    assert (row.status, row.prompt_step, row.prompt_message) == (
        "waiting_for_operator", 3, MESSAGE)
    assert row.prompt_since is not None and row.prompt_timeout_s == 60.0
    assert store.renew(run_id).ok and store.prompt_confirmed(run_id) is False
    # a second claim on the rig finds it busy
    assert store.claim_next("sim-1") is None
    # the worker goes silent: its waiting run is reaped as a running one would be
    time.sleep(1.2)
    assert reap_expired(db.engine) == [run_id]
    row = _row(db, run_id)
    assert (row.status, row.abort_reason) == ("aborted", WORKER_LOST)
    assert row.prompt_message is None and row.prompt_step is None
    with pytest.raises(LeaseLostError, match="aborted: worker lost"):
        store.prompt_confirmed(run_id)


def test_the_timeout_and_a_late_confirmation_cannot_both_win(db):
    store = RunStore(db.engine, worker_id="w1", lease_s=10.0)
    run_id = _claimed(db, store)
    store.await_operator(run_id, step=1, message=MESSAGE, timeout_s=1.0)
    with transaction(db.sessionmaker) as s:  # the operator first
        runs_svc.confirm_prompt(s, run_id, step=1)
    assert store.prompt_confirmed(run_id) is True
    assert store.prompt_unanswered(run_id) is False  # the run goes on
    store.await_operator(run_id, step=3, message=MESSAGE, timeout_s=1.0)
    assert store.prompt_unanswered(run_id) is True  # the worker first: it aborts the run
    with transaction(db.sessionmaker) as s, pytest.raises(ConflictError, match="is running"):
        runs_svc.confirm_prompt(s, run_id, step=3)
    store.finish(run_id, status="aborted", metrics=None, criteria_results=[], verdict=None,
                 abort_reason="operator prompt not confirmed within 1 s", loop_stats=None)
    assert _row(db, run_id).status == "aborted"


def test_a_worker_stopped_while_its_run_waits_aborts_it_and_releases_the_rig(db):
    store = RunStore(db.engine, worker_id="w1")
    run_id = _claimed(db, store)
    store.await_operator(run_id, step=1, message=MESSAGE, timeout_s=60.0)
    store.release_rig("sim-1")
    row = _row(db, run_id)
    assert (row.status, row.abort_reason) == ("aborted", RUN_STOPPED_WITH_WORKER)
    assert row.prompt_message is None
