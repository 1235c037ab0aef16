"""Campaign chunks made as the compute workers claim them (issue 14, item 5): a campaign is
stored as one row; concurrent claims make each chunk of its plan exactly once; a chunk given
back is taken before a new one is made; a cancelled campaign makes none; the campaign
finishes when the last unit is stored, on SQLite and PostgreSQL."""

from __future__ import annotations

import threading

from sqlalchemy import select

from valverig.api.schemas.campaigns import CampaignCreate
from valverig.db import campaigns as svc
from valverig.db.models import Campaign, CampaignChunk
from valverig.db.session import transaction
from valverig.services import campaign_setup
from valverig.worker.campaign_store import CampaignStore, ClaimedChunk

BODY = {"name": "chunks", "strategies": ["pressure_limitation"],
        "perturbations": ["IV-compliance"], "samples_per_row": 2, "seed": 3,
        "sequence": [{"type": "ramp", "target_deg": 15.0}], "chunk_size": 2}


def _create(db, **extra) -> int:
    b = CampaignCreate.model_validate({**BODY, **extra})
    with transaction(db.sessionmaker) as s:
        return campaign_setup.create(
            s, name=b.name or "", profile_id=None, builtin=None, device_id=None, job_id=None,
            strategies=list(b.strategies), perturbations=b.perturbations,
            samples_per_row=b.samples_per_row, seed=b.seed,
            sequence=[x.model_dump() for x in b.sequence or []], rig_name=None,
            rig_parameters=None, chunk_size=b.chunk_size, control_rate_hz=500.0,
            created_by="test").id


def _fake(c: ClaimedChunk) -> list[list]:
    return [[i, 1.0, 2.0, True] for i in range(c.start, c.stop)]


def test_concurrent_claims_make_each_chunk_of_the_plan_once(db):
    cid = _create(db)
    with db.sessionmaker() as s:
        total = s.get(Campaign, cid).total_units  # 3 nominal + 6 extremes + 2 samples
    assert total == 11
    stores = [CampaignStore(db.engine, worker_id=f"w{i}") for i in range(4)]
    got: list[ClaimedChunk] = []
    lock = threading.Lock()
    start = threading.Barrier(len(stores))

    def claim_all(store: CampaignStore) -> None:
        start.wait()
        while (c := store.claim()) is not None:
            with lock:
                got.append(c)

    threads = [threading.Thread(target=claim_all, args=(st,)) for st in stores]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert sorted((c.seq, c.start, c.stop) for c in got) == [
        (k, 2 * k, min(2 * k + 2, total)) for k in range(6)]
    assert all(c.attempt == 1 for c in got)
    assert [c.needs_traces for c in sorted(got, key=lambda c: c.seq)] == [True] + [False] * 5
    by_id = {c.chunk_id: c for c in got}
    with db.sessionmaker() as s:
        assert s.get(Campaign, cid).status == "running"
        rows = s.execute(select(CampaignChunk.id, CampaignChunk.lease_owner)
                         .where(CampaignChunk.campaign_id == cid)).all()
    assert {r.id for r in rows} == set(by_id)
    store_of = {st.worker_id: st for st in stores}
    for r in rows:
        assert store_of[r.lease_owner].complete(by_id[r.id], _fake(by_id[r.id]), wall_s=0.1)
    with db.sessionmaker() as s:
        row = s.get(Campaign, cid)
        assert (row.status, row.units_done) == ("finished", total)
        assert svc.progress(s, row).chunks_done == svc.progress(s, row).chunks_total == 6


def test_a_chunk_given_back_is_taken_before_a_new_one_is_made(db):
    _create(db)
    a, b = CampaignStore(db.engine, worker_id="a"), CampaignStore(db.engine, worker_id="b")
    first, second = a.claim(), a.claim()
    assert (first.seq, second.seq) == (0, 1)
    a.release([first.chunk_id])
    again = b.claim()
    assert (again.chunk_id, again.seq, again.attempt) == (first.chunk_id, 0, 2)
    assert b.claim().seq == 2  # then the plan goes on


def test_a_cancelled_campaign_makes_no_more_chunks(db):
    cid = _create(db)
    store = CampaignStore(db.engine, worker_id="a")
    c = store.claim()
    with transaction(db.sessionmaker) as s:
        svc.cancel(s, cid)
    assert store.claim() is None
    assert store.complete(c, _fake(c), wall_s=0.1) is False
    with db.sessionmaker() as s:
        assert list(s.scalars(select(CampaignChunk.status)
                              .where(CampaignChunk.campaign_id == cid))) == ["cancelled"]


def test_a_campaign_made_through_the_api_is_one_row_and_one_audit_record(client, db):
    r = client.post("/api/v1/campaigns", json={**BODY, "name": None})
    assert r.status_code == 201, r.text[:300]
    c = r.json()
    assert c["name"] == "robustness of paper-nominal"
    assert c["progress"]["chunks_total"] == 6 and c["progress"]["chunks_done"] == 0
    audit = client.get("/api/v1/audit", params={"action": "create_campaign"}).json()["items"]
    assert [(a["target_type"], str(a["target_id"])) for a in audit] == [("campaigns",
                                                                          str(c["id"]))]
    bad = client.post("/api/v1/campaigns", json={**BODY, "builtin_profile": "table1-huge"})
    assert bad.status_code == 422
    with db.sessionmaker() as s:
        assert len(list(s.scalars(select(Campaign.id)))) == 1
        assert list(s.scalars(select(CampaignChunk.id))) == []
    assert len(client.get("/api/v1/audit", params={"action": "create_campaign"}).json()[
        "items"]) == 1
