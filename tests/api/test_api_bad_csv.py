"""A corpus of malformed profile CSV files (tests/data/bad_csv) posted to
POST /api/v1/profiles/import, as a text/csv body and as a multipart upload: each is refused
with a 4xx that names the problem (and, where there is one, its line and column), never a
5xx, and nothing is stored. The ``ok_*`` files are shapes the parser accepts by design (a
UTF-8 BOM, CRLF or CR-only line ends, quoted numbers, blank lines) and must give the right
numbers. Plus oversized bodies: more than VALVERIG_MAX_BODY_BYTES, more than 10,000 points."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

CORPUS = Path(__file__).resolve().parents[1] / "data" / "bad_csv"
IMPORT = "/api/v1/profiles/import"
HEADER = "angle_deg,opening_torque_nm,closing_torque_nm"

# file -> (status, words the first error message must contain, (line, column) of it or None)
EXPECTED: dict[str, tuple[int, str, tuple[int | None, str | None] | None]] = {
    "bom_semicolons.csv": (422, "uses ';' as separator", (1, None)),
    "decimal_commas.csv": (422, "decimal commas?", (2, None)),
    "decimal_commas_semicolons.csv": (422, "delimiter ';' (and decimal ','", (1, None)),
    "missing_header.csv": (422, "the header row is missing", (1, None)),
    "nan.csv": (422, "must be a finite number", (6, "opening_torque_nm")),
    "infinity.csv": (422, "must be a finite number", (8, "closing_torque_nm")),
    "inf_short.csv": (422, "must be a finite number", (5, "opening_torque_nm")),
    "negative_torque.csv": (422, "must be >= 0", (7, "opening_torque_nm")),
    "cr_only_negative.csv": (422, "must be >= 0", (7, "closing_torque_nm")),
    "duplicate_angles.csv": (422, "angles must increase strictly", (7, "angle_deg")),
    "decreasing_angles.csv": (422, "angles must increase strictly", (8, "angle_deg")),
    "reversed_run.csv": (422, "must start at 0 deg", (2, "angle_deg")),
    "not_starting_at_zero.csv": (422, "must start at 0 deg", (2, "angle_deg")),
    "run_too_short.csv": (422, "must end between 60 and 100 deg", (12, "angle_deg")),
    "run_too_long.csv": (422, "must end between 60 and 100 deg", (12, "angle_deg")),
    "one_row.csv": (422, "needs at least 2 points, got 1", None),
    "only_header.csv": (422, "needs at least 2 points, got 0", None),
    "empty.csv": (422, "the CSV is empty", None),
    "blank_lines_only.csv": (422, "the CSV is empty", None),
    "too_many_rows.csv": (413, "has 10001 points (rows with an opening_torque_nm value), "
                          "more than the limit of 10000 points per run", None),
    "non_utf8.csv": (422, "not UTF-8", None),
    "non_utf8_header_only.csv": (422, "not UTF-8", None),
    "very_long_line.csv": (422, "field larger than field limit", None),
    "very_long_header.csv": (422, "field larger than field limit", None),
    "extra_columns.csv": (422, "the header must be", (1, None)),
    "extra_cell_in_a_row.csv": (422, "expected 3 cells, got 4", (9, None)),
    # an empty torque cell is "no point of that run here"; both empty is an error
    "empty_cell.csv": (422, "both torque cells", (4, "opening_torque_nm")),
    "missing_cell.csv": (422, "expected 3 cells, got 2", (5, None)),
    "quoted_text_cells.csv": (422, "'abc' is not a number", (2, "opening_torque_nm")),
    "unterminated_quote.csv": (422, "expected 3 cells", (2, None)),
    "tab_separated.csv": (422, "the header must be", (1, None)),
    "wrong_header.csv": (422, "the header must be", (1, None)),
    "units_in_header.csv": (422, "the header must be", (1, None)),
    "html_page.csv": (422, "the header must be", (1, None)),
    "json_instead.csv": (422, "the header must be", (1, None)),
    "nul_bytes.csv": (422, "is not a number", (2, "opening_torque_nm")),
    "hex_and_words.csv": (422, "'0x0' is not a number", (2, "angle_deg")),
    "thousands_separators.csv": (422, "decimal comma?", (2, "opening_torque_nm")),
}
OK_FILES = ("ok_bom_commas.csv", "ok_crlf.csv", "ok_cr_only_line_ends.csv",
            "ok_quoted_cells.csv", "ok_blank_lines_and_spaces.csv")


def _stored(client) -> tuple[int, int]:
    """(profile versions, audit rows): what a refused import must leave unchanged."""
    profiles = client.get("/api/v1/profiles", params={"include_retired": True}).json()["total"]
    audit = client.get("/api/v1/audit", params={"limit": 1}).json()["total"]
    return profiles, audit


def test_the_corpus_is_complete():
    names = {p.name for p in CORPUS.glob("*.csv")}
    assert names == set(EXPECTED) | set(OK_FILES)


def _post(client, name: str, data: bytes, multipart: bool):
    if multipart:
        return client.post(IMPORT, params={"name": name},
                           files={"file": (name + ".csv", data, "text/csv")})
    return client.post(IMPORT, params={"name": name}, content=data,
                       headers={"content-type": "text/csv"})


@pytest.mark.parametrize("multipart", [False, True], ids=["text-csv", "multipart"])
def test_every_malformed_csv_is_refused_naming_the_problem(client, multipart):
    before = _stored(client)
    wrong = []
    for fname, (status, words, where) in sorted(EXPECTED.items()):
        r = _post(client, Path(fname).stem, (CORPUS / fname).read_bytes(), multipart)
        if r.status_code >= 500:
            wrong.append(f"{fname}: {r.status_code} {r.text[:200]}")
            continue
        detail = r.json().get("detail") if r.headers["content-type"].startswith(
            "application/json") else None
        if r.status_code != status or not detail:
            wrong.append(f"{fname}: {r.status_code} (expected {status}) {r.text[:200]}")
            continue
        first = detail[0]
        assert {"loc", "msg", "type"} <= set(first), (fname, first)
        if words not in first["msg"]:
            wrong.append(f"{fname}: {first['msg']!r} does not say {words!r}")
        if where is not None and (first.get("line"), first.get("column")) != where:
            wrong.append(f"{fname}: at {(first.get('line'), first.get('column'))}, "
                         f"expected {where}")
    assert not wrong, "\n".join(wrong)
    assert _stored(client) == before  # nothing stored, not even an audit row


@pytest.mark.parametrize("fname", OK_FILES)
def test_tolerated_shapes_are_read_exactly(client, fname):
    r = _post(client, fname.removesuffix(".csv"), (CORPUS / fname).read_bytes(), False)
    assert r.status_code == 201, r.text
    p = r.json()
    assert p["opening"]["angle_deg"] == [9.0 * i for i in range(11)]
    assert p["opening"]["torque_nm"] == [1200.0 - 5 * i for i in range(11)]
    assert p["closing"]["torque_nm"] == [1100.0 - 4 * i for i in range(11)]


def test_semicolons_and_decimal_commas_are_read_when_asked_for(client):
    r = client.post(IMPORT, params={"name": "semi", "delimiter": ";", "decimal": ","},
                    content=(CORPUS / "decimal_commas_semicolons.csv").read_bytes(),
                    headers={"content-type": "text/csv"})
    assert r.status_code == 201, r.text
    assert r.json()["opening"]["angle_deg"][1] == 9.0
    r = client.post(IMPORT, params={"name": "bom-semi", "delimiter": ";"},
                    content=(CORPUS / "bom_semicolons.csv").read_bytes(),
                    headers={"content-type": "text/csv"})
    assert r.status_code == 201, r.text


def test_exactly_10000_points_are_accepted(client):
    rows = [f"{90.0 * i / 9999:.6f},{100.0 + i % 7},{90.0}" for i in range(10_000)]
    r = client.post(IMPORT, params={"name": "ten-thousand"},
                    content=("\n".join([HEADER, *rows]) + "\n").encode(),
                    headers={"content-type": "text/csv"})
    assert r.status_code == 201, r.text
    assert r.json()["n_points_opening"] == 10_000


def test_a_csv_over_2_mib_is_413(client):
    before = _stored(client)
    row = "45.000000000000000000000000000000," + "1" * 40 + ",1.0\n"
    body = (HEADER + "\n" + row * (2 * 1024 * 1024 // len(row) + 10)).encode()
    r = client.post(IMPORT, params={"name": "big"}, content=body,
                    headers={"content-type": "text/csv"})
    assert r.status_code == 413 and "larger than 2048 KiB" in r.json()["detail"][0]["msg"]
    assert _stored(client) == before


def test_a_body_over_the_limit_is_413_before_it_is_read(client, app):
    limit = app.state.settings.max_body_bytes
    before = _stored(client)
    body = b'{"name": "huge", "description": "' + b"x" * limit + b'"}'
    r = client.post("/api/v1/profiles", content=body,
                    headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert r.json()["detail"][0]["msg"] == f"the request body is larger than {limit} bytes"
    r = client.post(IMPORT, params={"name": "huge"}, content=b"0" * (limit + 1),
                    headers={"content-type": "text/csv"})
    assert r.status_code == 413
    assert _stored(client) == before


def test_a_profile_with_10001_points_is_413_naming_the_field(client):
    before = _stored(client)
    n = 10_001
    angles = [90.0 * i / (n - 1) for i in range(n)]
    body = {"name": "too-many", "valve_type": "ball",
            "opening": {"angle_deg": angles, "torque_nm": [100.0] * n},
            "closing": {"angle_deg": angles, "torque_nm": [90.0] * n}}
    data = json.dumps(body).encode()
    assert len(data) < 4 * 1024 * 1024  # under the body limit: the point count refuses it
    r = client.post("/api/v1/profiles", content=data,
                    headers={"content-type": "application/json"})
    assert r.status_code == 413, r.text
    first = r.json()["detail"][0]
    assert first["loc"][-2:] == ["opening", "angle_deg"]
    assert "10001 points, more than the limit of 10000" in first["msg"]
    assert _stored(client) == before
