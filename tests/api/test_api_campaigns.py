"""/campaigns: creating (validation, nothing half-stored), listing, reading, cancelling,
progress as SSE and the PDF report; run by an in-process compute worker."""

from __future__ import annotations

import io

import pytest
from pypdf import PdfReader
from sqlalchemy import func, select

from helpers.campaigns import CUSTOM_ROW, SHORT_SEQUENCE, run_workers, small_campaign
from valverig.db.models import Campaign, CampaignChunk

API = "/api/v1/campaigns"


def _counts(db) -> tuple[int, int]:
    with db.sessionmaker() as s:
        return (s.scalar(select(func.count()).select_from(Campaign)),
                s.scalar(select(func.count()).select_from(CampaignChunk)))


def test_create_campaign_stores_definition_and_chunks(client, db):
    r = client.post(API, json=small_campaign())
    assert r.status_code == 201, r.text
    c = r.json()
    assert r.headers["Location"] == f"{API}/{c['id']}"
    assert c["status"] == "queued"
    # 3 nominal + 2 rows x (2 extremes x 3 seeds + 2 samples), one strategy
    assert c["progress"] == {"units_done": 0, "units_total": 19, "fraction": 0.0,
                             "elapsed_s": None, "eta_s": None, "chunks_done": 0,
                             "chunks_total": 5}
    assert [row["key"] for row in c["definition"]["rows"]] == ["IV-compliance", "V-pump"]
    assert c["definition"]["sequence"][0]["type"] == "ramp"
    assert c["results"]["rows"][0]["pressure_limitation"]["verdict"] is None
    listed = client.get(API).json()
    assert listed["total"] == 1 and listed["items"][0]["id"] == c["id"]
    assert client.get(API, params={"status": "finished"}).json()["total"] == 0


def test_default_campaign_has_the_papers_eight_rows(client):
    r = client.post(API, json={"samples_per_row": 1})
    assert r.status_code == 201, r.text
    c = r.json()
    rows = c["results"]["rows"]
    assert [x["table"] for x in rows] == ["IV"] * 4 + ["V"] * 4
    assert rows[3]["paper"] == {"flow_control": "very_sensitive", "pressure_limitation": "robust"}
    assert c["strategies"] == ["flow_control", "pressure_limitation"]
    assert c["progress"]["units_total"] == 2 * (3 + 8 * (6 + 1))
    assert c["definition"]["profile"]["name"] == "paper-nominal"
    assert c["name"] == "robustness of paper-nominal"


@pytest.mark.parametrize(("patch", "loc", "needle"), [
    ({"samples_per_row": -1}, ["body", "samples_per_row"], "greater than or equal"),
    ({"samples_per_row": 10_001}, ["body", "samples_per_row"], "less than or equal"),
    ({"strategies": []}, ["body", "strategies"], "at least 1"),
    ({"strategies": ["flow_control", "flow_control"]}, ["body", "strategies"], "at most once"),
    ({"strategies": ["strategy_c"]}, ["body", "strategies", 0], "pressure_limitation"),
    ({"perturbations": ["IV-nonsense"]}, ["body", "perturbations", 0], "unknown default row"),
    ({"perturbations": [{**CUSTOM_ROW, "parameter": "rig.no_such_field"}]},
     ["body", "perturbations", 0], "not a numeric field"),
    ({"perturbations": [{**CUSTOM_ROW, "low": 2.0, "high": 1.0}]},
     ["body", "perturbations", 0], "must not be below"),
    ({"perturbations": [{**CUSTOM_ROW, "distribution": "log_uniform", "low": 0.0}]},
     ["body", "perturbations", 0], "low > 0"),
    ({"perturbations": [CUSTOM_ROW, CUSTOM_ROW]}, ["body", "perturbations", 1, "key"],
     "appears twice"),
    ({"perturbations": [{**CUSTOM_ROW, "extremes": [0.8, 1e30], "high": 1e30}]},
     ["body", "perturbations", 0], "the model refuses"),
    ({"perturbations": [{**CUSTOM_ROW, "parameter": "profile_scale", "extremes": [0.2, 50.0],
                         "low": 0.2, "high": 50.0}]},
     ["body", "perturbations", 0], "the model refuses"),
    ({"seed": 2**31}, ["body", "seed"], "less than or equal"),
    ({"builtin_profile": "table1-huge"}, ["body", "builtin_profile"], "unknown built-in"),
    ({"builtin_profile": "table1-max"}, ["body", "rig_parameters", "pressure_limit_bar"],
     "cannot reach"),
    ({"profile_id": 99999}, ["body", "profile_id"], "does not exist"),
    ({"device_id": 99999}, ["body", "device_id"], "does not exist"),
    ({"job_id": 99999}, ["body", "job_id"], "does not exist"),
    ({"rig": "no-such-rig"}, ["body", "rig"], "unknown rig"),
    ({"rig_parameters": {"pressure_limit_bar": 5.0}},
     ["body", "rig_parameters", "pressure_limit_bar"], "greater than"),
    ({"sequence": [{"type": "ramp", "target_deg": 200.0}]}, ["body", "sequence", 0],
     "less than or equal"),
    ({"sequence": []}, ["body", "sequence"], "at least 1"),
    ({"chunk_size": 0}, ["body", "chunk_size"], "greater than or equal"),
    ({"colour": "red"}, ["body", "colour"], "Extra inputs"),
    ({"samples_per_row": 1.5}, ["body", "samples_per_row"], "integer"),
    # the default actuator scaled 500-fold leaves its parameters' ranges: 422, not a 500
    ({"rig_parameters": {"nominal_torque_nm": 10}},
     ["body", "rig_parameters", "nominal_torque_nm"], "cannot be sized"),
    # JSON types, as every body: `true` is no number, 4096.0 no count
    ({"rig_parameters": {"accumulator_kappa": True}},
     ["body", "rig_parameters", "accumulator_kappa"], "number"),
    ({"rig_parameters": {"encoder_counts": 4096.0}},
     ["body", "rig_parameters", "encoder_counts"], "integer"),
])
def test_create_campaign_rejects_bad_input_naming_the_field(client, db, patch, loc, needle):
    before = _counts(db)
    r = client.post(API, json=small_campaign(**patch))
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    hits = [d for d in detail if d["loc"][:len(loc)] == loc]
    assert hits, detail
    assert any(needle in d["msg"] for d in hits), detail
    assert _counts(db) == before  # nothing half-stored


def test_a_malformed_custom_row_reports_its_own_fields_only(client, db):
    """A row is a default row's key (a string) or a custom row (an object): the error of a
    bad custom row names its fields, not both alternatives of the union."""
    before = _counts(db)
    bad = {k: v for k, v in CUSTOM_ROW.items() if k not in ("low", "high")}
    r = client.post(API, json=small_campaign(perturbations=[bad]))
    assert r.status_code == 422, r.text
    locs = [d["loc"] for d in r.json()["detail"]]
    assert sorted(locs) == [["body", "perturbations", 0, "custom", "high"],
                            ["body", "perturbations", 0, "custom", "low"]]
    r = client.post(API, json=small_campaign(perturbations=[7]))
    assert r.status_code == 422
    assert [d["loc"] for d in r.json()["detail"]] == [["body", "perturbations", 0, "default"]]
    assert "valid string" in r.json()["detail"][0]["msg"]
    assert _counts(db) == before


def test_campaign_roles_and_missing(client, viewer_client, technician_client, anon_client):
    assert anon_client.get(API).status_code == 401
    assert viewer_client.get(API).status_code == 200
    assert viewer_client.post(API, json=small_campaign()).status_code == 403
    r = technician_client.post(API, json=small_campaign())
    assert r.status_code == 201, r.text
    cid = r.json()["id"]
    assert viewer_client.post(f"{API}/{cid}/cancel").status_code == 403
    assert client.get(f"{API}/999999").status_code == 404
    assert client.post(f"{API}/999999/cancel").status_code == 404
    assert client.get(f"{API}/0").status_code == 422


def test_cancel_campaign(client, db):
    cid = client.post(API, json=small_campaign()).json()["id"]
    r = client.post(f"{API}/{cid}/cancel")
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "cancelled"
    assert client.post(f"{API}/{cid}/cancel").status_code == 409
    run_workers(db.url)  # nothing to claim
    c = client.get(f"{API}/{cid}").json()
    assert c["status"] == "cancelled" and c["progress"]["units_done"] == 0


def test_campaign_from_a_job_runs_to_the_end_with_progress_events_and_report(client, db):
    from helpers.api_builders import demo_ids

    ids = demo_ids(client)
    r = client.post(API, json={"job_id": ids["job"], "strategies": ["pressure_limitation"],
                               "perturbations": [CUSTOM_ROW], "samples_per_row": 3,
                               "sequence": SHORT_SEQUENCE, "chunk_size": 5})
    assert r.status_code == 201, r.text
    c = r.json()
    assert c["job_id"] == ids["job"] and c["device_id"] == ids["device"]
    run_workers(db.url)
    done = client.get(f"{API}/{c['id']}").json()
    assert done["status"] == "finished"
    assert done["progress"]["units_done"] == done["progress"]["units_total"] == 3 + 6 + 3
    assert done["progress"]["eta_s"] == 0.0
    row = done["results"]["rows"][0]["pressure_limitation"]
    assert row["samples"] == 3 and row["verdict"] in ("robust", "less_sensitive", "sensitive",
                                                      "very_sensitive")
    assert row["degradation_median_pct"] is not None
    assert row["box_degradation_pct"]["q1"] <= row["box_degradation_pct"]["q3"]
    nominal = done["results"]["nominal"]["pressure_limitation"]
    assert nominal["torque_rms_error_pct"] > 0
    tr = done["nominal_traces"]["pressure_limitation"]
    assert len(tr["time_s"]) == len(tr["torque_nm"]) > 10
    # SSE: the final progress, then the stream ends
    with client.stream("GET", f"{API}/{c['id']}/events") as s:
        body = "".join(s.iter_text())
    assert "event: progress" in body and '"status":"finished"' in body
    pdf = client.get(f"{API}/{c['id']}/report.pdf")
    assert pdf.status_code == 200 and pdf.headers["content-type"] == "application/pdf"
    text = "\n".join(p.extract_text() for p in PdfReader(io.BytesIO(pdf.content)).pages)
    assert "Table V" in text and "pump flow" in text and "Nominal traces" in text
    assert client.post(f"{API}/{c['id']}/cancel").status_code == 409
