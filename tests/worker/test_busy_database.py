"""A busy database does not lose a healthy run (issue 14, item 5): creating a big campaign
keeps every write transaction short (it once held SQLite's write lock for 75 s, and a running
endurance run was reaped as "worker lost"); a renewal the database cannot answer keeps the
run, only one it answers with "not yours" loses it; and no reaper judges a lease that ran out
while the writes of its own process were kept waiting."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
import threading
import time
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, event, func, select, update
from sqlalchemy.engine import make_url
from sqlalchemy.exc import OperationalError

from valverig.db import leases, traces
from valverig.db.models import CampaignChunk, Job, Run
from valverig.db.session import make_engine, transaction
from valverig.services import run_queue as runs_svc
from valverig.worker import runner
from valverig.worker.process import Worker, WorkerOptions
from valverig.worker.reaper import WriteStalls, reap_expired, start_reaper
from valverig.worker.store import Renewal, RunStore

RIG = "sim-1"
LOCKED = OperationalError("BEGIN IMMEDIATE", {}, sqlite3.OperationalError("database is locked"))


def _sqlite_path(db) -> str:
    path = make_url(db.url).database
    assert path
    return path


def _run_status(db, run_id: int) -> tuple[str, str | None]:
    with db.sessionmaker() as s:
        run = s.get(Run, run_id)
        return run.status, run.abort_reason


_PROBE = """
import os, sqlite3, sys, time
conn = sqlite3.connect(sys.argv[1], timeout=60, isolation_level=None)
longest, samples = 0.0, 0
print("ready", flush=True)
while not os.path.exists(sys.argv[2]):
    start = time.monotonic()
    conn.execute("BEGIN IMMEDIATE")
    longest = max(longest, time.monotonic() - start)
    conn.execute("COMMIT")
    samples += 1
    time.sleep(0.02)
print(longest, samples, flush=True)
"""


class _LockProbe:
    """Takes and gives back SQLite's write lock every 20 ms, from a process of its own (no
    GIL shared with the test), keeping the longest wait: how long any writer (a lease
    renewal) had to wait for the lock meanwhile."""

    def __init__(self, path: str, stop_file: Path) -> None:
        self._stop_file = stop_file
        self._proc = subprocess.Popen([sys.executable, "-c", _PROBE, path, str(stop_file)],
                                      text=True, stdout=subprocess.PIPE)
        self.longest_s = 0.0
        self.samples = 0

    def __enter__(self) -> _LockProbe:
        assert self._proc.stdout is not None
        assert self._proc.stdout.readline().strip() == "ready"
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop_file.touch()
        out, _ = self._proc.communicate(timeout=90)
        longest, samples = out.split()
        self.longest_s, self.samples = float(longest), int(samples)


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_a_run_keeps_its_lease_while_a_big_campaign_is_created(client, db, tmp_path):
    lease_s = 3.0
    base = client.get("/api/v1/jobs/1").json()
    body = {k: base[k] for k in ("profile_id", "device_id", "strategy", "criteria")}
    r = client.post("/api/v1/jobs", json={**body, "name": "endurance", "sequence": [
        {"type": "hold", "duration_s": 30.0}]})
    assert r.status_code == 201, r.text
    r = client.post(f"/api/v1/jobs/{r.json()['id']}/runs", json={"rig": RIG})
    assert r.status_code == 202, r.text
    run_id = r.json()["id"]
    worker = Worker(WorkerOptions(rig=RIG, database_url=db.url, pacing="lockstep",
                                  lease_s=lease_s, max_runs=1))
    worker.open()
    thread = threading.Thread(target=worker.serve_forever, daemon=True)
    service = make_engine(db.url)  # the service's own reaper, as `valverig serve` runs it
    reaper = start_reaper(service, interval_s=0.5)
    try:
        thread.start()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            with db.sessionmaker() as s:
                if traces.last_seq(s, run_id=run_id) >= 0:
                    break
            time.sleep(0.05)
        assert _run_status(db, run_id) == ("running", None)
        # 60,102 units in chunks of one: stored up front, that held the write lock for far
        # longer than the lease (~7 s here; 75 s for 160,102 chunks on a loaded machine)
        with _LockProbe(_sqlite_path(db), tmp_path / "stop") as probe:
            r = client.post("/api/v1/campaigns", json={"name": "big", "samples_per_row": 3750,
                                                       "chunk_size": 1})
            during = _run_status(db, run_id)
        assert r.status_code == 201, r.text[:300]
        thread.join(300)
        assert not thread.is_alive(), "the worker did not finish its run"
    finally:
        worker.stop.set()
        thread.join(30)
        reaper.stop()
        service.dispose()
    assert during == ("running", None)  # the run was running while the campaign was made
    assert probe.samples > 0
    # every write transaction short: no writer waited for the lock for half a lease
    assert probe.longest_s < lease_s / 2
    assert _run_status(db, run_id) == ("finished", None)
    c = r.json()
    assert c["progress"]["units_total"] == c["progress"]["chunks_total"] == 60_102
    with db.sessionmaker() as s:  # made as the compute workers claim them, not up front
        assert s.scalar(select(func.count()).select_from(CampaignChunk)
                        .where(CampaignChunk.campaign_id == c["id"])) == 0


def _impatient_engine(url: str) -> Engine:
    """An engine whose connections give up on a locked SQLite database after 0.3 s (not
    10 s), so that a renewal fails with "database is locked" while the lock is held."""
    engine = make_engine(url)

    @event.listens_for(engine, "connect")
    def _short_busy_timeout(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.execute("PRAGMA busy_timeout=300")  # after the engine's own setting

    return engine


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_a_lease_that_ran_out_while_the_database_was_locked_is_renewed_not_reaped(db):
    with transaction(db.sessionmaker) as s:
        job = s.scalars(select(Job).order_by(Job.id)).first()
        run_id = runs_svc.queue(s, job_id=job.id, rig_name=RIG, control_rate_hz=500.0).id
    engine = _impatient_engine(db.url)  # the worker's
    store = RunStore(engine, worker_id="w1", lease_s=1.0)
    store.register_rig(RIG)
    assert store.claim_next(RIG).run_id == run_id
    service = _impatient_engine(db.url)
    reaper = start_reaper(service, interval_s=0.1)
    holder = sqlite3.connect(_sqlite_path(db), isolation_level=None)
    try:
        holder.execute("BEGIN IMMEDIATE")  # a long writer
        start = time.monotonic()
        refused = 0
        while time.monotonic() - start < 2.5:  # more than twice the lease
            with pytest.raises(OperationalError, match="database is locked"):
                store.renew(run_id)  # not answered: no Renewal(ok=False)
            refused += 1
        with db.sessionmaker() as s:  # readers are not blocked (WAL)
            run = s.get(Run, run_id)
            assert run.lease_expires_at < leases.read_db_now(s)  # the lease did run out
        holder.execute("COMMIT")
        # this worker's own reaper and the service's (passes every 0.1 s) saw their writes
        # refused or kept waiting: neither judges the lease now
        assert store.reap_expired() == []
        time.sleep(0.3)
        assert _run_status(db, run_id) == ("running", None)
        assert store.renew(run_id) == Renewal(ok=True, cancel_requested=False)
    finally:
        holder.close()
        reaper.stop()
        service.dispose()
        engine.dispose()
    assert refused >= 2 and reaper.passes > 3


def test_reaping_resumes_once_the_grace_after_a_stall_is_over(db):
    with transaction(db.sessionmaker) as s:
        job = s.scalars(select(Job).order_by(Job.id)).first()
        run_id = runs_svc.queue(s, job_id=job.id, rig_name=RIG, control_rate_hz=500.0).id
    store = RunStore(db.engine, worker_id="w1", lease_s=30.0)
    store.register_rig(RIG)
    store.claim_next(RIG)
    with transaction(db.sessionmaker) as s:  # the worker really went silent
        past = leases.read_db_now(s) - timedelta(seconds=1)
        s.execute(update(Run).where(Run.id == run_id).values(lease_expires_at=past))
    stalls = WriteStalls(grace_s=0.3)
    stalls.note()
    assert reap_expired(db.engine, stalls) == []
    time.sleep(0.4)
    assert reap_expired(db.engine, stalls) == [run_id]
    assert _run_status(db, run_id) == ("aborted", leases.WORKER_LOST)


class _Sink:
    """A run sink whose renewals fail, or are answered, as told."""

    def __init__(self, answer: Any) -> None:
        self.answer = answer
        self.calls = 0

    def renew(self, run_id: int) -> Renewal:
        self.calls += 1
        if isinstance(self.answer, BaseException):
            raise self.answer
        return self.answer


def _watch_until(sink: _Sink, done: Any, monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setattr(runner, "LEASE_RENEW_S", 0.05)
    watch = runner._Watch(sink, 1, None)
    t = threading.Thread(target=watch.run, daemon=True)
    t.start()
    deadline = time.monotonic() + 30
    while not done(watch) and time.monotonic() < deadline:
        time.sleep(0.02)
    watch.stop.set()
    t.join(5)
    return watch


def test_a_renewal_the_database_cannot_answer_does_not_lose_the_run(monkeypatch):
    sink = _Sink(LOCKED)
    watch = _watch_until(sink, lambda _w: sink.calls >= 5, monkeypatch)
    assert sink.calls >= 5  # it kept trying
    assert not watch.lost.is_set()


def test_a_renewal_answered_not_ours_loses_the_run(monkeypatch):
    sink = _Sink(Renewal(ok=False, cancel_requested=False))
    watch = _watch_until(sink, lambda w: w.lost.is_set(), monkeypatch)
    assert watch.lost.is_set()
