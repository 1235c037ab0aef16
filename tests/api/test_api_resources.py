"""/devices, /jobs, /rigs and /health."""

from __future__ import annotations

from helpers.api_builders import demo_ids, device_body, job_body, profile_body
from valverig.db import migrate
from valverig.physics.parameters import PositionerParameters, RigParameters

D, J, R = "/api/v1/devices", "/api/v1/jobs", "/api/v1/rigs"


def test_health_reports_database_and_schema(client, db):
    h = client.get("/api/v1/health")
    assert h.status_code == 200
    body = h.json()
    assert body["status"] == "ok"
    assert body["database"] == {"ok": True, "backend": db.kind}
    head = migrate.head_revision()
    assert body["schema"] == {"head": head, "current": head, "up_to_date": True}
    assert body["software_version"]


def test_demo_device_has_physics_defaults(client):
    devs = client.get(D).json()["items"]
    demo = next(d for d in devs if d["serial"] == "DEMO-SY-5000")
    assert demo["actuator_type"] == "scotch_yoke"
    assert demo["simulation"] == PositionerParameters().model_dump(mode="json")


def test_device_crud_and_duplicate_serial(client):
    r = client.post(D, json=device_body())
    assert r.status_code == 201, r.text
    dev = r.json()
    assert dev["simulation"] is None and dev["revision"] == 1
    dup = client.post(D, json=device_body())
    assert dup.status_code == 409
    assert dup.json()["detail"][0]["loc"] == ["body", "serial"]
    r = client.put(f"{D}/{dev['id']}", json=device_body(model="SY-2"), headers={"If-Match": '"1"'})
    assert r.status_code == 200 and r.json()["model"] == "SY-2" and r.json()["revision"] == 2
    stale = client.put(f"{D}/{dev['id']}", json=device_body(), headers={"If-Match": '"1"'})
    assert stale.status_code == 409
    other = client.post(D, json=device_body(serial="SN-2")).json()
    taken = client.put(f"{D}/{other['id']}", json=device_body(serial="SN-0001"))
    assert taken.status_code == 409
    assert client.get(f"{D}/{other['id']}").json()["serial"] == "SN-2"


def test_device_validation(client):
    r = client.post(D, json=device_body(max_allowable_torque_nm=100.0))
    assert r.status_code == 422
    assert "max_allowable_torque_nm" in r.json()["detail"][0]["msg"]
    r = client.post(D, json=device_body(simulation={"kp_per_rad": -1}))
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "simulation", "kp_per_rad"]
    r = client.post(D, json=device_body(simulation={"no_such": 1}))
    assert r.json()["detail"][0]["type"] == "extra_forbidden"
    r = client.post(D, json=device_body(rated_torque_nm="lots"))
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "rated_torque_nm"]
    assert client.get(f"{D}/424242").status_code == 404
    assert client.get(f"{D}/abc").status_code == 422


def test_device_partial_simulation_is_filled_with_defaults(client):
    r = client.post(D, json=device_body(simulation={"kp_per_rad": 30.0}))
    sim = r.json()["simulation"]
    assert sim["kp_per_rad"] == 30.0
    assert sim["ki_per_rad_s"] == PositionerParameters().ki_per_rad_s


def test_retired_device_hidden_and_not_usable_for_new_jobs(client):
    ids = demo_ids(client)
    dev = client.post(D, json=device_body()).json()
    client.post(f"{D}/{dev['id']}/retire")
    assert dev["id"] not in [d["id"] for d in client.get(D).json()["items"]]
    r = client.post(J, json=job_body(ids["profile:paper-nominal"], dev["id"]))
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "device_id"]


def test_demo_job(client):
    listed = client.get(J).json()["items"][0]
    # a list item carries the sequence's stored summary, not its steps (issue 14)
    assert "sequence" not in listed
    assert listed["sequence_summary"] == {"steps": 1, "segments": 4,
                                          "duration_s": listed["sequence_duration_s"]}
    job = client.get(f"{J}/{listed['id']}").json()
    assert {k: v for k, v in job.items() if k != "sequence"} == listed
    assert job["strategy"] == "pressure_limitation"
    assert job["sequence"] == [{"type": "stroke", "speed_deg_s": job["sequence"][0]["speed_deg_s"],
                                "start_hold_s": 1.0, "open_hold_s": 2.0}]
    assert job["criteria_text"] == [
        "torque RMS error ≤ 5 % of max (marginal above 4 %)", "torque peak error ≤ 15 % of max",
        "each stroke 8–14 s", "final position within ±1 deg"]
    assert 24 < job["sequence_duration_s"] < 26


def test_job_create_update_and_validation(client):
    ids = demo_ids(client)
    pid, did = ids["profile:paper-nominal"], ids["device"]
    r = client.post(J, json=job_body(pid, did, controller_overrides={"pressure_kp_max": 10}))
    assert r.status_code == 201, r.text
    job = r.json()
    assert job["controller_overrides"] == {"pressure_kp_max": 10.0}
    r = client.put(f"{J}/{job['id']}", json=job_body(pid, did, strategy="flow_control"),
                   headers={"If-Match": '"1"'})
    assert r.status_code == 200 and r.json()["strategy"] == "flow_control"
    bad = [
        (job_body(pid, did, strategy="magic"), ["body", "strategy"]),
        (job_body(999, did), ["body", "profile_id"]),
        (job_body(pid, 999), ["body", "device_id"]),
        (job_body(pid, did, sequence=[{"type": "ramp", "target_deg": 95}]),
         ["body", "sequence", 0, "target_deg"]),
        (job_body(pid, did, sequence=[{"type": "hold", "duration_s": -1}]),
         ["body", "sequence", 0, "hold", "duration_s"]),
        (job_body(pid, did, sequence=[]), ["body", "sequence"]),
        (job_body(pid, did, controller_overrides={"rate_hz": 5}),
         ["body", "controller_overrides", "rate_hz"]),
        (job_body(pid, did, controller_overrides={"nope": 1}),
         ["body", "controller_overrides", "nope"]),
        (job_body(pid, did, criteria={"stroke_time_s": {"min": 14, "max": 8}}),
         ["body", "criteria", "stroke_time_s"]),
        (job_body(pid, did, criteria={"bogus": {"max": 1}}), ["body", "criteria", "bogus"]),
    ]
    for body, loc in bad:
        r = client.post(J, json=body)
        assert r.status_code == 422, (body, r.text)
        assert r.json()["detail"][0]["loc"] == loc, r.json()


def test_job_sequence_checked_against_the_profile_run(client):
    ids = demo_ids(client)
    p80 = client.post("/api/v1/profiles", json=profile_body(run_deg=80.0)).json()
    seq = [{"type": "ramp", "target_deg": 85}]
    r = client.post(J, json=job_body(p80["id"], ids["device"], sequence=seq))
    assert r.status_code == 422
    assert "beyond the profile's run of 80 deg" in r.json()["detail"][0]["msg"]


def test_rigs_sim1_seeded_and_put(client):
    rigs = client.get(R).json()
    assert rigs["total"] == 1
    sim = rigs["items"][0]
    assert sim["name"] == "sim-1" and sim["simulated"] is True and sim["status"] == "offline"
    assert sim["parameters"] == RigParameters().model_dump(mode="json")
    assert sim["pressure_limit_bar"] == 250.0
    r = client.put(f"{R}/rig-400", json={"parameters": {"pressure_limit_bar": 400}})
    assert r.status_code == 201
    assert r.json()["parameters"]["bore_mm"] == 63.0 and r.json()["simulated"] is False
    r = client.put(f"{R}/rig-400", json={"description": "lab 2", "status": "maintenance"},
                   headers={"If-Match": '"1"'})
    assert r.status_code == 200
    assert r.json()["pressure_limit_bar"] == 400.0 and r.json()["status"] == "maintenance"
    assert client.put(f"{R}/rig-400", json={}, headers={"If-Match": '"1"'}).status_code == 409
    assert client.get(f"{R}/nope").status_code == 404
    assert client.put(f"{R}/bad name!", json={}).status_code in (404, 422)
    r = client.put(f"{R}/sim-1", json={"parameters": {"rod_mm": 70}})
    assert r.status_code == 422
    r = client.put(f"{R}/sim-1", json={"status": "running"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "status"]
