"""/profiles: versions, If-Match, CSV import/export, validation."""

from __future__ import annotations

import math

import pytest

from helpers.api_builders import demo_ids, profile_body
from valverig.physics.profiles import builtin_profile

P = "/api/v1/profiles"


def test_demo_profiles_are_seeded_with_six_points(client):
    body = client.get(P).json()
    names = {p["name"] for p in body["items"]}
    assert {"paper-nominal", "table1-min", "table1-nominal", "table1-max"} <= names
    nominal = next(p for p in body["items"] if p["name"] == "paper-nominal")
    assert nominal["run_deg"] == 90.0
    assert nominal["max_torque_nm"] == 5000.0
    assert nominal["six_points_nm"] == pytest.approx(builtin_profile("paper-nominal").six_points())
    assert list(nominal["six_points_nm"]) == ["BTO", "RTO", "ETO", "BTC", "RTC", "ETC"]
    assert "opening" not in nominal  # lists carry no curves


def test_create_and_read_back_profile_exactly(client):
    body = profile_body()
    r = client.post(P, json=body)
    assert r.status_code == 201, r.text
    created = r.json()
    assert created["version"] == 1 and created["latest"] is True
    assert r.headers["etag"] == '"1"'
    got = client.get(f"{P}/{created['id']}").json()
    assert got["opening"] == body["opening"]
    assert got["closing"] == body["closing"]
    assert got["created_at"].endswith("+00:00")


def test_post_existing_name_is_409(client):
    assert client.post(P, json=profile_body()).status_code == 201
    r = client.post(P, json=profile_body())
    assert r.status_code == 409
    assert r.json()["detail"][0]["loc"] == ["body", "name"]


def test_put_creates_next_version_and_if_match_guards(client):
    v1 = client.post(P, json=profile_body()).json()
    r = client.put(f"{P}/{v1['id']}", json=profile_body(scale=1.1), headers={"If-Match": '"1"'})
    assert r.status_code == 201, r.text
    v2 = r.json()
    assert (v2["name"], v2["version"]) == (v1["name"], 2) and v2["id"] != v1["id"]
    # an edit that started from version 1 would overwrite version 2's change
    stale = client.put(f"{P}/{v1['id']}", json=profile_body(scale=1.2), headers={"If-Match": '"1"'})
    assert stale.status_code == 409
    assert stale.json()["detail"][0]["loc"] == ["header", "If-Match"]
    # version 1 is unchanged and no longer the latest
    old = client.get(f"{P}/{v1['id']}").json()
    assert old["latest"] is False and old["opening"] == profile_body()["opening"]
    assert old["max_torque_nm"] == pytest.approx(4000.0)


def test_put_refuses_renaming(client):
    v1 = client.post(P, json=profile_body()).json()
    r = client.put(f"{P}/{v1['id']}", json=profile_body(name="other"))
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "name"]


def test_create_profile_rejects_decreasing_angles(client):
    body = profile_body()
    body["opening"]["angle_deg"][5] = body["opening"]["angle_deg"][3]
    r = client.post(P, json=body)
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "opening", "angle_deg", 5]
    assert "increase strictly" in d["msg"]


@pytest.mark.parametrize("mutate, loc", [
    (lambda b: b["opening"]["torque_nm"].__setitem__(2, -1.0), ["body", "opening", "torque_nm", 2]),
    (lambda b: b["closing"]["angle_deg"].__setitem__(0, 1.0), ["body", "closing", "angle_deg", 0]),
    (lambda b: b["closing"]["torque_nm"].pop(), ["body", "closing", "torque_nm"]),
    (lambda b: b.update(bogus=1), ["body", "bogus"]),
    (lambda b: b.pop("opening"), ["body", "opening"]),
])
def test_create_profile_rejects_bad_fields_with_their_path(client, mutate, loc):
    body = profile_body()
    mutate(body)
    r = client.post(P, json=body)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == loc


def test_run_outside_60_to_100_deg_is_refused(client):
    r = client.post(P, json=profile_body(run_deg=120.0))
    assert r.status_code == 422
    assert "between 60 and 100" in r.json()["detail"][0]["msg"]


def test_nan_and_infinity_in_json_are_refused(client):
    text = client.post(P, json=profile_body()).request.content.decode()
    for token in ("NaN", "Infinity", "-Infinity"):
        bad = text.replace("3000.0", token, 1).replace('"test-valve"', f'"t-{token}"')
        r = client.post(P, content=bad, headers={"content-type": "application/json"})
        assert r.status_code == 422, token
        assert r.json()["detail"][0]["type"] == "json_invalid"
        assert token.lstrip("-") in r.json()["detail"][0]["msg"]


def test_profile_of_more_than_10000_points_is_413(client):
    r = client.post(P, json=profile_body(n=10_001))
    assert r.status_code == 413
    assert r.json()["detail"][0]["loc"][:2] == ["body", "opening"]


def test_profile_of_10000_points_is_accepted(client):
    r = client.post(P, json=profile_body(n=10_000))
    assert r.status_code == 201
    assert r.json()["n_points_opening"] == 10_000


def test_unknown_profile_is_404(client):
    r = client.get(f"{P}/999999")
    assert r.status_code == 404
    assert r.json()["detail"][0]["loc"] == ["path", "profile_id"]


def test_retired_profile_is_hidden_unless_asked(client):
    pid = demo_ids(client)["profile:table1-min"]
    assert client.post(f"{P}/{pid}/retire").json()["retired"] is True
    assert pid not in [p["id"] for p in client.get(P).json()["items"]]
    assert pid in [p["id"] for p in client.get(P, params={"include_retired": True}).json()["items"]]
    assert client.post(f"{P}/{pid}/retire", json={"retired": False}).json()["retired"] is False


def test_latest_filter(client):
    v1 = client.post(P, json=profile_body()).json()
    client.put(f"{P}/{v1['id']}", json=profile_body(scale=2.0))
    items = client.get(P, params={"name": "test-valve", "latest": True}).json()["items"]
    assert [(i["version"], i["latest"]) for i in items] == [(2, True)]


# ---- CSV ------------------------------------------------------------------------------

CSV = "angle_deg,opening_torque_nm,closing_torque_nm\n" + "".join(
    f"{a},{4000 - 20 * a:.1f},{3000 - 10 * a:.1f}\n" for a in range(0, 91, 5))


def _import(client, text: str | bytes, **params):
    params.setdefault("name", "csv-valve")
    content = text.encode() if isinstance(text, str) else text
    return client.post(f"{P}/import", params=params, content=content,
                       headers={"content-type": "text/csv"})


def test_csv_import_text_body_and_export_roundtrip(client):
    r = _import(client, CSV)
    assert r.status_code == 201, r.text
    p = r.json()
    assert p["source"] == "csv" and p["run_deg"] == 90.0 and p["max_torque_nm"] == 4000.0
    exported = client.get(f"{P}/{p['id']}/csv")
    assert exported.headers["content-type"].startswith("text/csv")
    again = _import(client, exported.text, name="csv-valve-copy").json()
    assert again["opening"] == p["opening"] and again["closing"] == p["closing"]


def test_csv_import_multipart(client):
    r = client.post(f"{P}/import", params={"name": "mp"},
                    files={"file": ("v.csv", CSV.encode(), "text/csv")})
    assert r.status_code == 201, r.text
    r = client.post(f"{P}/import", params={"name": "mp2"},
                    files={"other": ("v.csv", CSV.encode(), "text/csv")})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "file"]


def test_csv_with_bom_and_blank_lines_is_accepted(client):
    text = "\ufeff" + CSV.replace("\n5,", "\n\n5,", 1) + "\n\n"
    assert _import(client, text).status_code == 201


def test_csv_semicolons_are_refused_with_a_hint_or_parsed_on_request(client):
    semi = CSV.replace(",", ";").replace(".", ",")
    r = _import(client, semi)
    assert r.status_code == 422
    assert "';' as separator" in r.json()["detail"][0]["msg"]
    assert r.json()["detail"][0]["line"] == 1
    ok = _import(client, semi, delimiter=";", decimal=",")
    assert ok.status_code == 201, ok.text
    assert ok.json()["max_torque_nm"] == 4000.0


def test_csv_decimal_commas_with_comma_separator_name_the_line(client):
    text = CSV.replace("3000.0", "3000,5", 1) if "3000.0" in CSV else CSV
    lines = CSV.splitlines()
    lines[3] = lines[3].replace(".", ",", 1)
    r = _import(client, "\n".join(lines) + "\n")
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert d["line"] == 4 and "decimal commas" in d["msg"]
    assert text  # the variant above keeps the fixture honest


def test_csv_missing_header_is_refused(client):
    r = _import(client, CSV.split("\n", 1)[1])
    assert r.status_code == 422
    assert "header row is missing" in r.json()["detail"][0]["msg"]


def test_csv_non_numeric_cell_names_line_and_column(client):
    lines = CSV.splitlines()
    lines[5] = "20,abc,2800"
    r = _import(client, "\n".join(lines))
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert (d["line"], d["column"]) == (6, "opening_torque_nm")
    assert d["loc"] == ["body", "csv", "line 6", "opening_torque_nm"]
    assert "'abc' is not a number" in d["msg"]


def test_csv_validation_errors_name_line_and_column(client):
    lines = CSV.splitlines()
    lines[4] = "15,-5,2800"
    d = _import(client, "\n".join(lines)).json()["detail"][0]
    assert (d["line"], d["column"]) == (5, "opening_torque_nm")


@pytest.mark.parametrize("body", ["", "   \n", "\xff\xfe garbage"])
def test_csv_empty_or_not_utf8_is_422(client, body):
    raw = body.encode("latin-1")
    r = _import(client, raw)
    assert r.status_code == 422


def test_csv_over_the_point_limit_is_413(client):
    rows = "".join(f"{i * 0.009:.4f},1,1\n" for i in range(10_002))
    r = _import(client, "angle_deg,opening_torque_nm,closing_torque_nm\n" + rows)
    assert r.status_code == 413


def test_oversized_body_is_413_from_the_middleware(client):
    big = b"angle_deg,opening_torque_nm,closing_torque_nm\n" + b"0,1,1\n" * 800_000
    r = _import(client, big)
    assert r.status_code == 413
    assert r.json()["detail"][0]["type"] == "too_large"


def test_csv_bad_delimiter_option(client):
    r = _import(client, CSV, delimiter="|")
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["query", "delimiter"]


def test_csv_import_new_version_option(client):
    assert _import(client, CSV).status_code == 201
    assert _import(client, CSV).status_code == 409
    r = _import(client, CSV, new_version=True)
    assert r.status_code == 201 and r.json()["version"] == 2


def test_exported_builtin_csv_matches_physics(client):
    pid = demo_ids(client)["profile:paper-nominal"]
    text = client.get(f"{P}/{pid}/csv").text
    assert text == builtin_profile("paper-nominal").to_csv()
    assert not any(math.isnan(float(x)) for x in text.splitlines()[1].split(","))
