"""Compute workers (``valverig worker --campaigns``): same seed, same numbers on 1 and 2
workers and on a Dask cluster of 2 processes; a worker killed (SIGKILL) mid-campaign loses
only its chunk, which another worker redoes, and no unit is counted twice; rig workers and
compute workers never take each other's work."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from sqlalchemy import select

from helpers.campaigns import CUSTOM_ROW, run_workers, small_campaign
from valverig.db import campaigns as svc
from valverig.db.models import Campaign, CampaignChunk
from valverig.db.session import transaction
from valverig.services import campaign_setup


def _create(db, **body) -> int:
    from valverig.api.schemas.campaigns import CampaignCreate

    b = CampaignCreate.model_validate(small_campaign(**body))
    with transaction(db.sessionmaker) as s:
        row = campaign_setup.create(
            s, name=b.name or "t", profile_id=b.profile_id, builtin=b.builtin_profile,
            device_id=b.device_id, job_id=b.job_id, strategies=list(b.strategies),
            perturbations=b.perturbations, samples_per_row=b.samples_per_row, seed=b.seed,
            sequence=[x.model_dump() for x in b.sequence] if b.sequence else None,
            rig_name=None, rig_parameters=None, chunk_size=b.chunk_size,
            control_rate_hz=500.0, created_by="test")
        return row.id


def _outcome(db, cid: int) -> tuple[str, dict, dict]:
    with db.sessionmaker() as s:
        row = svc.get(s, cid, full=True)
        return row.status, svc.unit_results(s, cid), svc.results(s, row)


BODY = {"strategies": ["flow_control", "pressure_limitation"], "samples_per_row": 3,
        "perturbations": ["IV-positioner-gains", CUSTOM_ROW], "seed": 21, "chunk_size": 3}


@pytest.fixture(scope="module")
def dask_cluster():
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None)
    try:
        yield cluster
    finally:
        cluster.close()


def test_same_seed_same_numbers_on_one_and_two_workers_and_on_dask(db, dask_cluster):
    from valverig.worker.executors import DaskExecutor

    one = _create(db, **BODY)
    run_workers(db.url, n=1)
    two = _create(db, **BODY)
    run_workers(db.url, n=2)
    on_dask = _create(db, **BODY)
    run_workers(db.url, n=1,
                executor_factory=lambda: DaskExecutor(dask_cluster.scheduler_address))
    outcomes = [_outcome(db, c) for c in (one, two, on_dask)]
    for status, units, _ in outcomes:
        assert status == "finished"
        assert sorted(units) == list(range(3 * 2 + 2 * 2 * (6 + 3)))
    ref_units, ref_summary = outcomes[0][1], outcomes[0][2]
    for _, units, summary in outcomes[1:]:
        assert units == ref_units  # every unit, bit for bit
        assert summary["rows"] == ref_summary["rows"]
        assert summary["nominal"] == ref_summary["nominal"]
    with db.sessionmaker() as s:
        by = set(s.scalars(select(CampaignChunk.done_by).where(
            CampaignChunk.campaign_id == two)))
    assert len(by) == 2  # both workers did chunks


def test_worker_killed_mid_campaign_loses_only_its_chunk(db, tmp_path):
    # chunks of ~1 s (8 runs of a 60-deg ramp), a 2-s lease
    cid = _create(db, strategies=["pressure_limitation"], perturbations=["V-friction"],
                  samples_per_row=10, chunk_size=8,
                  sequence=[{"type": "ramp", "target_deg": 60.0}])
    with db.sessionmaker() as s:
        total = s.get(Campaign, cid).total_units
    env = {**os.environ, "VALVERIG_DATABASE_URL": db.url}
    env.pop("VALVERIG_DASK_SCHEDULER", None)
    cmd = [sys.executable, "-m", "valverig.cli", "worker", "--campaigns", "--lease-s", "2",
           "--threads", "1"]
    log1 = (tmp_path / "w1.log").open("wb")
    w1 = subprocess.Popen(cmd, env=env, stdout=log1, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120
        victim = None
        while time.monotonic() < deadline:
            with db.sessionmaker() as s:
                chunks = s.execute(select(CampaignChunk.id, CampaignChunk.status,
                                          CampaignChunk.lease_owner)
                                   .where(CampaignChunk.campaign_id == cid)).all()
            done = [c for c in chunks if c.status == "done"]
            running = [c for c in chunks if c.status == "running"]
            if done and running:
                victim = running[0].id
                break
            time.sleep(0.05)
        assert victim is not None, (tmp_path / "w1.log").read_text()
        os.kill(w1.pid, signal.SIGKILL)
        w1.wait(10)
    finally:
        if w1.poll() is None:
            w1.kill()
    with db.sessionmaker() as s:
        row = s.get(Campaign, cid)
        assert row.status == "running" and 0 < row.units_done < total
        assert s.get(CampaignChunk, victim).status == "running"  # its lease still runs
    log2 = (tmp_path / "w2.log").open("wb")
    w2 = subprocess.Popen(cmd, env=env, stdout=log2, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            with db.sessionmaker() as s:
                if s.get(Campaign, cid).status != "running":
                    break
            time.sleep(0.2)
    finally:
        w2.send_signal(signal.SIGTERM)
        w2.wait(20)
    status, units, summary = _outcome(db, cid)
    assert status == "finished", (tmp_path / "w2.log").read_text()
    assert sorted(units) == list(range(total))  # all samples ...
    with db.sessionmaker() as s:
        row = s.get(Campaign, cid)
        assert row.units_done == total  # ... none counted twice
        chunk = s.get(CampaignChunk, victim)
        assert chunk.status == "done" and chunk.attempts == 2
        assert chunk.done_by is not None and f":{w1.pid}:" not in chunk.done_by
        stored = sum(len(r) for r in s.scalars(
            select(CampaignChunk.results).where(CampaignChunk.campaign_id == cid)))
    assert stored == total
    assert summary["rows"][0]["pressure_limitation"]["samples"] == 10
    # the killed worker's chunk gives the numbers an uninterrupted run gives
    again = _create(db, strategies=["pressure_limitation"], perturbations=["V-friction"],
                    samples_per_row=10, chunk_size=8,
                    sequence=[{"type": "ramp", "target_deg": 60.0}])
    run_workers(db.url, n=1, threads=2)
    assert _outcome(db, again)[1] == units


def test_compute_and_rig_workers_never_take_each_others_work(db):
    from valverig.db.models import Job
    from valverig.services import run_queue as runs_svc
    from valverig.worker.campaign_store import CampaignStore
    from valverig.worker.store import RunStore

    cid = _create(db)
    with transaction(db.sessionmaker) as s:
        job = s.scalars(select(Job).order_by(Job.id)).first()
        queued = runs_svc.queue(s, job_id=job.id, rig_name=None, control_rate_hz=500.0)
        run_id, rig = queued.id, queued.rig.name
    # a rig worker: its run, never a chunk
    rs = RunStore(db.engine, worker_id="rig-worker")
    rs.register_rig(rig)
    claimed = rs.claim_next(rig)
    assert claimed is not None and claimed.run_id == run_id
    # a compute worker: chunks only; the run stays with the rig worker
    cs = CampaignStore(db.engine, worker_id="compute-worker")
    chunk = cs.claim()
    assert chunk is not None and chunk.campaign_id == cid
    with db.sessionmaker() as s:
        assert s.get(CampaignChunk, chunk.chunk_id).lease_owner == "compute-worker"
    assert rs.claim_next(rig) is None  # nothing else for the rig
    rs.finish(claimed.run_id, status="cancelled", metrics=None, criteria_results=[],
              verdict=None, abort_reason=None, loop_stats=None)
    rs.release_rig(rig)


def test_results_of_a_chunk_whose_lease_was_taken_over_are_refused(db):
    from valverig.worker.campaign_store import CampaignStore

    cid = _create(db)
    a = CampaignStore(db.engine, worker_id="a", lease_s=0.2)
    b = CampaignStore(db.engine, worker_id="b", lease_s=30)
    ca = a.claim()
    assert ca is not None
    time.sleep(0.5)  # a's lease expires; b takes the chunk over (the first claimable one)
    cb = b.claim()
    assert cb is not None and cb.chunk_id == ca.chunk_id and cb.attempt == 2
    fake = [[i, 1.0, 2.0, True] for i in range(ca.start, ca.stop)]
    assert a.complete(ca, fake, wall_s=0.1) is False
    assert b.complete(cb, fake, wall_s=0.1) is True
    assert b.complete(cb, fake, wall_s=0.1) is False  # never twice
    with db.sessionmaker() as s:
        assert s.get(Campaign, cid).units_done == ca.stop - ca.start


def test_campaign_worker_cli_refuses_rig_options_and_an_unmigrated_database(tmp_path):
    from typer.testing import CliRunner

    from valverig.cli import app

    runner = CliRunner()
    r = runner.invoke(app, ["worker", "--campaigns", "--rig", "sim-1"])
    assert r.exit_code == 2
    assert "bound to no rig" in " ".join(r.output.split())
    env = {"VALVERIG_DATABASE_URL": f"sqlite:///{tmp_path / 'empty.db'}"}
    r = runner.invoke(app, ["worker", "--campaigns"], env=env)
    assert r.exit_code == 2
    assert "valverig db upgrade" in " ".join(r.output.split())


def test_a_chunk_that_fails_in_the_model_fails_the_campaign(db, monkeypatch):
    from valverig.worker import campaigns as wc

    def broken(definition, start, stop):
        raise FloatingPointError(f"diverged in units {start}-{stop - 1}")

    monkeypatch.setattr(wc, "run_chunk", broken)
    cid = _create(db)
    run_workers(db.url, n=1)
    with db.sessionmaker() as s:
        row = s.get(Campaign, cid)
        assert row.status == "failed" and row.finished_at is not None
        assert "FloatingPointError: diverged in units" in row.error
        assert row.units_done == 0
        statuses = set(s.scalars(select(CampaignChunk.status)
                                 .where(CampaignChunk.campaign_id == cid)))
    assert statuses == {"cancelled"}
