"""A torque profile's limits through the API on SQLite and PostgreSQL: the
reach check on huge torques and on a rig past its dead centre, the lossless CSV export, the
CSV size limits per run, strict CSV numbers, -0.0, and the import's query parameters."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from helpers.api_builders import demo_ids, job_body
from helpers.campaigns import small_campaign
from valverig.db import profiles as svc
from valverig.db.session import transaction
from valverig.physics.profiles import MAX_POINTS, Curve, TorqueProfile

P, J = "/api/v1/profiles", "/api/v1/jobs"
HEADER = "angle_deg,opening_torque_nm,closing_torque_nm\n"
LONG_NUMBER = re.compile(r"\d{20}")


def _import(client, text: str, **params):
    params.setdefault("name", "csv-valve")
    return client.post(f"{P}/import", params=params, content=text.encode(),
                       headers={"content-type": "text/csv"})


def _stored(client) -> int:
    return client.get(P, params={"include_retired": True}).json()["total"]


def _legacy_profile(db, name: str, peak: float) -> int:
    """A profile stored before torques were bounded (inserted past the validation)."""
    c = Curve(np.array([0.0, 30.0, 60.0, 90.0]), np.array([1.0, 1.0, 1.0, peak]))
    with transaction(db.sessionmaker) as s:
        return svc.create(s, profile=TorqueProfile(name, c, c)).id


# ---- 1. huge finite torques ----------------------------------------------------------------

def test_a_torque_above_ten_mega_newton_metres_is_refused_at_creation(client):
    before = _stored(client)
    body = {"name": "huge", "opening": {"angle_deg": [0, 30, 60, 90],
                                        "torque_nm": [1, 1, 1, 1.7e308]},
            "closing": {"angle_deg": [0, 30, 60, 90], "torque_nm": [1, 1, 1, 1.7e308]}}
    r = client.post(P, json=body)
    assert r.status_code == 422, r.text
    d = r.json()["detail"]
    assert [x["loc"] for x in d] == [["body", "opening", "torque_nm", 3],
                                     ["body", "closing", "torque_nm", 3]]
    assert d[0]["msg"].startswith("must be at most 1e+07 N·m") and "1.7e+308" in d[0]["msg"]
    r = _import(client, HEADER + "0,1,1\n90,1e8,1\n", name="huge-csv")
    assert r.status_code == 422
    assert (r.json()["detail"][0]["line"], r.json()["detail"][0]["column"]) == (
        3, "opening_torque_nm")
    assert _stored(client) == before


@pytest.mark.parametrize("peak, needed, words", [
    (1.7e308, None, "more than 1.798e+308 bar on the annulus"),
    (1e300, 3.8202289e298, "1e+300 N·m at 90 deg on the opening run: it needs 3.82e+298 bar"),
])
def test_queueing_a_stored_huge_torque_is_422_with_a_readable_pressure(client, db, peak,
                                                                       needed, words):
    # audit 1: 1.7e308 N·m answered 500 (pressure_needed_bar = inf is not JSON), 1e300 a
    # message with a 300-digit number
    pid = _legacy_profile(db, f"legacy-{peak:g}", peak)
    job = client.post(J, json=job_body(pid, demo_ids(client)["device"]))
    assert job.status_code == 201, job.text
    r = client.post(f"{J}/{job.json()['id']}/runs", json={"rig": "sim-1"})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "rig"] and d["type"] == "rig_cannot_reach"
    got = d["ctx"]["pressure_needed_bar"]
    assert got is None if needed is None else got == pytest.approx(needed, rel=1e-6)
    assert d["ctx"]["pressure_limit_bar"] == 250.0
    assert words in d["msg"] and not LONG_NUMBER.search(d["msg"]) and len(d["msg"]) < 300
    assert client.get("/api/v1/runs").json()["total"] == 0
    # the checks of that job answer too, with the sizing reasons as readable
    checks = client.get(f"{J}/{job.json()['id']}/checks", params={"rig": "sim-1"})
    assert checks.status_code == 200, checks.text
    sizing = checks.json()["sizing"]
    assert sizing["ok"] is False and sizing["reasons"]
    assert not any(LONG_NUMBER.search(m) for m in sizing["reasons"])
    assert f"ETO {peak:.4g} N·m" in sizing["reasons"][0]


# ---- 2. a rig past its dead centre ---------------------------------------------------------

def _neg_rig(client) -> None:
    params = dict(client.get("/api/v1/rigs/sim-1").json()["parameters"], pivot_y_m=-0.379)
    r = client.put("/api/v1/rigs/rig-neg", json={"parameters": params, "simulated": True})
    assert r.status_code in (200, 201), r.text


def _end_only_job(client, run_deg: float) -> int:
    body = {"name": f"end-only-{run_deg:g}",
            "opening": {"angle_deg": [0, run_deg / 2, run_deg], "torque_nm": [0, 0, 5000]},
            "closing": {"angle_deg": [0, run_deg / 2, run_deg], "torque_nm": [0, 0, 5000]}}
    prof = client.post(P, json=body)
    assert prof.status_code == 201, prof.text
    job = client.post(J, json=job_body(prof.json()["id"], demo_ids(client)["device"]))
    assert job.status_code == 201, job.text
    return job.json()["id"]


def test_a_run_through_the_rigs_dead_centre_is_refused(client):
    # audit 2: τ < 0 at 100 deg on this rig; the run was queued with pressure_needed_bar 0.0
    _neg_rig(client)
    job_id = _end_only_job(client, 100.0)
    r = client.post(f"{J}/{job_id}/runs", json={"rig": "rig-neg"})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["type"] == "rig_cannot_reach" and d["loc"] == ["body", "rig"]
    assert d["ctx"]["pressure_needed_bar"] is None
    assert "dead centre at 95 deg" in d["msg"] and "pivot_y_m -0.379" in d["msg"]
    assert client.get("/api/v1/runs").json()["total"] == 0
    checks = client.get(f"{J}/{job_id}/checks", params={"rig": "rig-neg"})
    assert checks.status_code == 200, checks.text
    reach = checks.json()["reach"]
    assert reach["ok"] is False and reach["pressure_needed_bar"] is None
    assert "reach" in checks.json()["refused"] and "dead centre" in reach["reasons"][0]


def test_a_run_short_of_the_dead_centre_needs_the_pressure_of_its_small_ratio(client):
    _neg_rig(client)
    job_id = _end_only_job(client, 80.0)
    r = client.post(f"{J}/{job_id}/runs", json={"rig": "rig-neg"})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["type"] == "rig_cannot_reach"
    assert d["ctx"]["pressure_needed_bar"] == pytest.approx(2144.4, abs=0.1)
    assert "2144.4 bar on the annulus" in d["msg"]


def test_a_campaign_on_a_rig_geometry_through_its_dead_centre_names_the_field(client):
    # the campaign's rig_parameters are no rig record: the reach check alone refuses them
    r = client.post("/api/v1/campaigns", json=small_campaign(
        builtin_profile="paper-nominal", rig_parameters={"pivot_y_m": -0.379}))
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "rig_parameters", "pivot_y_m"]
    assert d["type"] == "rig_cannot_reach" and "dead centre at 90 deg" in d["msg"]


def test_a_rig_with_a_dead_centre_inside_every_run_is_refused(client):
    params = dict(client.get("/api/v1/rigs/sim-1").json()["parameters"], pivot_y_m=-0.9)
    r = client.put("/api/v1/rigs/rig-dead", json={"parameters": params})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "parameters"]
    assert "pivot_y_m -0.9" in d["msg"] and "dead centre" in d["msg"]
    assert "pivot_x_m / tan(30 deg) = 0.656 m" in d["msg"]
    assert client.get("/api/v1/rigs/rig-dead").status_code == 404


# ---- 3. lossless CSV -----------------------------------------------------------------------

def _awkward_body(name: str = "awkward", n: int = 6000) -> dict:
    run = 90.0 + 1 / 3
    a_open = np.linspace(0.0, run, n)
    a_close = np.linspace(0.0, run, n)
    a_close[1:-1] += run / (n - 1) / 3  # offset: the grids share only their ends
    t_open = 123456789.123456789 / 1e3 * (1 + np.sin(a_open) / 3) + 1 / 3
    t_close = np.arange(1, n + 1) / 3 + 1e-7 / 3
    return {"name": name, "description": "1/3 everywhere", "valve_type": "butterfly",
            "opening": {"angle_deg": a_open.tolist(), "torque_nm": t_open.tolist()},
            "closing": {"angle_deg": a_close.tolist(), "torque_nm": t_close.tolist()}}


def test_csv_export_and_import_give_identical_curves_on_different_grids(client):
    # audit 3: the export wrote %.10g on the union grid, interpolated: nothing came back
    body = _awkward_body()
    created = client.post(P, json=body)
    assert created.status_code == 201, created.text
    p = created.json()
    assert p["opening"] == body["opening"] and p["closing"] == body["closing"]
    exported = client.get(f"{P}/{p['id']}/csv")
    assert exported.status_code == 200
    rows = exported.text.splitlines()
    assert rows[0] == HEADER.strip() and len(rows) - 1 == 2 * 6000 - 2
    assert any(r.endswith(",") for r in rows) and any(",," in r for r in rows)
    again = _import(client, exported.text, name="awkward-copy", valve_type="butterfly")
    assert again.status_code == 201, again.text
    q = again.json()
    assert q["opening"] == p["opening"] and q["closing"] == p["closing"]
    assert q["six_points_nm"] == p["six_points_nm"]
    assert (q["n_points_opening"], q["n_points_closing"]) == (6000, 6000)
    assert client.get(f"{P}/{q['id']}/csv").text == exported.text


def test_a_csv_of_two_full_runs_on_different_grids_is_accepted(client):
    # 10,000 points per run, no angle in common but the ends: 19,998 rows
    n = MAX_POINTS
    a = np.linspace(0.0, 100.0, n)
    b = a.copy()
    b[1:-1] += 100.0 / (n - 1) / 2
    rows = sorted([(x, f"{x!r},{1000 + x!r},") for x in a[1:-1].tolist()]
                  + [(x, f"{x!r},,{2000 - x!r}") for x in b[1:-1].tolist()])
    text = (HEADER + "0.0,1000.0,2000.0\n" + "".join(r + "\n" for _, r in rows)
            + "100.0,1100.0,1900.0\n")
    assert len(text.encode()) < svc.MAX_CSV_BYTES
    r = _import(client, text, name="two-grids")
    assert r.status_code == 201, r.text
    assert (r.json()["n_points_opening"], r.json()["n_points_closing"]) == (n, n)
    # the largest profile there is exports within the import's size limit
    exported = client.get(f"{P}/{r.json()['id']}/csv").text
    assert len(exported.splitlines()) == 2 * n - 1
    assert len(exported.encode()) < svc.MAX_CSV_BYTES


def test_csv_limits_are_per_run(client):
    before = _stored(client)
    # 20,001 data rows: more than two runs of 10,000 points can fill
    rows = "".join(f"{100 * i / 20_000!r},1,\n" for i in range(20_001))
    r = _import(client, HEADER + rows, name="rows")
    assert r.status_code == 413
    assert "20001 data rows, more than the limit of 20000" in r.json()["detail"][0]["msg"]
    # 10,001 points of the closing run in 15,000 rows
    n = 15_000
    text = HEADER + "".join(
        f"{100 * i / (n - 1)!r},{'1' if i % 3 == 0 or i == n - 1 else ''},"
        f"{'' if i % 3 == 0 and 0 < i < n - 1 else '2'}\n" for i in range(n))
    r = _import(client, text, name="closing-too-many")
    assert r.status_code == 413, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "csv", "closing_torque_nm"]
    assert "the closing run has 10001 points" in d["msg"]
    assert "more than the limit of 10000 points per run" in d["msg"]
    assert _stored(client) == before


def test_empty_cells_and_errors_through_the_api(client):
    r = _import(client, HEADER + "0,10,20\n30,,21\n45,11,\n90,12,22\n", name="gaps")
    assert r.status_code == 201, r.text
    assert r.json()["opening"]["angle_deg"] == [0.0, 45.0, 90.0]
    assert r.json()["closing"]["angle_deg"] == [0.0, 30.0, 90.0]
    r = _import(client, HEADER + "0,10,20\n30,,\n90,12,22\n", name="both-empty")
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert (d["line"], d["column"]) == (3, "opening_torque_nm") and "both torque cells" in d["msg"]
    r = _import(client, HEADER + "0,10,20\n,5,5\n90,12,22\n", name="no-angle")
    assert (r.json()["detail"][0]["line"], r.json()["detail"][0]["column"]) == (3, "angle_deg")
    r = _import(client, HEADER + "0,10,20\n45,,20\n90,,22\n", name="one-point")
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "opening", "angle_deg"]
    assert "needs at least 2 points, got 1" in r.json()["detail"][0]["msg"]


# ---- 4. strict numbers, -0.0 ---------------------------------------------------------------

def test_csv_digit_separators_are_refused_naming_line_and_column(client):
    r = _import(client, HEADER + "0,1_000,1\n90,1,1\n", name="underscore")
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert (d["line"], d["column"]) == (2, "opening_torque_nm")
    assert "'1_000' is not a number" in d["msg"] and "no digit separators" in d["msg"]


def test_negative_zero_is_stored_as_zero(client):
    r = _import(client, HEADER + "-0,-0,1\n90,1,-0.0\n", name="neg-zero")
    assert r.status_code == 201, r.text
    assert "-0.0" not in r.text
    p = r.json()
    assert p["six_points_nm"]["BTO"] == 0.0 and p["six_points_nm"]["ETC"] == 1.0
    body = {"name": "neg-zero-json", "opening": {"angle_deg": [0, 90], "torque_nm": [1, -0.0]},
            "closing": {"angle_deg": [-0.0, 90], "torque_nm": [-0.0, 1]}}
    r = client.post(P, json=body)
    assert r.status_code == 201, r.text
    assert "-0.0" not in r.text and "-0.0" not in client.get(f"{P}/{r.json()['id']}").text
    assert math.copysign(1.0, r.json()["six_points_nm"]["ETO"]) == 1.0
    assert "-0" not in client.get(f"{P}/{r.json()['id']}/csv").text


# ---- 5, 6. the import's query parameters ---------------------------------------------------

CSV = HEADER + "0,10,20\n90,12,22\n"


def test_csv_import_takes_valve_type_and_description(client):
    # audit 5: valve_type was dropped, every CSV profile was a "ball"
    r = _import(client, CSV, name="bfly", valve_type="butterfly", description="DN 300 ")
    assert r.status_code == 201, r.text
    assert (r.json()["valve_type"], r.json()["description"]) == ("butterfly", "DN 300")
    got = client.get(f"{P}/{r.json()['id']}").json()
    assert (got["valve_type"], got["description"]) == ("butterfly", "DN 300")
    assert _import(client, CSV, name="default").json()["valve_type"] == "ball"


@pytest.mark.parametrize("params, loc", [
    ({"valve_type": ""}, ["query", "valve_type"]),
    ({"valve_type": "   "}, ["query", "valve_type"]),
    ({"valve_type": "x" * 65}, ["query", "valve_type"]),
    ({"valve_type": "ba\x00ll"}, ["query", "valve_type"]),
    ({"description": "x" * 2001}, ["query", "description"]),
    ({"description": "a\x00b"}, ["query", "description"]),
    ({"name": "x\x00y"}, ["query", "name"]),
    ({"name": "   "}, ["query", "name"]),
])
def test_csv_import_query_text_is_validated_like_the_json_create(client, params, loc):
    # audit 6: name=x%00y was stored with its NUL on SQLite
    before = _stored(client)
    r = _import(client, CSV, **{"name": "q", **params})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == loc
    if any("\x00" in v for v in params.values()):
        assert "NUL" in d["msg"]
    assert _stored(client) == before


def test_nul_in_the_raw_query_string_is_refused(client):
    r = client.post(f"{P}/import?name=x%00y", content=CSV.encode(),
                    headers={"content-type": "text/csv"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["query", "name"]


# ---- 7. messages show the difference -------------------------------------------------------

def test_end_angle_mismatch_message_shows_enough_digits(client):
    body = {"name": "ends", "opening": {"angle_deg": [0, 90], "torque_nm": [1, 1]},
            "closing": {"angle_deg": [0, 90.0000001], "torque_nm": [1, 1]}}
    r = client.post(P, json=body)
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "closing", "angle_deg"]
    assert d["msg"] == "both runs must end at the same angle (90 vs 90.0000001 deg)"
