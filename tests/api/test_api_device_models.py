"""Device models and units (issue 17, items 1 and 2): /device-models, /devices as units of a
model, jobs that target a model (and may pin a unit), a run queued for a serial."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from helpers.api_builders import demo_ids, device_body, job_body
from helpers.auth import make_client
from valverig.db.models import AuditEntry, Device

M, D, J, RUNS = "/api/v1/device-models", "/api/v1/devices", "/api/v1/jobs", "/api/v1/runs"


def model_body(**extra):
    body = device_body(**extra)
    body.pop("serial")
    return body


def _only(r, status):
    assert r.status_code == status, r.text
    (d,) = r.json()["detail"]
    return d


def _total(client, path):
    return client.get(path, params={"include_retired": True}).json()["total"]


def test_device_model_crud_revisions_and_retire(client):
    r = client.post(M, json=model_body(description="rack and pinion"))
    assert r.status_code == 201, r.text
    m = r.json()
    assert r.headers["etag"] == '"1"' and r.headers["location"] == f"{M}/{m['id']}"
    assert (m["model"], m["revision"], m["units"], m["simulation"]) == ("SY-1", 1, 0, None)
    assert client.get(f"{M}/{m['id']}").json() == m
    r = client.put(f"{M}/{m['id']}", json=model_body(rated_torque_nm=5500.0),
                   headers={"If-Match": '"1"'})
    assert r.status_code == 200 and r.json()["revision"] == 2
    assert r.json()["rated_torque_nm"] == 5500.0
    stale = client.put(f"{M}/{m['id']}", json=model_body(), headers={"If-Match": '"1"'})
    assert stale.status_code == 409
    bad = _only(client.post(M, json=model_body(max_allowable_torque_nm=10.0)), 422)
    assert "max_allowable_torque_nm" in bad["msg"]
    assert _only(client.post(M, json={**model_body(), "serial": "x"}), 422)["loc"] == [
        "body", "serial"]
    # retired: hidden from the list, no new unit or job of it
    assert client.post(f"{M}/{m['id']}/retire").json()["retired"] is True
    assert m["id"] not in {x["id"] for x in client.get(M).json()["items"]}
    d = _only(client.post(D, json={"serial": "U-1", "device_model_id": m["id"]}), 422)
    assert d["loc"] == ["body", "device_model_id"] and "retired" in d["msg"]
    assert client.get(f"{M}/424242").status_code == 404


def test_a_unit_reads_its_models_type_fields(client):
    m = client.post(M, json=model_body(model="RP-9", simulation={"kp_per_rad": 30.0})).json()
    r = client.post(D, json={"serial": "RP9-001", "device_model_id": m["id"]})
    assert r.status_code == 201, r.text
    unit = r.json()
    assert unit["device_model_id"] == m["id"] and unit["model"] == "RP-9"
    assert unit["rated_torque_nm"] == 5000.0 and unit["simulation"]["kp_per_rad"] == 30.0
    assert client.get(f"{M}/{m['id']}").json()["units"] == 1
    # the model's edit is what every unit says from now on
    client.put(f"{M}/{m['id']}", json=model_body(model="RP-9b"))
    assert client.get(f"{D}/{unit['id']}").json()["model"] == "RP-9b"
    listed = client.get(D, params={"device_model_id": m["id"]}).json()
    assert [u["serial"] for u in listed["items"]] == ["RP9-001"]
    d = _only(client.post(D, json={"serial": "X-1", "device_model_id": 424242}), 422)
    assert d["loc"] == ["body", "device_model_id"] and "does not exist" in d["msg"]
    # a unit moves to another model by PUT with its id; If-Match the unit's revision
    other = client.post(M, json=model_body(model="RP-10")).json()
    r = client.put(f"{D}/{unit['id']}", json={"serial": "RP9-001", "device_model_id": other["id"]},
                   headers={"If-Match": '"1"'})
    assert r.status_code == 200, r.text
    assert (r.json()["device_model_id"], r.json()["model"], r.json()["revision"]) == (
        other["id"], "RP-10", 2)
    assert client.get(f"{M}/{m['id']}").json()["units"] == 0


def test_a_device_posted_with_type_fields_gets_a_model_that_has_them(client):
    """Clients written before device models: the same type fields name one model."""
    before = _total(client, M)
    a = client.post(D, json=device_body(serial="OLD-1")).json()
    b = client.post(D, json=device_body(serial="OLD-2")).json()
    c = client.post(D, json=device_body(serial="OLD-3", model="SY-2")).json()
    assert a["device_model_id"] == b["device_model_id"] != c["device_model_id"]
    assert _total(client, M) == before + 2
    # PUT with other type fields moves the unit to a model with them; the old one stays
    r = client.put(f"{D}/{b['id']}", json=device_body(serial="OLD-2", model="SY-2"))
    assert r.status_code == 200 and r.json()["device_model_id"] == c["device_model_id"]
    assert client.get(f"{D}/{a['id']}").json()["model"] == "SY-1"
    # PUT with the unit's own type fields keeps it where it is
    same = client.put(f"{D}/{a['id']}", json=device_body(serial="OLD-1b")).json()
    assert same["device_model_id"] == a["device_model_id"] and same["serial"] == "OLD-1b"


@pytest.mark.parametrize(("body", "loc", "words"), [
    ({"serial": "N-1"}, ["body", "device_model_id"], "Field required"),
    ({"serial": "N-1", "device_model_id": 1, "model": "SY-1"}, ["body", "device_model_id"],
     "not both"),
    ({"serial": "N-1", "model": "SY-1", "manufacturer": "ACME", "actuator_type": "x",
      "rated_torque_nm": 1.0, "max_allowable_torque_nm": 2.0}, ["body", "supply_pressure_bar"],
     "Field required"),
])
def test_a_device_without_one_model_is_refused_naming_the_field(client, body, loc, words):
    before = _total(client, D), _total(client, M)
    d = _only(client.post(D, json=body), 422)
    assert d["loc"] == loc and words in d["msg"]
    assert (_total(client, D), _total(client, M)) == before


def test_a_job_targets_a_model_and_may_pin_a_unit(client):
    ids = demo_ids(client)
    demo_unit = client.get(f"{D}/{ids['device']}").json()
    # as before: device_id alone, the unit's model, the unit pinned
    old = client.post(J, json=job_body(ids["profile:paper-nominal"], ids["device"]))
    assert old.status_code == 201, old.text
    assert (old.json()["device_model_id"], old.json()["device_id"]) == (
        demo_unit["device_model_id"], ids["device"])
    body = job_body(ids["profile:paper-nominal"], ids["device"])
    del body["device_id"]
    new = client.post(J, json={**body, "device_model_id": demo_unit["device_model_id"]})
    assert new.status_code == 201 and new.json()["device_id"] is None
    assert client.get(J).json()["items"][-1]["device_model_id"] == demo_unit["device_model_id"]
    other = client.post(M, json=model_body()).json()
    d = _only(client.post(J, json={**job_body(ids["profile:paper-nominal"], ids["device"]),
                                   "device_model_id": other["id"]}), 422)
    assert d["loc"] == ["body", "device_id"] and d["type"] == "wrong_model"
    d = _only(client.post(J, json=body), 422)
    assert d["loc"] == ["body", "device_model_id"] and d["type"] == "missing"


def _model_job(client, ids, **model):
    """A job of a new model (a copy of the demo's type), pinning no unit."""
    demo = client.get(f"{D}/{ids['device']}").json()
    fields = {k: demo[k] for k in ("model", "manufacturer", "actuator_type", "description",
                                   "rated_torque_nm", "max_allowable_torque_nm",
                                   "supply_pressure_bar", "simulation")}
    m = client.post(M, json={**fields, **model}).json()
    body = job_body(ids["profile:paper-nominal"], ids["device"])
    del body["device_id"]
    job = client.post(J, json={**body, "device_model_id": m["id"]})
    assert job.status_code == 201, job.text
    return m, job.json()


def test_a_run_is_queued_for_a_serial_of_the_jobs_model(client, db):
    ids = demo_ids(client)
    m, job = _model_job(client, ids, model="SY-5000 lot")
    unit = client.post(D, json={"serial": "SY5-0042", "device_model_id": m["id"]}).json()
    # found by its normalised serial: case and fullwidth forms
    r = client.post(f"{J}/{job['id']}/runs", json={"serial": " \uff53y5-0042 "})
    assert r.status_code == 202, r.text
    run = r.json()
    assert (run["device_id"], run["serial"], run["device_model_id"], run["lot_id"]) == (
        unit["id"], "SY5-0042", m["id"], None)
    dev = run["snapshot"]["device"]
    assert run["snapshot"]["snapshot_version"] == 2
    assert (dev["id"], dev["serial"], dev["device_model_id"], dev["device_model_revision"]) == (
        unit["id"], "SY5-0042", m["id"], 1)
    assert dev["model"] == "SY-5000 lot" and dev["rated_torque_nm"] == m["rated_torque_nm"]
    # every check ran as today
    checks = run["snapshot"]["checks"]
    assert {"reach", "runnable", "sizing", "stability", "calibration"} <= set(checks)
    assert checks["sizing"]["ok"] and checks["reach"]["ok"]
    # no serial: the job pins no unit
    d = _only(client.post(f"{J}/{job['id']}/runs", json={}), 422)
    assert d["loc"] == ["body", "serial"] and d["type"] == "missing"
    d = _only(client.post(f"{J}/{job['id']}/runs"), 422)
    assert d["loc"] == ["body", "serial"]


def test_an_unknown_serial_is_registered_on_the_fly_and_audited(client, db):
    ids = demo_ids(client)
    m, job = _model_job(client, ids)
    r = client.post(f"{J}/{job['id']}/runs", json={"serial": "FRESH-7"})
    assert r.status_code == 202, r.text
    unit = client.get(f"{D}/{r.json()['device_id']}").json()
    assert (unit["serial"], unit["device_model_id"]) == ("FRESH-7", m["id"])
    with db.sessionmaker() as s:
        (entry,) = s.scalars(select(AuditEntry).where(AuditEntry.action == "register_unit"))
        assert (entry.target_type, entry.target_id) == ("devices", str(unit["id"]))
        assert entry.details["serial"] == "FRESH-7" and entry.actor == "test-admin"
    # the same serial again: the unit registered, not a second one
    again = client.post(f"{J}/{job['id']}/runs", json={"serial": "fresh-7"}).json()
    assert again["device_id"] == unit["id"]


def test_a_lab_can_forbid_registering_units_on_the_fly(db, api_tokens):
    from valverig.api.app import create_app
    from valverig.config import Settings

    app = create_app(Settings(database_url=db.url, register_units_on_the_fly=False))
    with make_client(app, api_tokens["technician"]) as client:
        ids = demo_ids(client)
        _, job = _model_job(client, ids)
        before = _total(client, D)
        d = _only(client.post(f"{J}/{job['id']}/runs", json={"serial": "FRESH-8"}), 422)
        assert d["loc"] == ["body", "serial"] and d["type"] == "unknown_serial"
        assert "VALVERIG_REGISTER_UNITS_ON_THE_FLY" in d["msg"]
        assert _total(client, D) == before and client.get(RUNS).json()["total"] == 0


def test_a_serial_of_another_models_unit_is_refused_naming_both(client):
    ids = demo_ids(client)
    m, job = _model_job(client, ids, model="Other")
    d = _only(client.post(f"{J}/{job['id']}/runs", json={"serial": "demo-sy-5000"}), 422)
    assert d["loc"] == ["body", "serial"] and d["type"] == "wrong_model"
    demo_model = client.get(f"{D}/{ids['device']}").json()["device_model_id"]
    assert f"device model {demo_model} ('SY-5000 (simulated)')" in d["msg"]
    assert f"device model {m['id']} ('Other')" in d["msg"]
    assert client.get(RUNS).json()["total"] == 0


def test_a_pinned_job_queues_its_unit_without_a_serial_and_another_with_one(client):
    ids = demo_ids(client)
    job = client.get(J).json()["items"][0]
    assert job["device_id"] == ids["device"]
    run = client.post(f"{J}/{job['id']}/runs").json()
    assert (run["device_id"], run["serial"]) == (ids["device"], "DEMO-SY-5000")
    other = client.post(f"{J}/{job['id']}/runs", json={"serial": "DEMO-2"}).json()
    assert other["serial"] == "DEMO-2" and other["device_id"] != ids["device"]
    assert other["device_model_id"] == run["device_model_id"]


@pytest.mark.parametrize("serial", ["", "   ", "S" * 101, "AB\u0007C", "AB\u200bC", "\ufdfa" * 30])
def test_a_bad_serial_is_a_422_naming_it_and_nothing_is_stored(client, serial):
    job = client.get(J).json()["items"][0]
    before = _total(client, D)
    d = _only(client.post(f"{J}/{job['id']}/runs", json={"serial": serial}), 422)
    assert d["loc"] == ["body", "serial"]
    assert _total(client, D) == before and client.get(RUNS).json()["total"] == 0


def test_the_archive_filters_by_serial_prefix(client):
    job = client.get(J).json()["items"][0]
    for serial in ("LOT-A-1", "LOT-A-2", "LOT-B-1"):
        assert client.post(f"{J}/{job['id']}/runs", json={"serial": serial}).status_code == 202
    client.post(f"{J}/{job['id']}/runs")

    def serials(**q):
        return sorted(r["serial"] for r in client.get(RUNS, params=q).json()["items"])

    assert serials(serial="lot-a") == ["LOT-A-1", "LOT-A-2"]
    assert serials(serial="LOT-") == ["LOT-A-1", "LOT-A-2", "LOT-B-1"]
    assert serials(serial="LOT-B-1") == ["LOT-B-1"]
    assert serials(serial="%") == [] and serials(serial="_OT") == []  # no LIKE wildcards
    assert client.get(RUNS, params={"serial": "LOT"}).json()["total"] == 3
    d = _only(client.get(RUNS, params={"serial": "A\u0007"}), 422)
    assert d["loc"] == ["query", "serial"]


def test_queueing_by_serial_needs_a_technician(app, api_tokens, client, db):
    job = client.get(J).json()["items"][0]
    with make_client(app, api_tokens["viewer"]) as viewer:
        r = viewer.post(f"{J}/{job['id']}/runs", json={"serial": "V-1"})
        assert r.status_code == 403
    with db.sessionmaker() as s:
        assert not s.scalar(select(func.count()).select_from(Device).where(
            Device.serial == "V-1"))
