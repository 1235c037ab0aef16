"""Issue 7 through the API: the sizing and stability checks when a run is queued (refused
unless overridden, overrides audited), the checks endpoint, the sequence preview, the rigs'
calibration records and the calibration state in a run's snapshot."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from helpers.api_builders import demo_ids, device_body


def _job(client, *, device: int, profile: int, strategy: str = "pressure_limitation",
         **extra) -> int:
    r = client.post("/api/v1/jobs", json={"name": "q", "profile_id": profile,
                                          "device_id": device, "strategy": strategy, **extra})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_demo_job_passes_its_checks(client):
    ids = demo_ids(client)
    r = client.get(f"/api/v1/jobs/{ids['job']}/checks")
    assert r.status_code == 200, r.text
    c = r.json()
    assert c["sizing"]["ok"] is True and c["refused"] == []
    assert c["stability"]["verdict"] == "stable"
    assert c["stability"]["small_gain_satisfied"] is True
    assert {p["name"] for p in c["sizing"]["points"]} == {"BTO", "RTO", "ETO", "BTC", "RTC",
                                                         "ETC"}
    assert client.get(f"/api/v1/jobs/{ids['job']}").json()["safety_factor"] == 1.25


def test_undersized_device_is_refused_then_queued_with_an_audited_override(client):
    ids = demo_ids(client)
    dev = client.post("/api/v1/devices", json=device_body(serial="SMALL-1",
                                                          rated_torque_nm=4500.0)).json()["id"]
    job = _job(client, device=dev, profile=ids["profile:paper-nominal"])
    checks = client.get(f"/api/v1/jobs/{job}/checks").json()
    assert checks["refused"] == ["sizing"]
    r = client.post(f"/api/v1/jobs/{job}/runs", json={})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["type"] == "undersized_device" and d["loc"][-1] == "device"
    assert "BTO 5000" in d["msg"] and "rated torque 4500" in d["msg"]
    assert client.get("/api/v1/runs", params={"job": job}).json()["total"] == 0  # nothing stored
    r = client.post(f"/api/v1/jobs/{job}/runs", json={"override_sizing": True})
    assert r.status_code == 422 and "override_reason" in r.text
    r = client.post(f"/api/v1/jobs/{job}/runs", json={"override_sizing": True,
                                                      "override_reason": "vendor waiver 17"})
    assert r.status_code == 202, r.text
    run = r.json()
    assert run["checks_overridden"] == ["sizing"]
    assert run["snapshot"]["checks"]["override_reason"] == "vendor waiver 17"
    audit = client.get("/api/v1/audit", params={"action": "queue_run"}).json()["items"]
    mine = [a for a in audit if a["target_id"] == str(run["id"])
            or a["target_id"] == run["id"]]
    assert mine and mine[0]["details"]["overridden"] == ["sizing"]


def test_a_larger_safety_factor_makes_the_demo_device_undersized(client):
    ids = demo_ids(client)
    job = _job(client, device=ids["device"], profile=ids["profile:paper-nominal"],
               safety_factor=1.5)
    assert client.get(f"/api/v1/jobs/{job}/checks").json()["refused"] == ["sizing"]
    r = client.post("/api/v1/jobs", json={"name": "x", "profile_id": 1, "device_id": 1,
                                          "strategy": "flow_control", "safety_factor": 0.5})
    assert r.status_code == 422 and "safety_factor" in str(r.json()["detail"][0]["loc"])


def test_a_job_predicted_unstable_is_flagged_and_refused(client):
    ids = demo_ids(client)
    r = client.put("/api/v1/rigs/sim-oil", json={
        "simulated": True, "parameters": {"port_compliance_m3_pa": 0.0}})
    assert r.status_code == 201, r.text
    job = _job(client, device=ids["device"], profile=ids["profile:paper-nominal"],
               strategy="flow_control")
    c = client.get(f"/api/v1/jobs/{job}/checks", params={"rig": "sim-oil"}).json()
    assert c["stability"]["verdict"] == "unstable" and c["refused"] == ["stability"]
    ok = client.get(f"/api/v1/jobs/{job}/checks", params={"rig": "sim-1"}).json()
    assert ok["stability"]["verdict"] != "unstable" and ok["refused"] == []
    r = client.post(f"/api/v1/jobs/{job}/runs", json={"rig": "sim-oil"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["type"] == "unstable_job"
    assert "Hz" in r.json()["detail"][0]["msg"]
    r = client.post(f"/api/v1/jobs/{job}/runs", json={"rig": "sim-oil",
                                                      "override_stability": True,
                                                      "override_reason": "demonstration"})
    assert r.status_code == 202 and r.json()["checks_overridden"] == ["stability"]


def test_sequence_preview_gives_duration_and_segments(client):
    ids = demo_ids(client)
    r = client.post("/api/v1/jobs/sequence-preview", json={
        "profile_id": ids["profile:paper-nominal"],
        "sequence": [{"type": "step_series", "positions_deg": [45], "step_sizes_pct": [1],
                      "directions": ["up"], "settle_s": 4, "reversal_s": 2}]})
    assert r.status_code == 200, r.text
    p = r.json()
    assert abs(p["duration_s"] - (45 / 8.19331 + 4 + 2 * 6)) < 0.01
    assert [s["kind"] for s in p["segments"]].count("step") == 2
    bad = client.post("/api/v1/jobs/sequence-preview", json={
        "profile_id": ids["profile:paper-nominal"],
        "sequence": [{"type": "ramp_loop", "from_deg": 50, "to_deg": 120}]})
    assert bad.status_code == 422 and "to_deg" in str(bad.json()["detail"])


def test_calibrations_on_the_rig_and_an_expired_one_marks_the_run(client):
    today = datetime.now(UTC).date()
    assert client.get("/api/v1/rigs/sim-1").json()["calibration"]["state"] == "none"
    sensors = ["torque_transducer", "angle_encoder", "pressure_transducer_cap",
               "pressure_transducer_annulus", "pressure_transducer_source"]
    for i, sensor in enumerate(sensors):
        r = client.post("/api/v1/rigs/sim-1/calibrations", json={
            "sensor": sensor, "certificate_id": f"CERT-{i}",
            "calibrated_on": str(today - timedelta(days=300)),
            "due_on": str(today + timedelta(days=65))})
        assert r.status_code == 201, r.text
    state = client.get("/api/v1/rigs/sim-1/calibrations").json()
    assert state["state"] == "valid" and len(state["sensors"]) == 5
    ids = demo_ids(client)
    run = client.post(f"/api/v1/jobs/{ids['job']}/runs", json={}).json()
    assert run["calibration_state"] == "valid" and run["calibration_expired"] is False
    r = client.post("/api/v1/rigs/sim-1/calibrations", json={
        "sensor": "torque_transducer", "certificate_id": "CERT-OLD",
        "calibrated_on": str(today - timedelta(days=400)),
        "due_on": str(today - timedelta(days=35))})
    assert r.status_code == 201
    # the newer certificate is still in force: an older record does not override it
    assert client.get("/api/v1/rigs/sim-1/calibrations").json()["state"] == "valid"
    r = client.post("/api/v1/rigs/sim-1/calibrations", json={
        "sensor": "torque_transducer", "certificate_id": "CERT-LAPSED",
        "calibrated_on": str(today - timedelta(days=200)),
        "due_on": str(today - timedelta(days=1))})
    state = client.get("/api/v1/rigs/sim-1/calibrations").json()
    assert state["state"] == "expired" and state["expired_sensors"] == ["torque_transducer"]
    run2 = client.post(f"/api/v1/jobs/{ids['job']}/runs", json={}).json()
    assert run2["calibration_expired"] is True and run2["calibration_state"] == "expired"
    # the earlier run keeps what it was queued with
    assert client.get(f"/api/v1/runs/{run['id']}").json()["calibration_expired"] is False
    hist = client.get("/api/v1/rigs/sim-1/calibrations/history").json()
    assert len(hist) == 7


def test_calibration_input_is_validated(client):
    r = client.post("/api/v1/rigs/sim-1/calibrations", json={
        "sensor": "thermometer", "certificate_id": "C", "calibrated_on": "2026-01-01",
        "due_on": "2027-01-01"})
    assert r.status_code == 422 and "sensor" in str(r.json()["detail"][0]["loc"])
    r = client.post("/api/v1/rigs/sim-1/calibrations", json={
        "sensor": "angle_encoder", "certificate_id": "C", "calibrated_on": "2026-01-01",
        "due_on": "2025-01-01"})
    assert r.status_code == 422 and "due_on" in str(r.json()["detail"][0]["loc"])
    r = client.post("/api/v1/rigs/nope/calibrations", json={
        "sensor": "angle_encoder", "certificate_id": "C", "calibrated_on": "2026-01-01",
        "due_on": "2027-01-01"})
    assert r.status_code == 404
