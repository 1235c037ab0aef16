"""Issue 14, item 2: a job can never kill a worker.

What the model cannot run is refused when queued (a 422 naming the field, and ``runnable`` in
the job's checks); whatever still fails in a run (its set-up, the rig node's plant, the loop,
the metrics, the criteria, recording its outcome) aborts that run with the error as its
reason, with the safe state commanded, and the worker goes on to the next run."""

from __future__ import annotations

import time

import numpy as np
import pytest

from helpers.fakes import MemorySink, SimRig
from valverig.bus import simnode
from valverig.bus.simnode import SimulatedRigNode
from valverig.db.models import Run
from valverig.physics import RunSpec
from valverig.physics.sequence import Hold, Ramp
from valverig.worker import runner
from valverig.worker.process import Worker, WorkerOptions
from valverig.worker.runner import RunExecutor

P, D, J = "/api/v1/profiles", "/api/v1/devices", "/api/v1/jobs"
SHORT_STEPS = [{"type": "hold", "duration_s": 0.2},
               {"type": "ramp", "target_deg": 5.0, "speed_deg_s": 12.0}]
SHORT = [Hold(duration_s=0.3), Ramp(target_deg=5.0, speed_deg_s=12.0)]


def _profile(client, name: str, torque_nm: float) -> int:
    curve = {"angle_deg": [0.0, 45.0, 90.0], "torque_nm": [torque_nm] * 3}
    r = client.post(P, json={"name": name, "opening": curve, "closing": curve})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _device(client, serial: str, simulation: dict | None = None) -> int:
    r = client.post(D, json={"serial": serial, "model": "SY-1", "manufacturer": "ACME",
                             "actuator_type": "scotch_yoke", "rated_torque_nm": 7000.0,
                             "max_allowable_torque_nm": 7500.0, "supply_pressure_bar": 6.0,
                             "simulation": simulation or {}})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _job(client, profile_id: int, device_id: int, **extra) -> int:
    body = {"name": "edge", "profile_id": profile_id, "device_id": device_id,
            "strategy": "pressure_limitation", "sequence": SHORT_STEPS, **extra}
    r = client.post(J, json=body)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _demo_profile(client) -> int:
    items = client.get(P, params={"limit": 500}).json()["items"]
    return next(p["id"] for p in items if p["name"] == "paper-nominal")


def _runs(client) -> int:
    return client.get("/api/v1/runs").json()["total"]


# ---- (a) refused when queued ----------------------------------------------------------------

@pytest.mark.parametrize("torque_nm", [0.0, 5e-324])
def test_an_all_zero_torque_profile_is_refused_by_the_checks_and_the_queue(client, torque_nm):
    # the device has its own simulation parameters: no default actuator refuses it first
    job = _job(client, _profile(client, "no-torque", torque_nm), _device(client, "SIM-0"))
    checks = client.get(f"{J}/{job}/checks")
    assert checks.status_code == 200, checks.text
    c = checks.json()
    assert "runnable" in c["refused"]
    assert c["runnable"]["ok"] is False
    assert c["runnable"]["fields"] == ["profile_id.torque_nm"]
    assert "below the 42.86 N·m this rig can emulate" in c["runnable"]["reasons"][0]
    r = client.post(f"{J}/{job}/runs", json={})
    assert r.status_code == 422, r.text
    (d,) = r.json()["detail"]
    assert d["loc"] == ["path", "job_id", "profile_id", "torque_nm"]
    assert d["type"] == "not_runnable"
    assert "peaks at 0.00 N·m" in d["msg"] and "torque resolution" in d["msg"]
    assert _runs(client) == 0


def test_a_control_rate_of_no_whole_number_of_plant_steps_is_refused(client):
    job = _job(client, _demo_profile(client), _device(client, "SIM-R"),
               controller_overrides={"rate_hz": 300.0})
    assert client.get(f"{J}/{job}/checks").json()["runnable"]["fields"] == [
        "controller_overrides.rate_hz"]
    r = client.post(f"{J}/{job}/runs", json={})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["path", "job_id", "controller_overrides", "rate_hz"]
    assert _runs(client) == 0


@pytest.mark.parametrize("name, value, words", [
    ("dead_volume_l", 5e-324, "subnormal"),
    ("coupling_stiffness_nm_rad", 1e-300, "initial rig angle"),
])
def test_device_simulation_parameters_the_model_cannot_start_with_are_named(client, name,
                                                                         value, words):
    job = _job(client, _demo_profile(client), _device(client, "SIM-E", {name: value}))
    r = client.post(f"{J}/{job}/runs", json={})
    assert r.status_code == 422, r.text
    (d,) = r.json()["detail"]
    assert d["loc"] == ["path", "job_id", "device_model_id", "simulation", name]
    assert words in d["msg"]
    assert _runs(client) == 0


def test_rig_parameters_the_model_cannot_start_with_name_the_rig(client):
    params = dict(client.get("/api/v1/rigs/sim-1").json()["parameters"],
                  nominal_torque_nm=1e-300)
    r = client.put("/api/v1/rigs/sim-odd", json={"parameters": params, "simulated": True})
    assert r.status_code in (200, 201), r.text
    job = _job(client, _demo_profile(client), _device(client, "SIM-G"))
    r = client.post(f"{J}/{job}/runs", json={"rig": "sim-odd"})
    assert r.status_code == 422, r.text
    (d,) = r.json()["detail"]
    assert d["loc"] == ["body", "rig", "parameters", "nominal_torque_nm"]
    assert d["msg"].startswith("rig 'sim-odd': ")
    assert "runnable" in client.get(f"{J}/{job}/checks", params={"rig": "sim-odd"}).json()[
        "refused"]
    assert client.post(f"{J}/{job}/runs", json={"rig": "sim-1"}).status_code == 202


# ---- (b) a failing run aborts alone ---------------------------------------------------------

def _worker(db, **kw) -> Worker:
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep", poll_s=0.05,
                             **kw))
    w.open()
    return w


def _queue_short(client, n: int) -> list[int]:
    job = _job(client, _demo_profile(client), _device(client, "SIM-OK"))
    ids = []
    for _ in range(n):
        r = client.post(f"{J}/{job}/runs", json={})
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    return ids


def _safe_commands(monkeypatch) -> list[float]:
    """Spy on the executor's safe-state command: when each was sent."""
    sent: list[float] = []
    real = RunExecutor.command_safe

    def spy(self, *a, **kw):
        sent.append(time.monotonic())
        return real(self, *a, **kw)

    monkeypatch.setattr(RunExecutor, "command_safe", spy)
    return sent


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_an_exception_in_set_up_aborts_that_run_and_the_next_one_finishes(client, db,
                                                                        monkeypatch):
    first, second = _queue_short(client, 2)
    real = runner.prepare
    calls = []

    def failing_once(spec):
        calls.append(spec)
        if len(calls) == 1:
            raise RuntimeError("injected set-up failure")
        return real(spec)

    monkeypatch.setattr(runner, "prepare", failing_once)
    safe = _safe_commands(monkeypatch)
    w = _worker(db, max_runs=2)
    assert w.serve_forever() == 0
    with db.sessionmaker() as s:
        a, b = s.get(Run, first), s.get(Run, second)
        assert a.status == "aborted"
        assert a.abort_reason == "worker error: RuntimeError: injected set-up failure"
        assert b.status == "finished", b.abort_reason
    assert safe  # the failed set-up commanded the safe state
    rig = client.get("/api/v1/rigs/sim-1").json()
    assert rig["current_run_id"] is None


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_an_outcome_the_database_refuses_is_recorded_as_an_abort(client, db, monkeypatch):
    first, second = _queue_short(client, 2)
    w = _worker(db, max_runs=2)
    real = w.store.finish
    refused = []

    def refusing_once(run_id, **kw):
        if not refused:
            refused.append(kw)
            raise ValueError("metrics: value out of range for the column")
        return real(run_id, **kw)

    monkeypatch.setattr(w.store, "finish", refusing_once)
    assert w.serve_forever() == 0
    with db.sessionmaker() as s:
        a, b = s.get(Run, first), s.get(Run, second)
        assert refused[0]["status"] == "finished"
        assert a.status == "aborted"
        assert a.abort_reason == ("worker error in recording the outcome: ValueError: "
                                  "metrics: value out of range for the column")
        assert b.status == "finished", b.abort_reason


@pytest.fixture
def rig(request):
    channel = f"t-fail-{request.node.name}"
    sim = SimRig(channel)
    yield sim
    sim.close()


def _inject(monkeypatch, node: SimulatedRigNode, phase: str) -> None:
    boom = RuntimeError(f"injected {phase} failure")

    def fail(*_a, **_kw):
        raise boom

    if phase == "node load":
        monkeypatch.setattr(node, "loader", fail)
    elif phase == "loop":
        real = runner.worker_period_rec

        def at_k(k, *a):
            if k == 120:
                raise boom
            return real(k, *a)

        monkeypatch.setattr(runner, "worker_period_rec", at_k)
    elif phase == "metrics":
        monkeypatch.setattr(runner, "trace_metrics", fail)
    elif phase == "criteria":
        monkeypatch.setattr(runner, "evaluate", fail)
    elif phase == "trace writer":
        monkeypatch.setattr(MemorySink, "trace_writer", fail)


@pytest.mark.parametrize("phase, reason", [
    ("trace writer", "worker error: RuntimeError: injected trace writer failure"),
    ("node load", "the rig could not arm for run 1: rig sensor fault (the rig node's console "
                  "says why)"),
    ("loop", "worker error: RuntimeError: injected loop failure"),
    ("metrics", "worker error in metrics: RuntimeError: injected metrics failure"),
    ("criteria", "worker error in criteria: RuntimeError: injected criteria failure"),
])
def test_a_failure_in_any_phase_aborts_the_run_safely_and_the_next_run_finishes(
        rig, monkeypatch, phase, reason):
    node = rig.node
    ex = rig.executor()
    crit = {"torque_rms_error_pct": {"max": 50.0}}
    with monkeypatch.context() as mp:
        _inject(mp, node, phase)
        sink = MemorySink()
        out = rig.run(1, RunSpec(sequence=SHORT), sink, executor=ex, criteria=crit)
    assert (out.status, out.abort_reason) == ("aborted", reason)
    assert out.safe_command_at is not None
    if phase == "loop":  # the trace so far is kept: periods 0..119
        assert len(sink.writer.trace()["time_s"]) == out.samples == 120
        assert "can.blf" in sink.artifacts
    after = MemorySink()
    out = rig.run(2, RunSpec(sequence=SHORT), after, executor=ex, criteria=crit)
    assert out.status == "finished", out.abort_reason
    assert out.verdict == "pass"


def test_a_diverging_plant_faults_the_node_not_its_thread_and_the_next_run_finishes(
        rig, monkeypatch):
    node = rig.node
    ex = rig.executor()
    real = simnode.plant_advance_rec
    periods = []

    def diverging(x, *a):
        real(x, *a)
        periods.append(1)
        if len(periods) == 100:
            x[:] = np.nan  # what a plant stiffer than its step size ends in

    with monkeypatch.context() as mp:
        mp.setattr(simnode, "plant_advance_rec", diverging)
        t0 = time.monotonic()
        out = rig.run(1, RunSpec(sequence=SHORT), MemorySink(), executor=ex)
        took = time.monotonic() - t0
    assert (out.status, out.abort_reason) == ("aborted", "rig sensor fault")
    assert out.safe_command_at is not None
    assert took < 15.0  # not the 20 s of a rig that never answers
    assert node.fault is not None and "diverged" in node.fault
    out = rig.run(2, RunSpec(sequence=SHORT), MemorySink(), executor=ex)
    assert out.status == "finished", out.abort_reason
    assert node.fault is None
