"""Exports: the trace as MDF4 (asammdf), the one-page PDF report (stored once with its SHA-256,
the same bytes after), the artifacts list, the archive as CSV, and the frontend at /."""

from __future__ import annotations

import csv
import hashlib
import io

import pytest
from asammdf import MDF
from pypdf import PdfReader

from valverig.worker.process import Worker, WorkerOptions


@pytest.fixture()
def finished_run(client, db) -> int:
    r = client.post("/api/v1/jobs/1/runs", json={})
    assert r.status_code == 202, r.text
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep", max_runs=1))
    w.open()
    w.serve_forever()
    return r.json()["id"]


def test_mdf4_has_every_channel_with_its_unit_and_the_run_in_its_header(client, finished_run):
    r = client.get(f"/api/v1/runs/{finished_run}/trace.mf4")
    assert r.status_code == 200
    mdf = MDF(io.BytesIO(r.content))
    trace = client.get(f"/api/v1/runs/{finished_run}/trace", params={"max_points": 20000}).json()
    for name, unit in trace["units"].items():
        if name == "time_s":
            continue
        sig = mdf.get(name)
        assert sig.unit == unit
        assert len(sig.samples) == trace["samples"]
    assert "DEMO-SY-5000" in mdf.header.subject and mdf.header.author == "test-admin"
    assert f"valverig run {finished_run}" in mdf.header.description


def test_the_report_is_one_page_made_once_and_verifiable(client, finished_run, viewer_client):
    r = viewer_client.get(f"/api/v1/runs/{finished_run}/report.pdf")
    assert r.status_code == 200 and r.headers["content-type"] == "application/pdf"
    pdf = PdfReader(io.BytesIO(r.content))
    assert len(pdf.pages) == 1
    text = pdf.pages[0].extract_text()
    for expected in ("DEMO-SY-5000", "paper-nominal v1", "sim-1", "Verdict: PASS",
                     "torque RMS error", "valverig 0.1.0", "test-admin"):
        assert expected in text, expected
    digest = hashlib.sha256(r.content).hexdigest()
    assert r.headers["x-content-sha256"] == digest
    again = client.get(f"/api/v1/runs/{finished_run}/report.pdf")
    assert again.content == r.content
    arts = {a["kind"]: a for a in client.get(f"/api/v1/runs/{finished_run}/artifacts").json()}
    assert arts["report.pdf"]["sha256"] == digest
    assert arts["report.pdf"]["size_bytes"] == len(r.content)


def test_no_report_before_the_run_ends(client):
    r = client.post("/api/v1/jobs/1/runs", json={})
    rid = r.json()["id"]
    r = client.get(f"/api/v1/runs/{rid}/report.pdf")
    assert r.status_code == 409 and r.json()["detail"][0]["type"] == "run_not_ended"
    assert client.get(f"/api/v1/runs/{rid}/trace.mf4").status_code == 404
    assert client.get("/api/v1/runs/987654/report.pdf").status_code == 404


def test_the_archive_as_csv_follows_the_filters(client, finished_run):
    client.post("/api/v1/jobs/1/runs", json={})  # a queued one
    rows = list(csv.DictReader(io.StringIO(client.get("/api/v1/runs.csv").text)))
    assert len(rows) == 2
    rows = list(csv.DictReader(io.StringIO(
        client.get("/api/v1/runs.csv", params={"verdict": "pass"}).text)))
    assert [int(r["id"]) for r in rows] == [finished_run]
    assert rows[0]["device_serial"] == "DEMO-SY-5000" and rows[0]["profile"] == "paper-nominal"
    bad = client.get("/api/v1/runs.csv", params={"verdict": "great"})
    assert bad.status_code == 422


def test_the_frontend_is_served_with_deep_links_and_api_404s_stay_json(anon_client):
    r = anon_client.get("/runs/12")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "script-src 'self'" in r.headers["content-security-policy"]
    assert '<script type="module" src="/js/main.js">' in r.text
    assert anon_client.get("/js/main.js").status_code == 200
    r = anon_client.get("/api/v1/no-such-thing")
    assert r.status_code == 404 and r.json()["detail"][0]["type"] == "not_found"
    assert anon_client.get("/js/no-such-file.js").status_code == 404
