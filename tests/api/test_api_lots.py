"""Lots (issue 17, item 3): one run per serial, queued in order, all or nothing; the lot's
counts and yield; the archive by lot; bad lots refused naming the serial (item 7)."""

from __future__ import annotations

import pytest
from sqlalchemy import update

from helpers.auth import make_client
from valverig.db.models import Run

J, D, LOTS, RUNS = "/api/v1/jobs", "/api/v1/devices", "/api/v1/lots", "/api/v1/runs"


def _demo_job(client):
    return client.get(J).json()["items"][0]


def _only(r, status):
    assert r.status_code == status, r.text
    (d,) = r.json()["detail"]
    return d


def _counts(client):
    return (client.get(RUNS).json()["total"], client.get(LOTS).json()["total"],
            client.get(D, params={"include_retired": True}).json()["total"])


def test_a_lot_queues_one_run_per_serial_in_order(client):
    job = _demo_job(client)
    serials = ["LOT-003", "LOT-001", "LOT-002"]
    r = client.post(f"{J}/{job['id']}/lots", json={"serials": serials, "name": "week 52"})
    assert r.status_code == 201, r.text
    lot = r.json()
    assert r.headers["location"] == f"{LOTS}/{lot['id']}"
    assert (lot["name"], lot["job_id"], lot["rig"], lot["size"]) == (
        "week 52", job["id"], "sim-1", 3)
    assert [run["serial"] for run in lot["runs"]] == serials
    ids = [run["id"] for run in lot["runs"]]
    assert ids == sorted(ids)  # queued in the order of the serials
    assert all(run["lot_id"] == lot["id"] and run["status"] == "queued"
               and run["job_id"] == job["id"] for run in lot["runs"])
    assert len({run["device_id"] for run in lot["runs"]}) == 3
    assert lot["counts"] == {"pass": 0, "marginal": 0, "fail": 0, "no_verdict": 0,
                             "pending": 3}
    assert lot["yield_pct"] is None and lot["created_by"] == "test-admin"
    assert client.get(f"{LOTS}/{lot['id']}").json() == lot
    # each run, as GET /runs/{id} answers it, says its lot and unit
    one = client.get(f"{RUNS}/{ids[1]}").json()
    assert (one["lot_id"], one["serial"]) == (lot["id"], "LOT-001")
    assert one["snapshot"]["device"]["serial"] == "LOT-001"
    # the archive by lot
    listed = client.get(RUNS, params={"lot_id": lot["id"], "sort": "id"}).json()
    assert [x["serial"] for x in listed["items"]] == serials and listed["total"] == 3
    assert client.get(RUNS, params={"lot": lot["id"]}).json()["total"] == 3
    client.post(f"{J}/{job['id']}/runs")  # a run outside the lot
    assert client.get(RUNS, params={"lot_id": lot["id"]}).json()["total"] == 3
    d = _only(client.get(RUNS, params={"lot_id": lot["id"], "lot": lot["id"] + 1}), 422)
    assert d["loc"] == ["query", "lot_id"]


def test_a_lot_counts_its_outcomes_and_its_yield(client, db):
    job = _demo_job(client)
    lot = client.post(f"{J}/{job['id']}/lots",
                      json={"serials": [f"Y-{i}" for i in range(6)]}).json()
    assert lot["name"] == f"{job['name']}: 6 units"
    ids = [r["id"] for r in lot["runs"]]
    outcomes = [("finished", "pass"), ("finished", "pass"), ("finished", "marginal"),
                ("finished", "fail"), ("aborted", None), ("queued", None)]
    with db.sessionmaker() as s:
        for run_id, (status, verdict) in zip(ids, outcomes, strict=True):
            s.execute(update(Run).where(Run.id == run_id).values(status=status,
                                                                 verdict=verdict))
        s.commit()
    got = client.get(f"{LOTS}/{lot['id']}").json()
    assert got["counts"] == {"pass": 2, "marginal": 1, "fail": 1, "no_verdict": 1,
                             "pending": 1}
    assert got["yield_pct"] == 50.0
    listed = client.get(LOTS).json()
    assert listed["total"] == 1 and listed["items"][0]["counts"] == got["counts"]
    assert listed["items"][0]["yield_pct"] == 50.0 and "runs" not in listed["items"][0]
    assert client.get(LOTS, params={"job": job["id"] + 1000}).json()["total"] == 0
    assert client.get(f"{LOTS}/424242").status_code == 404


def test_a_bad_serial_refuses_the_whole_lot_with_its_index(client):
    job = _demo_job(client)
    other = client.post("/api/v1/device-models", json={
        "model": "Other", "manufacturer": "x", "actuator_type": "electric",
        "rated_torque_nm": 1e4, "max_allowable_torque_nm": 2e4,
        "supply_pressure_bar": 6.0}).json()
    client.post(D, json={"serial": "FOREIGN-1", "device_model_id": other["id"]})
    before = _counts(client)
    d = _only(client.post(f"{J}/{job['id']}/lots", json={
        "serials": ["NEW-1", "NEW-2", "NEW-3", "foreign-1"]}), 422)
    assert d["loc"] == ["body", "serials", 3] and d["type"] == "wrong_model"
    assert "Other" in d["msg"]
    # all or nothing: no run, no lot, and the units 0 to 2 were not registered either
    assert _counts(client) == before


@pytest.mark.parametrize(("serials", "loc", "words"), [
    ([], ["body", "serials"], "at least 1"),
    ([f"S-{i}" for i in range(1001)], ["body", "serials"], "at most 1000"),
    (["A-1", "B-1", "\uff41-1"], ["body", "serials", 2], "serials[0]"),
    (["A-1", "a-1 "], ["body", "serials", 1], "again"),
    (["A-1", "B-1", "C\u0000-1"], ["body", "serials", 2], "U+0000"),
    (["A-1", "B-1", "C\u0007-1"], ["body", "serials", 2], "U+0007"),
    (["A-1", "  "], ["body", "serials", 1], "at least 1"),
    (["A-1", "S" * 101], ["body", "serials", 1], "at most 100"),
    ("A-1", ["body", "serials"], "list"),
])
def test_a_bad_lot_is_a_422_naming_the_field_and_nothing_is_stored(client, serials, loc,
                                                                   words):
    job = _demo_job(client)
    before = _counts(client)
    r = client.post(f"{J}/{job['id']}/lots", json={"serials": serials})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(d["loc"] == loc and words in d["msg"] for d in detail), detail
    assert _counts(client) == before


def test_a_lot_without_a_serial_for_a_pinned_job_or_a_bad_job(client):
    job = _demo_job(client)
    assert _only(client.post(f"{J}/{job['id']}/lots", json={}), 422)["loc"] == [
        "body", "serials"]
    assert client.post(f"{J}/424242/lots", json={"serials": ["A"]}).status_code == 404
    d = _only(client.post(f"{J}/{job['id']}/lots", json={"serials": ["A"], "rig": "nope"}),
              422)
    assert d["loc"] == ["body", "rig"]
    assert client.get(RUNS).json()["total"] == 0


def test_queueing_a_lot_needs_a_technician(app, api_tokens, client):
    job = _demo_job(client)
    with make_client(app, api_tokens["viewer"]) as viewer:
        assert viewer.post(f"{J}/{job['id']}/lots", json={"serials": ["V-1"]}
                           ).status_code == 403
        assert viewer.get(LOTS).status_code == 200
    with make_client(app, api_tokens["technician"]) as tech:
        r = tech.post(f"{J}/{job['id']}/lots", json={"serials": ["T-1"]})
        assert r.status_code == 201 and r.json()["created_by"] == "test-technician"


def test_the_archive_and_the_statistics_filter_by_operator(client, db):
    job = _demo_job(client)
    lot = client.post(f"{J}/{job['id']}/lots",
                      json={"serials": ["OP-1", "OP-2", "OP-3"]}).json()
    ids = [r["id"] for r in lot["runs"]]
    with db.sessionmaker() as s:
        for run_id, who in zip(ids, ["alice", "alan", "bob"], strict=True):
            s.execute(update(Run).where(Run.id == run_id).values(operator=who))
        s.commit()

    def listed(**params):
        r = client.get(RUNS, params={"lot": lot["id"], "sort": "id", **params})
        assert r.status_code == 200, r.text
        return [x["id"] for x in r.json()["items"]]

    assert listed(operator="alice") == ids[:1]
    assert listed(operator="al") == []  # exact without the *
    assert listed(operator="al*") == ids[:2]
    assert listed(operator="bob") == ids[2:]
    assert listed(operator="%*") == []  # the prefix is taken literally
    stats = client.get("/api/v1/stats/runs", params={"lot": lot["id"], "operator": "al*",
                                                     "group_by": "operator"})
    assert stats.status_code == 200, stats.text
    assert sorted(g["group"] for g in stats.json()["items"]) == ["alan", "alice"]
    d = _only(client.get(RUNS, params={"operator": ""}), 422)
    assert d["loc"] == ["query", "operator"]
