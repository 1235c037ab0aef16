"""Issue 14, item 8: the CAN log a worker killed with -9 leaves in its spool directory is
attached to its run as ``can.blf`` once the run is reaped ("worker lost"): by a live worker's
reaping, by a worker starting on the same machine, or by the service; then removed from
disk. A BLF cut off by the kill keeps its complete frames; one that cannot be read is stored
as it was, with a note. Files of live runs, or of another worker's runs, are left alone."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import threading
import time
from datetime import timedelta
from pathlib import Path

import can
import pytest
from sqlalchemy import update

from valverig.db import artifacts, traces
from valverig.db.models import Run, utcnow
from valverig.worker import orphans, reaper
from valverig.worker.orphans import CAN_LOG_RECOVERED, OrphanSweeper, can_log_prefix, sweep
from valverig.worker.process import Worker, WorkerOptions
from valverig.worker.store import RunStore

DEAD = "dead-host:4242:sim-1:0badc0"  # the id of a worker that was killed
HOLD = [{"type": "hold", "duration_s": 600.0}]


def _queue(client, steps: list[dict]) -> int:
    base = client.get("/api/v1/jobs/1").json()
    body = {k: base[k] for k in ("profile_id", "device_id", "strategy", "criteria")}
    job = client.post("/api/v1/jobs", json={**body, "name": "long", "sequence": steps})
    assert job.status_code == 201, job.text
    r = client.post(f"/api/v1/jobs/{job.json()['id']}/runs", json={"rig": "sim-1"})
    assert r.status_code == 202, r.text
    return r.json()["id"]


def _claimed_by_a_dead_worker(client, db, *, expired: bool = True) -> int:
    """A run claimed by worker DEAD, whose lease ran out (it was killed)."""
    run_id = _queue(client, HOLD)
    store = RunStore(db.engine, worker_id=DEAD, lease_s=10.0)
    store.register_rig("sim-1")
    claimed = store.claim_next("sim-1")
    assert claimed is not None and claimed.run_id == run_id
    if expired:
        with db.sessionmaker() as s:
            s.execute(update(Run).where(Run.id == run_id)
                      .values(lease_expires_at=utcnow() - timedelta(seconds=60)))
            s.commit()
    return run_id


def _partial_blf(path: Path, frames: int) -> bytes:
    """A BLF as a worker killed while recording leaves it: containers written, the writer
    never stopped (no final container, the header never completed), cut mid-object."""
    w = can.BLFWriter(str(path))
    for i in range(frames):
        w.on_message_received(can.Message(arbitration_id=0x180, data=bytes([i % 256] * 8),
                                          timestamp=1000.0 + i * 0.002, is_extended_id=False))
    w.file.flush()
    w.file.close()  # abandoned, never stopped: as the kernel closes a killed process's files
    cut = path.read_bytes()[:-100]
    path.write_bytes(cut)
    _quiet(path)
    return cut


def _quiet(path: Path) -> None:
    """Last written longer ago than a live recorder ever pauses."""
    old = time.time() - orphans.QUIET_S - 5.0
    os.utime(path, (old, old))


def _blf_frames(data: bytes) -> int:
    return sum(1 for _ in can.BLFReader(io.BytesIO(data)))


def _reap(db) -> list[int]:
    return reaper.reap_expired(db.engine)


def test_a_cut_off_log_of_a_reaped_run_is_attached_and_removed(client, db, tmp_path):
    run_id = _claimed_by_a_dead_worker(client, db)
    spool = tmp_path / "spool"
    spool.mkdir()
    blf = spool / f"{can_log_prefix(run_id, DEAD)}k3jd9x_q.blf"
    cut = _partial_blf(blf, 20_000)
    assert 0 < _blf_frames(cut) < 20_000  # the last container's frames are lost
    assert sweep(db.engine, [spool]) == []  # still running: a live worker may be recording
    assert blf.exists()
    assert _reap(db) == [run_id]
    assert sweep(db.engine, [spool]) == [run_id]
    r = client.get(f"/api/v1/runs/{run_id}/can.blf")
    assert r.status_code == 200, r.text
    assert r.content == cut and _blf_frames(r.content) == _blf_frames(cut)
    with db.sessionmaker() as s:
        kinds = {a.kind for a in artifacts.list_for_run(s, run_id=run_id)}
        text = artifacts.get(s, run_id=run_id, kind=CAN_LOG_RECOVERED).data.decode()
    assert {"can.blf", CAN_LOG_RECOVERED} <= kinds
    assert f"{_blf_frames(cut)} complete frames" in text and "worker died" in text
    assert not blf.exists()
    assert sweep(db.engine, [spool]) == []  # once


def test_an_unreadable_log_is_stored_as_it_was_with_a_note(client, db, tmp_path):
    run_id = _claimed_by_a_dead_worker(client, db)
    garbage = b"LOGG" + b"\xff" * 40  # killed before the writer's header was complete
    path = tmp_path / f"{can_log_prefix(run_id, DEAD)}a8s7d6f5.blf"
    path.write_bytes(garbage)
    _quiet(path)
    _reap(db)
    assert sweep(db.engine, [tmp_path]) == [run_id]
    assert client.get(f"/api/v1/runs/{run_id}/can.blf").content == garbage
    with db.sessionmaker() as s:
        note = artifacts.get(s, run_id=run_id, kind=CAN_LOG_RECOVERED).data.decode()
    assert "cannot be read as BLF" in note and "stored as it was found" in note
    assert not path.exists()


def test_logs_of_live_runs_and_of_other_workers_are_left_alone(client, db, tmp_path):
    live = _claimed_by_a_dead_worker(client, db, expired=False)
    mine = tmp_path / f"{can_log_prefix(live, DEAD)}aaaaaaaa.blf"
    other = tmp_path / f"{can_log_prefix(live, 'elsewhere:1:sim-1:ffffff')}bbbbbbbb.blf"
    kept = tmp_path / f"valverig-run-{live}-can.blf"  # kept on purpose by the runner
    for p in (mine, other, kept):
        _partial_blf(p, 3000)
    assert sweep(db.engine, [tmp_path]) == []
    with db.sessionmaker() as s:  # it ends (its worker lost): only its own file is taken
        s.execute(update(Run).where(Run.id == live)
                  .values(lease_expires_at=utcnow() - timedelta(seconds=60)))
        s.commit()
    _reap(db)
    assert sweep(db.engine, [tmp_path]) == [live]
    assert not mine.exists() and other.exists() and kept.exists()


def test_a_file_still_being_written_waits_even_if_its_run_was_reaped(client, db, tmp_path):
    # a worker reaped while the database was away may still be recording its log
    run_id = _claimed_by_a_dead_worker(client, db)
    blf = tmp_path / f"{can_log_prefix(run_id, DEAD)}r3c0rd1n.blf"
    _partial_blf(blf, 3000)
    os.utime(blf)  # written just now
    _reap(db)
    assert sweep(db.engine, [tmp_path]) == [] and blf.exists()
    _quiet(blf)
    assert sweep(db.engine, [tmp_path]) == [run_id] and not blf.exists()


def test_a_worker_starting_on_the_machine_attaches_a_dead_workers_log(client, db, tmp_path):
    run_id = _claimed_by_a_dead_worker(client, db)
    spool = tmp_path / "spool"
    spool.mkdir()
    blf = spool / f"{can_log_prefix(run_id, DEAD)}zz9y8x7w.blf"
    cut = _partial_blf(blf, 5000)
    _reap(db)  # reaped by the service, on another machine: the file stayed here
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep",
                             spool_dir=str(spool), standby=True))
    try:
        w.open()
    finally:
        w.close()
    assert client.get(f"/api/v1/runs/{run_id}/can.blf").content == cut
    assert not blf.exists()


def test_the_services_sweeper_attaches_what_its_reaper_aborted(client, db, tmp_path):
    run_id = _claimed_by_a_dead_worker(client, db)
    blf = tmp_path / f"{can_log_prefix(run_id, DEAD)}q1w2e3r4.blf"
    cut = _partial_blf(blf, 5000)
    _reap(db)
    sweeper = OrphanSweeper(db.engine, [tmp_path], interval_s=0.1).start()
    try:
        end = time.monotonic() + 20
        while blf.exists() and time.monotonic() < end:
            time.sleep(0.05)
    finally:
        sweeper.stop()
    assert client.get(f"/api/v1/runs/{run_id}/can.blf").content == cut


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_a_worker_killed_with_sigkill_mid_run_leaves_a_log_that_reaches_its_run(client, db,
                                                                              tmp_path,
                                                                              monkeypatch):
    monkeypatch.setattr(orphans, "QUIET_S", 2.0)  # the live worker below sweeps in-process
    run_id = _queue(client, HOLD)
    spool = tmp_path / "spool"
    env = {**os.environ, "VALVERIG_DATABASE_URL": db.url, "VALVERIG_SPOOL_DIR": str(spool)}
    errlog = tmp_path / "worker.log"
    proc = subprocess.Popen([sys.executable, "-m", "valverig.cli", "worker", "--rig", "sim-1",
                             "--simulated", "--realtime", "--lease-s", "3"], env=env,
                            stdout=subprocess.DEVNULL, stderr=errlog.open("wb"))
    live = None
    try:
        def recording() -> list[Path]:  # a container or more on disk: worth recovering
            return [p for p in spool.glob("valverig-run-*.blf") if p.stat().st_size > 20_000]

        end = time.monotonic() + 90
        while time.monotonic() < end and not recording():
            assert proc.poll() is None, errlog.read_text()[-3000:]
            time.sleep(0.2)
        (blf,) = recording()
        with db.sessionmaker() as s:
            assert traces.last_seq(s, run_id=run_id) >= 1
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        on_disk = _blf_frames(blf.read_bytes())
        assert on_disk > 0
        # a live worker on the same machine: its reaping aborts the run, its sweep attaches
        live = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep",
                                    spool_dir=str(spool), standby=True, lease_s=3.0))
        live.open()
        t = threading.Thread(target=live.serve_forever, daemon=True)
        t.start()
        end = time.monotonic() + 3.0 + 2.0 + 2.0 + 15.0  # lease, reap, sweep, a loaded host
        r = None
        while time.monotonic() < end:
            r = client.get(f"/api/v1/runs/{run_id}/can.blf")
            if r.status_code == 200:
                break
            time.sleep(0.2)
        assert r is not None and r.status_code == 200, r.text
        assert client.get(f"/api/v1/runs/{run_id}").json()["abort_reason"] == "worker lost"
        assert _blf_frames(r.content) == on_disk
        assert not blf.exists()
    finally:
        if proc.poll() is None:
            proc.kill()
        if live is not None:
            live.stop.set()
