"""Operator prompts through the API (issue 17): the prompt step's validation, the run's
prompt while it waits, ``POST /runs/{id}/confirm`` (its states, role and audit)."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest
from sqlalchemy import update

from helpers.api_builders import demo_ids, job_body
from valverig.db.models import Run

J, RUNS = "/api/v1/jobs", "/api/v1/runs"
STROKE = {"type": "stroke"}


def _prompt(message: object = "Mount the adapter", **extra: object) -> dict:
    return {"type": "prompt", "message": message, **extra}


def _job(client, sequence: list[dict]):
    ids = demo_ids(client)
    return client.post(J, json=job_body(ids["profile:paper-nominal"], ids["device"],
                                        sequence=sequence))


def _waiting_run(client, db, *, step: int = 1, message: str = "Mount the adapter") -> int:
    r = _job(client, [STROKE, _prompt(message), STROKE])
    assert r.status_code == 201, r.text
    run_id = client.post(f"{J}/{r.json()['id']}/runs").json()["id"]
    with db.engine.begin() as conn:  # as the worker leaves it (valverig.worker.store)
        conn.execute(update(Run).where(Run.id == run_id).values(
            status="waiting_for_operator", started_at=datetime.now(UTC), prompt_step=step,
            prompt_message=message, prompt_since=datetime.now(UTC), prompt_timeout_s=600.0))
    return run_id


def test_a_job_with_a_prompt_is_stored_and_its_prompt_takes_no_time(client):
    seq = [STROKE, _prompt(" Mount the adapter  ", timeout_s=120), STROKE]
    r = _job(client, seq)
    assert r.status_code == 201, r.text
    job = r.json()
    assert job["sequence"][1] == {"type": "prompt", "message": "Mount the adapter",
                                  "timeout_s": 120.0}
    alone = _job(client, [STROKE, STROKE]).json()
    assert job["sequence_summary"]["duration_s"] == pytest.approx(
        alone["sequence_summary"]["duration_s"])
    assert job["sequence_summary"]["segments"] == alone["sequence_summary"]["segments"]
    default = _job(client, [_prompt(), STROKE]).json()
    assert default["sequence"][0]["timeout_s"] == 600.0


@pytest.mark.parametrize(("step", "loc", "needle"), [
    (_prompt(""), [1, "prompt", "message"], "at least 1 character"),
    (_prompt("   "), [1, "prompt", "message"], "the message is empty"),
    (_prompt("x" * 501), [1, "prompt", "message"], "at most 500 characters"),
    (_prompt("line one\nline two"), [1, "prompt", "message"], "control character U+000A"),
    (_prompt("bell\x07"), [1, "prompt", "message"], "control character U+0007"),
    (_prompt("zero\u200bwidth"), [1, "prompt", "message"], "control character U+200B"),
    (_prompt(42), [1, "prompt", "message"], "valid string"),
    (_prompt("ok", timeout_s=0.5), [1, "prompt", "timeout_s"], "greater than or equal to 1"),
    (_prompt("ok", timeout_s=86401), [1, "prompt", "timeout_s"], "less than or equal to 86400"),
    (_prompt("ok", colour="red"), [1, "prompt", "colour"], "Extra inputs"),
    ({"type": "cycles", "count": 2, "steps": [STROKE, _prompt()]}, [1, "cycles", "steps"],
     "a prompt cannot be repeated inside cycles"),
])
def test_a_bad_prompt_is_refused_naming_the_field_and_nothing_is_stored(client, step, loc,
                                                                         needle):
    before = client.get(J).json()["total"]
    r = _job(client, [STROKE, step, STROKE])
    assert r.status_code == 422, r.text
    (d,) = r.json()["detail"]
    assert d["loc"] == ["body", "sequence", *loc]
    assert needle in d["msg"]
    assert client.get(J).json()["total"] == before


def test_a_prompt_at_the_end_of_the_sequence_is_refused(client):
    before = client.get(J).json()["total"]
    r = _job(client, [STROKE, _prompt(), _prompt("and this")])
    assert r.status_code == 422, r.text
    (d,) = r.json()["detail"]
    assert d["loc"] == ["body", "sequence", 2]
    assert "nothing to wait for" in d["msg"]
    assert client.get(J).json()["total"] == before


def test_a_waiting_run_shows_its_prompt_and_confirming_it_runs_it_again(
        client, technician_client, db):
    run_id = _waiting_run(client, db)
    run = client.get(f"{RUNS}/{run_id}").json()
    assert run["status"] == "waiting_for_operator"
    assert run["prompt"]["message"] == "Mount the adapter" and run["prompt"]["step"] == 1
    assert run["prompt"]["timeout_s"] == 600.0 and run["prompt"]["since"].endswith("+00:00")
    listed = client.get(RUNS, params={"status": "waiting_for_operator"}).json()
    assert [r["id"] for r in listed["items"]] == [run_id]
    assert listed["items"][0]["prompt"]["step"] == 1
    r = technician_client.post(f"{RUNS}/{run_id}/confirm", json={"step": 1})
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "running" and r.json()["prompt"] is None
    with db.sessionmaker() as s:
        row = s.get(Run, run_id)
        assert row.prompt_message is None and row.prompt_since is None
    (entry,) = client.get("/api/v1/audit", params={"action": "confirm_run"}).json()["items"]
    assert entry["actor"] == "test-technician" and entry["target_type"] == "runs"
    assert entry["target_id"] == str(run_id)
    assert entry["details"]["step"] == 1 and entry["details"]["message"] == "Mount the adapter"
    # confirmed once: a second confirmation finds the run running
    r = technician_client.post(f"{RUNS}/{run_id}/confirm")
    assert r.status_code == 409
    (d,) = r.json()["detail"]
    assert d["loc"] == ["path", "run_id"] and d["type"] == "state"
    assert d["msg"] == (f"run {run_id} is running, not waiting for the operator; only a run "
                        "waiting at a prompt can be confirmed")


def test_confirming_a_run_that_does_not_wait_is_409_naming_its_status(client, db):
    job = client.get(J).json()["items"][0]
    run_id = client.post(f"{J}/{job['id']}/runs").json()["id"]
    r = client.post(f"{RUNS}/{run_id}/confirm")
    assert r.status_code == 409
    assert r.json()["detail"][0]["msg"].startswith(f"run {run_id} is queued, not waiting")
    assert client.get(f"{RUNS}/{run_id}").json()["status"] == "queued"
    assert client.post(f"{RUNS}/999999/confirm").status_code == 404
    assert client.get("/api/v1/audit", params={"action": "confirm_run"}).json()["total"] == 0


def test_confirming_another_prompt_than_the_one_waited_at_is_409(client, db):
    run_id = _waiting_run(client, db, step=1)
    r = client.post(f"{RUNS}/{run_id}/confirm", json={"step": 3})
    assert r.status_code == 409
    (d,) = r.json()["detail"]
    assert d["loc"] == ["body", "step"]
    assert d["msg"] == f"run {run_id} waits at the prompt of step 1, not of step 3"
    assert client.get(f"{RUNS}/{run_id}").json()["status"] == "waiting_for_operator"
    r = client.post(f"{RUNS}/{run_id}/confirm", json={"step": -1})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "step"]


def test_a_viewer_cannot_confirm(client, viewer_client, db):
    run_id = _waiting_run(client, db)
    assert viewer_client.post(f"{RUNS}/{run_id}/confirm").status_code == 403
    assert client.get(f"{RUNS}/{run_id}").json()["status"] == "waiting_for_operator"


def test_a_waiting_run_can_be_cancelled(client, technician_client, db):
    run_id = _waiting_run(client, db)
    r = technician_client.post(f"{RUNS}/{run_id}/cancel")
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "waiting_for_operator" and r.json()["cancel_requested"]


def test_the_status_stream_carries_the_prompt(client, db):
    run_id = _waiting_run(client, db)
    from valverig.db import rundata

    with db.sessionmaker() as s:
        state = rundata.run_state(s, run_id).to_json()
    assert state["status"] == "waiting_for_operator"
    assert state["prompt"]["message"] == "Mount the adapter" and state["prompt"]["step"] == 1
    with db.engine.begin() as conn:
        conn.execute(update(Run).where(Run.id == run_id).values(
            status="running", prompt_message=None, prompt_step=None, prompt_since=None,
            prompt_timeout_s=None))
    with db.sessionmaker() as s:
        assert rundata.run_state(s, run_id).to_json()["prompt"] is None


def test_the_preview_lists_the_prompts_at_their_sequence_time(client):
    ids = demo_ids(client)
    r = client.post(f"{J}/sequence-preview", json={
        "profile_id": ids["profile:paper-nominal"],
        "sequence": [_prompt("first"), STROKE, _prompt("second", timeout_s=30), STROKE]})
    assert r.status_code == 200, r.text
    p = r.json()
    stroke_s = p["duration_s"] / 2
    assert p["prompts"] == [
        {"t_s": 0.0, "step": 0, "message": "first", "timeout_s": 600.0},
        {"t_s": pytest.approx(stroke_s), "step": 2, "message": "second", "timeout_s": 30.0}]
