"""The worker's run store: rig registration, atomic claims, leases on the database clock,
the reaper, results and artifacts; on SQLite and PostgreSQL (issue 5)."""

from __future__ import annotations

import threading
import time
from datetime import timedelta

import pytest
from sqlalchemy import func, select, update

from valverig.db import runs as runs_svc
from valverig.db.leases import WORKER_LOST, read_db_now
from valverig.db.models import Job, Rig, Run, RunArtifact
from valverig.db.session import transaction
from valverig.services import run_queue
from valverig.worker.reaper import reap_expired, start_reaper
from valverig.worker.store import (
    ClaimedRun,
    LeaseLostError,
    Renewal,
    RigBusyError,
    RunStore,
    UnknownRigError,
)

RIG = "sim-1"


def queue_runs(db, n: int, rig: str | None = None) -> list[int]:
    with transaction(db.sessionmaker) as s:
        job = s.scalars(select(Job)).first()
        return [run_queue.queue(s, job_id=job.id, rig_name=rig, control_rate_hz=500.0).id
                for _ in range(n)]


def run_row(db, run_id: int) -> Run:
    with db.sessionmaker() as s:
        return s.get(Run, run_id)


def rig_row(db, name: str = RIG) -> Rig:
    with db.sessionmaker() as s:
        return s.scalars(select(Rig).where(Rig.name == name)).one()


def finish_ok(store: RunStore, run_id: int) -> None:
    store.finish(run_id, status="finished", metrics={"x": 1.0}, criteria_results=[],
                 verdict=None, abort_reason=None, loop_stats=None)


def test_claim_takes_the_oldest_queued_run_with_a_lease_on_the_db_clock(db):
    first, second = queue_runs(db, 2)
    store = RunStore(db.engine, worker_id="w1", lease_s=10.0)
    store.register_rig(RIG)
    rig = rig_row(db)
    assert (rig.status, rig.worker_id) == ("idle", "w1")
    assert rig.last_heartbeat_at is not None and rig.lease_expires_at is not None

    claimed = store.claim_next(RIG)
    assert isinstance(claimed, ClaimedRun)
    assert claimed.run_id == first and claimed.rig == RIG and claimed.operator is None
    with db.sessionmaker() as s:
        stored = s.scalar(select(Run.snapshot).where(Run.id == first))
        db_now = read_db_now(s)
    assert claimed.snapshot == stored
    run = run_row(db, first)
    assert run.status == "running" and run.lease_owner == "w1"
    assert abs((run.started_at - db_now).total_seconds()) < 5
    assert run.lease_expires_at - run.started_at == pytest.approx(timedelta(seconds=10),
                                                                  abs=timedelta(seconds=0.5))
    rig = rig_row(db)
    assert (rig.status, rig.current_run_id) == ("running", first)
    # one run at a time per rig
    assert store.claim_next(RIG) is None
    finish_ok(store, first)
    rig = rig_row(db)
    assert (rig.status, rig.current_run_id) == ("idle", None)
    assert store.claim_next(RIG).run_id == second
    finish_ok(store, second)
    assert store.claim_next(RIG) is None


def test_concurrent_claims_take_every_run_exactly_once(db):
    ids = queue_runs(db, 12)
    RunStore(db.engine, worker_id="w1").register_rig(RIG)
    claimed: list[int] = []
    errors: list[BaseException] = []
    lock = threading.Lock()
    running = [0]
    most_running = [0]
    start = threading.Barrier(6)

    def claimer() -> None:
        store = RunStore(db.engine, worker_id="w1")
        try:
            start.wait()
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                c = store.claim_next(RIG)
                if c is None:
                    with lock:
                        if len(claimed) == len(ids):
                            return
                    time.sleep(0.001)
                    continue
                with lock:
                    claimed.append(c.run_id)
                    running[0] += 1
                    most_running[0] = max(most_running[0], running[0])
                with db.sessionmaker() as s:
                    assert s.scalar(select(func.count()).where(Run.status == "running")) == 1
                time.sleep(0.002)
                with lock:
                    running[0] -= 1
                finish_ok(store, c.run_id)
        except BaseException as err:
            errors.append(err)

    threads = [threading.Thread(target=claimer) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    assert sorted(claimed) == sorted(ids)  # each exactly once
    assert claimed == sorted(claimed)  # oldest first
    assert most_running[0] == 1
    with db.sessionmaker() as s:
        assert set(s.scalars(select(Run.status))) == {"finished"}


def test_claims_from_many_rigs_at_once_never_share_a_run(db):
    rigs = [f"rig-{i}" for i in range(4)]
    with transaction(db.sessionmaker) as s:
        from valverig.db import rigs as rigs_svc

        for name in rigs:
            rigs_svc.put(s, name)
    ids = {name: queue_runs(db, 3, rig=name) for name in rigs}
    got: dict[str, list[int]] = {name: [] for name in rigs}
    start = threading.Barrier(len(rigs))

    def worker(name: str) -> None:
        store = RunStore(db.engine, worker_id=f"w-{name}")
        store.register_rig(name)
        start.wait()
        while (c := store.claim_next(name)) is not None:
            got[name].append(c.run_id)
            finish_ok(store, c.run_id)

    threads = [threading.Thread(target=worker, args=(n,)) for n in rigs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert got == ids


def test_a_second_worker_on_a_live_rig_is_refused(db):
    w1 = RunStore(db.engine, worker_id="w1", lease_s=10.0)
    w2 = RunStore(db.engine, worker_id="w2", lease_s=10.0)
    w1.register_rig(RIG)
    w1.register_rig(RIG)  # the same worker again: fine
    with pytest.raises(RigBusyError, match="'sim-1' is served by worker 'w1'"):
        w2.register_rig(RIG)
    with pytest.raises(LeaseLostError, match="not registered to this worker"):
        w2.claim_next(RIG)
    with pytest.raises(LeaseLostError, match="now served by worker 'w1'"):
        w2.heartbeat(RIG)
    w1.release_rig(RIG)
    rig = rig_row(db)
    assert (rig.status, rig.worker_id, rig.lease_expires_at) == ("offline", None, None)
    w2.register_rig(RIG)
    assert rig_row(db).worker_id == "w2"


def test_an_expired_rig_lease_can_be_taken_over(db):
    w1 = RunStore(db.engine, worker_id="w1")
    w1.register_rig(RIG)
    with transaction(db.sessionmaker) as s:
        past = read_db_now(s) - timedelta(seconds=1)
        s.execute(update(Rig).where(Rig.name == RIG).values(lease_expires_at=past))
    RunStore(db.engine, worker_id="w2").register_rig(RIG)
    assert rig_row(db).worker_id == "w2"
    with pytest.raises(LeaseLostError):
        w1.heartbeat(RIG)


def test_unknown_rig_is_named(db):
    store = RunStore(db.engine, worker_id="w1")
    with pytest.raises(UnknownRigError, match=r"rig 'nope' is not registered \(registered: "
                                              r"sim-1\)"):
        store.register_rig("nope")
    with pytest.raises(UnknownRigError):
        store.claim_next("nope")


def test_heartbeat_renews_the_rig_lease(db):
    store = RunStore(db.engine, worker_id="w1", lease_s=5.0)
    store.register_rig(RIG)
    before = rig_row(db)
    time.sleep(0.05)
    store.heartbeat(RIG)
    after = rig_row(db)
    assert after.last_heartbeat_at > before.last_heartbeat_at
    assert after.lease_expires_at > before.lease_expires_at
    assert after.lease_expires_at - after.last_heartbeat_at == pytest.approx(
        timedelta(seconds=5), abs=timedelta(seconds=0.5))


def test_renewal_keeps_a_run_alive_and_expiry_reaps_it_as_worker_lost(db):
    (run_id,) = queue_runs(db, 1)
    store = RunStore(db.engine, worker_id="w1", lease_s=1.0)
    store.register_rig(RIG)
    store.claim_next(RIG)
    reaper = start_reaper(db.engine, interval_s=0.2)
    try:
        # renewed (and the rig heartbeat sent) more often than the lease: never reaped
        for _ in range(8):
            assert store.renew(run_id).ok
            store.heartbeat(RIG)
            time.sleep(0.2)
        assert run_row(db, run_id).status == "running"
        # the worker goes silent: aborted within lease + reaper period (+ slack)
        silent = time.monotonic()
        while run_row(db, run_id).status == "running" and time.monotonic() - silent < 10:
            time.sleep(0.05)
        took = time.monotonic() - silent
    finally:
        reaper.stop()
    run = run_row(db, run_id)
    assert (run.status, run.abort_reason) == ("aborted", WORKER_LOST)
    assert run.finished_at is not None
    assert took < 1.0 + 0.2 + 1.0
    rig = rig_row(db)
    assert rig.current_run_id is None and rig.status == "offline"
    assert store.renew(run_id).ok is False
    with pytest.raises(LeaseLostError, match="aborted: worker lost"):
        finish_ok(store, run_id)


def test_reap_frees_a_rig_whose_worker_is_alive_to_idle(db):
    (run_id,) = queue_runs(db, 1)
    store = RunStore(db.engine, worker_id="w1", lease_s=30.0)
    store.register_rig(RIG)
    store.claim_next(RIG)
    assert reap_expired(db.engine) == []
    with transaction(db.sessionmaker) as s:
        past = read_db_now(s) - timedelta(seconds=1)
        s.execute(update(Run).where(Run.id == run_id).values(lease_expires_at=past))
    assert store.reap_expired() == [run_id]
    assert reap_expired(db.engine) == []  # once
    rig = rig_row(db)
    assert (rig.status, rig.current_run_id, rig.worker_id) == ("idle", None, "w1")


def test_concurrent_reapers_abort_each_run_once(db):
    ids = queue_runs(db, 1)
    store = RunStore(db.engine, worker_id="w1", lease_s=30.0)
    store.register_rig(RIG)
    store.claim_next(RIG)
    with transaction(db.sessionmaker) as s:
        past = read_db_now(s) - timedelta(seconds=1)
        s.execute(update(Run).values(lease_expires_at=past))
    results: list[list[int]] = []
    start = threading.Barrier(4)

    def reap() -> None:
        start.wait()
        results.append(reap_expired(db.engine))

    threads = [threading.Thread(target=reap) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert sorted(i for r in results for i in r) == ids


def test_renew_reports_a_cancel_request_and_the_run_ends_cancelled(db):
    (run_id,) = queue_runs(db, 1)
    store = RunStore(db.engine, worker_id="w1")
    store.register_rig(RIG)
    store.claim_next(RIG)
    assert store.renew(run_id).cancel_requested is False
    with transaction(db.sessionmaker) as s:
        runs_svc.cancel(s, run_id)
    assert store.renew(run_id) == Renewal(ok=True, cancel_requested=True)
    store.finish(run_id, status="cancelled", metrics=None, criteria_results=[], verdict=None,
                 abort_reason="cancelled by the operator", loop_stats=None)
    run = run_row(db, run_id)
    assert (run.status, run.abort_reason) == ("cancelled", "cancelled by the operator")
    assert run.lease_expires_at is None and run.finished_at is not None


def test_finish_stores_results_and_refuses_another_worker(db):
    (run_id,) = queue_runs(db, 1)
    store = RunStore(db.engine, worker_id="w1")
    store.register_rig(RIG)
    store.claim_next(RIG)
    other = RunStore(db.engine, worker_id="w2")
    with pytest.raises(LeaseLostError, match="worker 'w2' no longer holds it"):
        finish_ok(other, run_id)
    with pytest.raises(ValueError, match="status must be one of"):
        store.finish(run_id, status="running", metrics=None, criteria_results=[], verdict=None,
                     abort_reason=None, loop_stats=None)
    results = [{"name": "torque_rms_error_pct", "limit": {"max": 5}, "value": 2.0,
                "outcome": "pass"}]
    store.finish(run_id, status="finished", metrics={"rms": 2.0, "bad": float("nan")},
                 criteria_results=results, verdict="pass", abort_reason=None,
                 loop_stats={"p99_s": 0.002})
    run = run_row(db, run_id)
    assert (run.status, run.verdict) == ("finished", "pass")
    assert run.metrics == {"rms": 2.0, "bad": None}
    assert run.criteria_results == results and run.loop_timing == {"p99_s": 0.002}
    with pytest.raises(LeaseLostError, match="is finished"):
        finish_ok(store, run_id)


def test_release_rig_aborts_its_own_running_run(db):
    (run_id,) = queue_runs(db, 1)
    store = RunStore(db.engine, worker_id="w1")
    store.register_rig(RIG)
    store.claim_next(RIG)
    store.release_rig(RIG)
    run = run_row(db, run_id)
    assert (run.status, run.abort_reason) == ("aborted", "worker stopped before the run ended")
    rig = rig_row(db)
    assert (rig.status, rig.current_run_id, rig.worker_id) == ("offline", None, None)


def test_maintenance_rig_gets_no_run(db):
    queue_runs(db, 1)
    with transaction(db.sessionmaker) as s:
        s.execute(update(Rig).where(Rig.name == RIG).values(status="maintenance"))
    store = RunStore(db.engine, worker_id="w1")
    store.register_rig(RIG)
    assert rig_row(db).status == "maintenance"
    assert store.claim_next(RIG) is None


def test_artifacts_are_stored_once_per_kind(db):
    (run_id,) = queue_runs(db, 1)
    store = RunStore(db.engine, worker_id="w1")
    store.store_artifact(run_id, "can.blf", b"first", "application/octet-stream")
    store.store_artifact(run_id, "can.blf", b"second!", "application/octet-stream")
    with db.sessionmaker() as s:
        rows = s.scalars(select(RunArtifact)).all()
        assert [(r.kind, r.size_bytes, r.data) for r in rows] == [("can.blf", 7, b"second!")]
