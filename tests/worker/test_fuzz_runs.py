"""Issue 14, item 2 (c): profiles, devices and jobs at the edges of their validated ranges,
pushed through the API's checks and queue and a lockstep simulated worker. Every request
answers below 500, the checks and the queue agree on what the model cannot run, every queued
run reaches a terminal status, and the worker survives each: it then runs a normal job."""

from __future__ import annotations

import itertools
import math
import threading
import time

import numpy as np
import pytest
from annotated_types import Ge, Gt, Le, Lt
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from valverig.db.models import TERMINAL_STATUSES
from valverig.physics.parameters import ControllerSettings, PositionerParameters
from valverig.worker.process import Worker, WorkerOptions

P, D, J = "/api/v1/profiles", "/api/v1/devices", "/api/v1/jobs"
RUN_WAIT_S = 90.0  # a queued run reaches a terminal status within this (lockstep: seconds)
SEQUENCES = [
    [{"type": "hold", "duration_s": 5e-324}],
    [{"type": "hold", "duration_s": 0.3}],
    [{"type": "ramp", "target_deg": 5.0, "speed_deg_s": 12.0}],
    # a zero-length ramp between two holds
    [{"type": "hold", "duration_s": 0.1}, {"type": "ramp", "target_deg": 0.0},
     {"type": "hold", "duration_s": 0.1}],
    [{"type": "step", "target_deg": 2.0, "settle_s": 0.5, "reversal_s": 0.0}],
    [{"type": "step", "target_deg": 0.0, "settle_s": 0.5, "reversal_s": 0.0}],
    [{"type": "ramp", "target_deg": 3.0, "speed_deg_s": 12.0},
     {"type": "ramp", "target_deg": 0.0, "speed_deg_s": 12.0}],
]
TORQUES = [0.0, 5e-324, 1e-300, 0.01, 1.0, 42.0, 43.0, 100.0, 5000.0, 9999.0, 1e7]


def edges(model: type[BaseModel]) -> dict[str, list[float]]:
    """Each float field's values at the edges of its validated range: the bounds (the
    nearest double inside an open one), a subnormal and a tiny normal value above an open
    zero, a huge value where the range is open-ended."""
    out: dict[str, list[float]] = {}
    for name, f in model.model_fields.items():
        if "float" not in str(f.annotation):
            continue
        lo = hi = None
        lo_open = hi_open = False
        for m in f.metadata:
            if isinstance(m, Ge):
                lo = float(m.ge)
            elif isinstance(m, Gt):
                lo, lo_open = float(m.gt), True
            elif isinstance(m, Le):
                hi = float(m.le)
            elif isinstance(m, Lt):
                hi, hi_open = float(m.lt), True
        vals = []
        if lo is not None:
            vals.append(float(np.nextafter(lo, math.inf)) if lo_open else lo)
            if lo_open and lo == 0.0:
                vals += [5e-324, 1e-300]
        if hi is not None:
            vals.append(float(np.nextafter(hi, -math.inf)) if hi_open else hi)
        else:
            vals.append(1e300)
        out[name] = vals
    return out


def _params(model: type[BaseModel], extra: dict[str, list[float]] | None = None):
    choices = {**edges(model), **(extra or {})}
    return st.lists(st.sampled_from(sorted(choices)), max_size=2, unique=True).flatmap(
        lambda names: st.fixed_dictionaries({n: st.sampled_from(choices[n]) for n in names}))


def _curve(run_deg: float, ends: float, middle: float) -> dict:
    return {"angle_deg": [0.0, run_deg / 2, run_deg], "torque_nm": [ends, middle, ends]}


CASE = st.fixed_dictionaries({
    "run_deg": st.sampled_from([60.0, float(np.nextafter(60.0, 100.0)), 90.0, 100.0]),
    "ends": st.one_of(st.sampled_from(TORQUES), st.floats(0.0, 1e4)),
    "middle": st.one_of(st.sampled_from(TORQUES), st.floats(0.0, 1e4)),
    "simulation": _params(PositionerParameters),
    "overrides": _params(ControllerSettings, {"rate_hz": [100.0, 300.0, 999.9, 1000.0]}),
    "strategy": st.sampled_from(["pressure_limitation", "flow_control"]),
    "sequence": st.sampled_from(SEQUENCES),
})


# the reported crashes (each killed the worker), and two that reach it: a profile just above
# the emulation floor, and a spring preload that makes the simulated plant diverge
EXAMPLES = [
    {"run_deg": 90.0, "ends": 0.0, "middle": 0.0, "simulation": {}, "overrides": {},
     "strategy": "pressure_limitation", "sequence": SEQUENCES[1]},
    {"run_deg": 90.0, "ends": 5000.0, "middle": 1600.0, "simulation": {},
     "overrides": {"rate_hz": 300.0}, "strategy": "flow_control", "sequence": SEQUENCES[2]},
    {"run_deg": 90.0, "ends": 43.0, "middle": 43.0, "simulation": {}, "overrides": {},
     "strategy": "pressure_limitation", "sequence": SEQUENCES[3]},
    {"run_deg": 60.0, "ends": 962.0, "middle": 962.0,
     "simulation": {"kp_per_rad": 1e4, "spring_preload_n": 1e300}, "overrides": {},
     "strategy": "flow_control", "sequence": SEQUENCES[1]},
]


def _wait_terminal(client, run_id: int) -> dict:
    end = time.monotonic() + RUN_WAIT_S
    while time.monotonic() < end:
        run = client.get(f"/api/v1/runs/{run_id}").json()
        if run["status"] in TERMINAL_STATUSES:
            return run
        time.sleep(0.05)
    raise AssertionError(f"run {run_id} still {run['status']} after {RUN_WAIT_S:.0f} s")


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_edge_jobs_through_the_queue_never_kill_the_worker(client, db):
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep", poll_s=0.02))
    w.open()
    t = threading.Thread(target=w.serve_forever, name="fuzz-worker", daemon=True)
    t.start()
    serial = itertools.count()
    outcomes: list[str] = []

    @given(case=CASE)
    @example(case=EXAMPLES[0])
    @example(case=EXAMPLES[1])
    @example(case=EXAMPLES[2])
    @example(case=EXAMPLES[3])
    @settings(max_examples=20, deadline=None, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture,
                                     HealthCheck.too_slow])
    def one(case):
        n = next(serial)
        curve_o = _curve(case["run_deg"], case["ends"], case["middle"])
        prof = client.post(P, json={"name": f"edge-{n}", "opening": curve_o,
                                    "closing": curve_o})
        assert prof.status_code in (201, 422), prof.text
        dev = client.post(D, json={
            "serial": f"EDGE-{n}", "model": "m", "manufacturer": "x",
            "actuator_type": "scotch_yoke", "rated_torque_nm": 7000.0,
            "max_allowable_torque_nm": 7500.0, "supply_pressure_bar": 6.0,
            "simulation": case["simulation"]})
        assert dev.status_code in (201, 422), dev.text
        if prof.status_code != 201 or dev.status_code != 201:
            return
        job = client.post(J, json={
            "name": f"edge-{n}", "profile_id": prof.json()["id"],
            "device_id": dev.json()["id"], "strategy": case["strategy"],
            "sequence": case["sequence"], "controller_overrides": case["overrides"]})
        assert job.status_code in (201, 422), job.text
        if job.status_code != 201:
            return
        job_id = job.json()["id"]
        checks = client.get(f"{J}/{job_id}/checks")
        assert checks.status_code in (200, 422), checks.text
        # overridden sizing and stability: what the worker must survive is run, not refused
        q = client.post(f"{J}/{job_id}/runs", json={
            "override_sizing": True, "override_stability": True,
            "override_reason": "fuzz: the worker must survive it"})
        assert q.status_code in (202, 422), q.text
        if checks.status_code == 200:
            not_runnable = q.status_code == 422 and q.json()["detail"][0]["type"] == \
                "not_runnable"
            assert not_runnable == (not checks.json()["runnable"]["ok"]) or (
                q.status_code == 422 and "reach" in checks.json()["refused"]), q.text
        if q.status_code != 202:
            assert all({"loc", "msg", "type"} <= set(d) for d in q.json()["detail"])
            return
        run = _wait_terminal(client, q.json()["id"])
        outcomes.append(run["status"])
        assert t.is_alive() and not w.stop.is_set(), "the worker died"

    try:
        one()
        assert outcomes, "no example reached the worker"
        # the worker survived every edge: a normal job runs
        base = client.get(f"{J}/1").json()
        normal = client.post(J, json={
            "name": "normal", "profile_id": base["profile_id"], "device_id": base["device_id"],
            "strategy": "pressure_limitation",
            "sequence": [{"type": "hold", "duration_s": 0.3},
                         {"type": "ramp", "target_deg": 5.0, "speed_deg_s": 12.0}]})
        assert normal.status_code == 201, normal.text
        q = client.post(f"{J}/{normal.json()['id']}/runs", json={})
        assert q.status_code == 202, q.text
        run = _wait_terminal(client, q.json()["id"])
        assert run["status"] == "finished", run["abort_reason"]
        assert t.is_alive()
    finally:
        w.stop.set()
        t.join(timeout=30)
