"""Big stored sequences (issue 14, item 4): a job's sequence is expanded once, when it is
stored; lists carry its stored summary and never expand nor return the steps; a sequence
beyond the segment limit is refused, naming the step and field, before anything is
expanded (the preview of a thousand step series once took 2.7 s and 400 MB to refuse)."""

from __future__ import annotations

import tracemalloc
from typing import Any

import pytest
from sqlalchemy import select

from helpers.api_builders import demo_ids, job_body
from valverig.db import jobs as jobs_svc
from valverig.db.models import Job, Profile
from valverig.physics import sequence as seqmod
from valverig.physics.sequence import MAX_PRIMITIVES, MAX_SEGMENTS, expand, parse_sequence

J = "/api/v1/jobs"
HOLD: dict[str, Any] = {"type": "hold", "duration_s": 1.0}
# 20 positions x 20 step sizes x 2 directions: 4,840 segments a step series
WIDE_SERIES: dict[str, Any] = {
    "type": "step_series", "positions_deg": [float(p) for p in range(30, 50)],
    "step_sizes_pct": [0.5 * k for k in range(1, 21)], "directions": ["up", "down"]}


def _forbid_expansion(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any expansion (or size count) from here on fails the test."""
    def refuse(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("a sequence was expanded")

    for name in ("expand", "check_size", "_expand_into"):
        monkeypatch.setattr(seqmod, name, refuse)
    monkeypatch.setattr(jobs_svc, "expand", refuse)


def test_job_list_reads_the_stored_summary_and_never_expands(client, db, monkeypatch):
    ids = demo_ids(client)
    pid, did = ids["profile:paper-nominal"], ids["device"]
    # big as expanded (199,996 segments, the limit is 200,000) and big as written (20,000
    # steps, ~0.5 MB of JSON)
    endless = [{"type": "cycles", "count": 49_999, "dwell_s": 1.5, "steps": [
        HOLD, {"type": "ramp", "target_deg": 10.0, "speed_deg_s": 12.0},
        {"type": "ramp", "target_deg": 0.0, "speed_deg_s": 12.0}, HOLD]}]
    written = [{"type": "cycles", "count": 1, "steps": [HOLD] * 1000}] * 20
    made = {}
    for name, sequence in (("endless", endless), ("written", written)):
        r = client.post(J, json=job_body(pid, did, name=name, sequence=sequence))
        assert r.status_code == 201, r.text[:300]
        made[name] = r.json()["id"]
    with db.sessionmaker() as s:
        run_deg = s.get(Profile, pid).run_deg
    expected = {name: expand(parse_sequence(seq), run_deg)
                for name, seq in (("endless", endless), ("written", written))}
    assert expected["endless"].n == 199_996 and expected["written"].n == 20_000

    _forbid_expansion(monkeypatch)
    r = client.get(J, params={"limit": 500})
    assert r.status_code == 200, r.text[:300]
    # the steps as written are not in the list: a few kB, not the 0.5 MB of one job's steps
    assert len(r.content) < 50_000
    items = {it["id"]: it for it in r.json()["items"]}
    for name, job_id in made.items():
        item = items[job_id]
        assert "sequence" not in item
        assert item["sequence_summary"] == {
            "steps": 1 if name == "endless" else 20, "segments": expected[name].n,
            "duration_s": pytest.approx(expected[name].duration_s, rel=1e-12)}
        assert item["sequence_duration_s"] == item["sequence_summary"]["duration_s"]
    # one job: its steps as written, and the same stored summary, still without expanding
    one = client.get(f"{J}/{made['endless']}").json()
    assert one["sequence"][0]["count"] == 49_999
    assert one["sequence_summary"] == items[made["endless"]]["sequence_summary"]


def test_the_stored_summary_is_the_expansions_after_create_and_replace(client, db):
    ids = demo_ids(client)
    pid, did = ids["profile:paper-nominal"], ids["device"]
    first = [{"type": "stroke"}, {"type": "step", "target_deg": 45.0}]
    r = client.post(J, json=job_body(pid, did, sequence=first))
    assert r.status_code == 201, r.text
    job_id = r.json()["id"]
    second = [{"type": "cycles", "count": 3, "steps": [{"type": "ramp_loop", "from_deg": 40.0,
                                                        "to_deg": 50.0}]}]
    r = client.put(f"{J}/{job_id}", json=job_body(pid, did, sequence=second),
                   headers={"If-Match": '"1"'})
    assert r.status_code == 200, r.text
    with db.sessionmaker() as s:
        row = s.scalars(select(Job).where(Job.id == job_id)).one()
        stored = (row.sequence_steps, row.sequence_segments, row.sequence_duration_s)
    with db.sessionmaker() as s:
        exp = expand(parse_sequence(second), s.get(Profile, pid).run_deg)
    assert stored == (1, exp.n, exp.duration_s)
    assert r.json()["sequence_summary"] == {"steps": 1, "segments": exp.n,
                                            "duration_s": exp.duration_s}


@pytest.mark.parametrize(("sequence", "loc", "needle"), [
    ([WIDE_SERIES] * 1000, [41, "positions_deg"], f"more than {MAX_SEGMENTS} segments"),
    ([{"type": "cycles", "count": 100_000, "steps": [HOLD, HOLD, HOLD]}], [0, "count"],
     f"more than {MAX_SEGMENTS} segments"),
    ([HOLD, {"type": "cycles", "count": 2, "steps": [
        {"type": "cycles", "count": 100_000, "steps": [{"type": "ramp", "target_deg": 50.0}]
         * 10}]}], [1, "steps", 0, "count"],
     f"more than {MAX_PRIMITIVES} moves, ramps that go nowhere included"),
])
def test_a_sequence_beyond_the_limit_is_refused_before_it_is_expanded(
        client, monkeypatch, sequence, loc, needle):
    ids = demo_ids(client)
    body = {"profile_id": ids["profile:paper-nominal"], "sequence": sequence}

    def no_expansion(*_a: Any, **_k: Any) -> None:
        raise AssertionError("the sequence was expanded before its size was checked")

    monkeypatch.setattr(seqmod, "_expand_into", no_expansion)
    tracemalloc.start()
    try:
        r = client.post(f"{J}/sequence-preview", json=body)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert r.status_code == 422, r.text[:300]
    (d,) = r.json()["detail"]
    assert d["loc"] == ["body", "sequence", *loc]
    assert needle in d["msg"]
    # the request body and its models, not an expansion (which took 400 MB)
    assert peak < 50 * 2**20
    r = client.post(J, json=job_body(ids["profile:paper-nominal"], ids["device"],
                                     sequence=sequence))
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "sequence", *loc]
