"""Issue 7: a simulated positioner with a known dead band (0.5 % of span) and a known
first-order lag; a step-series job and a ramp-loop job run through the API on the simulated
rig in lockstep recover both within ±10 %.

The device is idealised so that what is known is all there is: no friction on the actuator or
the rig, a P-only positioner (no integrator: inside the dead band it holds still), a flat
300 N·m profile. The loop width of such a positioner is DB + 2 v τ (the lag) + 2 M/k_c (the
torque flange winds up by M/k_c each way as the rig's resisting torque reverses with the
motion): README.md "Test types and metrics".
"""

from __future__ import annotations

import pytest

from valverig.worker.process import Worker, WorkerOptions

DEAD_BAND_PCT = 0.5
LAG_S = 0.5
TORQUE_NM = 300.0
K_C = 1e6
SPEED = 0.05
FRICTIONLESS = {"joint_friction_static": 0.0, "joint_friction_kinetic": 0.0}


def _setup(client) -> tuple[int, int]:
    rig = client.get("/api/v1/rigs/sim-1").json()
    params = {**rig["parameters"], **FRICTIONLESS, "seal_friction_kinetic_n": 0.0,
              "seal_friction_static_n": 0.0, "seal_viscous_n_s_m": 0.0}
    r = client.put("/api/v1/rigs/sim-1", json={"parameters": params})
    assert r.status_code in (200, 201), r.text
    flat = {"angle_deg": [0.0, 90.0], "torque_nm": [TORQUE_NM, TORQUE_NM]}
    r = client.post("/api/v1/profiles", json={"name": "flat-300", "valve_type": "ball",
                                              "opening": flat, "closing": flat})
    assert r.status_code == 201, r.text
    profile = r.json()["id"]
    sim = {**FRICTIONLESS, "seal_friction_kinetic_n": 0.0, "seal_friction_static_n": 0.0,
           "ki_per_rad_s": 0.0, "dead_band_pct": DEAD_BAND_PCT, "setpoint_lag_s": LAG_S,
           "coupling_stiffness_nm_rad": K_C}
    r = client.post("/api/v1/devices", json={
        "serial": "KNOWN-DB-LAG", "model": "known positioner", "manufacturer": "test",
        "actuator_type": "scotch_yoke", "rated_torque_nm": 7000.0,
        "max_allowable_torque_nm": 7500.0, "supply_pressure_bar": 6.0, "simulation": sim})
    assert r.status_code == 201, r.text
    return profile, r.json()["id"]


def _run(client, db, profile: int, device: int, sequence: list[dict]) -> dict:
    r = client.post("/api/v1/jobs", json={
        "name": sequence[0]["type"], "profile_id": profile, "device_id": device,
        "strategy": "pressure_limitation", "sequence": sequence, "criteria": {}})
    assert r.status_code == 201, r.text
    job = r.json()
    assert job["sequence_duration_s"] > 0
    r = client.post(f"/api/v1/jobs/{job['id']}/runs", json={})
    assert r.status_code == 202, r.text
    run_id = r.json()["id"]
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep", max_runs=1,
                             lease_s=120.0))
    w.open()
    w.serve_forever()
    run = client.get(f"/api/v1/runs/{run_id}").json()
    assert run["status"] == "finished", run.get("abort_reason")
    return run["metrics"]


def test_known_dead_band_and_lag_are_recovered_through_the_api(client, db):
    profile, device = _setup(client)
    steps = _run(client, db, profile, device, [{
        "type": "step_series", "positions_deg": [45.0], "step_sizes_pct": [2.0, 5.0],
        "directions": ["up"], "settle_s": 4.0, "reversal_s": 3.0}])
    assert len(steps["steps"]) == 4
    tau = steps["step_time_constant_median_s"]
    assert tau == pytest.approx(LAG_S, rel=0.10)
    ups = [s for s in steps["steps"] if s["commanded_step_pct"] > 0]
    downs = [s for s in steps["steps"] if s["commanded_step_pct"] < 0]
    assert len(ups) == len(downs) == 2
    for s in ups:  # no reversal before them: a plain first-order response, T86 - T63 = τ
        assert s["t86_s"] - s["t63_s"] == pytest.approx(LAG_S, rel=0.15), steps["steps"]
        assert s["travel_gain"] == pytest.approx(1.0, abs=0.05)
    for s in downs:  # after a reversal the dead band eats part of the step
        assert s["travel_gain"] < 1.0
    loop = _run(client, db, profile, device, [{
        "type": "ramp_loop", "from_deg": 45.0, "to_deg": 47.0, "speed_deg_s": SPEED}])
    assert len(loop["loops"]) == 1
    lag_pct = 2 * SPEED * LAG_S / 90.0 * 100.0
    windup_pct = 2 * TORQUE_NM / K_C * 180.0 / 3.141592653589793 / 90.0 * 100.0
    dead_band = loop["dead_band_hysteresis_pct"] - lag_pct - windup_pct
    assert dead_band == pytest.approx(DEAD_BAND_PCT, rel=0.10)
    assert loop["dynamic_error_band_pct"] >= loop["dead_band_hysteresis_pct"] * 0.9


def test_lockstep_worker_and_offline_simulation_give_the_same_test_metrics(client, db):
    """One metrics module for both: a short step series and a ramp loop through the API in
    lockstep give exactly the metrics of ``simulate`` on the run's snapshot."""
    from valverig.physics import simulate
    from valverig.snapshot import run_spec as node_spec

    job = client.post("/api/v1/jobs", json={
        "name": "same metrics", "profile_id": 1, "device_id": 1,
        "strategy": "pressure_limitation", "criteria": {},
        "sequence": [{"type": "step_series", "positions_deg": [45.0], "step_sizes_pct": [5.0],
                      "directions": ["up"], "settle_s": 2.0, "reversal_s": 1.5},
                     {"type": "ramp_loop", "from_deg": 40.0, "to_deg": 50.0,
                      "speed_deg_s": 4.0, "hold_s": 1.5}]}).json()
    assert client.get(f"/api/v1/jobs/{job['id']}/checks").json()["refused"] == []
    r = client.post(f"/api/v1/jobs/{job['id']}/runs", json={})
    assert r.status_code == 202, r.text
    run_id = r.json()["id"]
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep", max_runs=1,
                             lease_s=120.0))
    w.open()
    w.serve_forever()
    run = client.get(f"/api/v1/runs/{run_id}").json()
    assert run["status"] == "finished", run.get("abort_reason")
    offline = simulate(node_spec(run["snapshot"]))
    tm = offline.test_metrics
    assert run["metrics"]["steps"] == tm["steps"]
    assert run["metrics"]["loops"] == tm["loops"]
    assert len(tm["steps"]) == 2 and len(tm["loops"]) == 1
    assert run["expected_duration_s"] == pytest.approx(offline.sequence.duration_s)
