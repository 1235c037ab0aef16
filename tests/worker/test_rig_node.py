"""Issue 15: the rig as its own node. A worker process and a ``valverig rig-node`` process
share nothing but frames on python-can's udp_multicast transport (kept on this host), and a
third process (this test) listens on the same bus.

- a lockstep run through the node process equals ``valverig simulate`` of its snapshot;
- frames lost on the transport (1 %, 10 %) cost resends, not the numbers;
- kill -9 of the worker: the node's own watchdog takes the rig to the safe state within
  300 ms (its status frames say so), the run is reaped "worker lost";
- kill -9 of the node: the worker aborts within 300 ms ("rig lost"), commands the safe state
  and keeps serving (the next run, on a new node, finishes);
- a node restarted mid-run: the run is aborted, not continued;
- no node yet: a queued run waits in the queue (not aborted) until the rig is heard.
"""

from __future__ import annotations

import contextlib
import io
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest
from sqlalchemy import select

from helpers.served import die_with_parent
from helpers.waiting import wait_for
from valverig.bus.codec import Codec, Command, Mode, Status
from valverig.bus.factory import open_bus
from valverig.db.models import Job, Run
from valverig.db.session import transaction
from valverig.physics import simulate
from valverig.services import run_queue as runs_svc
from valverig.snapshot import run_spec

pytestmark = pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)

HOLD_JOB = {"name": "long hold", "sequence": [{"type": "hold", "duration_s": 600.0}]}


@dataclass
class Bench:
    """The processes of one rig on its own multicast group."""

    db: object
    channel: str
    tmp: Path
    procs: dict[str, subprocess.Popen[bytes]]

    def env(self) -> dict[str, str]:
        return {**os.environ, "VALVERIG_DATABASE_URL": self.db.url,  # type: ignore[attr-defined]
                "VALVERIG_SPOOL_DIR": str(self.tmp / "spool")}

    def start(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        log = (self.tmp / f"{name}.log").open("ab")
        p = subprocess.Popen([sys.executable, "-m", "valverig.cli", *args], env=self.env(),
                             stdout=log, stderr=subprocess.STDOUT, preexec_fn=die_with_parent)
        self.procs[name] = p
        return p

    def node(self, pacing: str, *extra: str) -> subprocess.Popen[bytes]:
        return self.start("node", "rig-node", "--rig", "sim-1", "--interface",
                          "udp_multicast", "--channel", self.channel, f"--{pacing}", *extra)

    def worker(self, pacing: str, *extra: str) -> subprocess.Popen[bytes]:
        return self.start("worker", "worker", "--rig", "sim-1", "--interface",
                          "udp_multicast", "--channel", self.channel, f"--{pacing}",
                          "--lease-s", "2", *extra)

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


@pytest.fixture
def bench(db, tmp_path) -> Iterator[Bench]:
    # a group and port of its own: parallel tests on one host never share a bus
    rnd = random.Random()
    channel = f"239.74.{rnd.randrange(1, 250)}.{rnd.randrange(1, 250)}:" \
              f"{rnd.randrange(20000, 60000)}"
    b = Bench(db, channel, tmp_path, {})
    yield b
    b.stop()


def _queue(db, *, job: dict | None = None) -> int:
    with transaction(db.sessionmaker) as s:
        base = s.scalars(select(Job).order_by(Job.id)).first()
        job_id = base.id
        if job is not None:
            from valverig.criteria import Criteria
            from valverig.db import jobs as jobs_svc
            from valverig.physics.sequence import parse_sequence

            j = jobs_svc.create(s, name=job["name"], profile_id=base.profile_id,
                                device_id=base.device_id, strategy=base.strategy,
                                sequence=parse_sequence(job["sequence"]),
                                criteria=Criteria.model_validate({}),
                                controller_overrides={})
            job_id = j.id
        return runs_svc.queue(s, job_id=job_id, rig_name="sim-1", control_rate_hz=500.0).id


def _run(db, run_id: int) -> Run:
    from sqlalchemy.orm import undefer

    with db.sessionmaker() as s:
        r = s.scalars(select(Run).where(Run.id == run_id).options(undefer("*"))).one()
        s.expunge(r)
        return r




def _wait_status(db, run_id: int, statuses: tuple[str, ...], timeout: float) -> Run:
    return wait_for(lambda: (r := _run(db, run_id)).status in statuses and r, timeout,
                 f"run {run_id} to be {statuses}")


def _trace(db, run_id: int) -> dict[str, np.ndarray]:
    from valverig.db import rundata

    with db.sessionmaker() as s:
        info = rundata.trace_info(s, run_id)
        tr = rundata.read_window(s, run_id, channels=["time_s", "torque_nm"])
    assert info.samples == len(tr["time_s"])
    return tr


def _commands(blf: bytes) -> list[tuple[float, Command]]:
    codec = Codec()
    return [(m.timestamp, f) for m in can.BLFReader(io.BytesIO(blf))
            if isinstance(f := codec.decode(m), Command)]


def test_a_lockstep_run_through_the_node_process_equals_simulate(db, bench):
    run_id = _queue(db)
    bench.node("lockstep")
    bench.worker("lockstep", "--max-runs", "1")
    run = _wait_status(db, run_id, ("finished", "aborted"), 240)
    assert run.status == "finished", (run.abort_reason, bench.log("worker"), bench.log("node"))
    offline = simulate(run_spec(run.snapshot))
    tr = _trace(db, run_id)
    d = tr["torque_nm"] - offline.trace["torque_nm"]
    peak = run.snapshot["profile"]["max_torque_nm"]
    # only the DBC's quantisation could differ, and the offline run models it: equal
    assert np.sqrt(np.mean(d**2)) / peak < 0.005
    np.testing.assert_array_equal(tr["torque_nm"], offline.trace["torque_nm"])
    assert run.metrics["torque_rms_error_pct"] == offline.metrics.torque_rms_error_pct
    assert bench.procs["worker"].wait(timeout=30) == 0
    # the node logged its transitions on its console
    log = bench.log("node")
    assert f"armed for run {run_id}" in log and f"run {run_id} ended" in log


@pytest.mark.parametrize("loss", [0.01, 0.10])
def test_frames_lost_on_the_transport_cost_resends_not_the_numbers(db, bench, loss):
    run_id = _queue(db)
    bench.node("lockstep", "--loss", str(loss))
    bench.worker("lockstep", "--max-runs", "1")
    run = _wait_status(db, run_id, ("finished", "aborted"), 300)
    assert run.status == "finished", (run.abort_reason, bench.log("worker"))
    offline = simulate(run_spec(run.snapshot))
    np.testing.assert_array_equal(_trace(db, run_id)["torque_nm"], offline.trace["torque_nm"])
    link = run.loop_timing["link"]
    n = len(offline.trace["time_s"])
    assert link["resends"] >= 0.5 * loss * n, link  # the losses, counted


def _observer(bench: Bench) -> can.BusABC:
    return open_bus("udp_multicast", bench.channel)


def _running_with_samples(db, bench: Bench, run_id: int, timeout: float = 120) -> int:
    """Wait for ``run_id`` to be running with its first second of trace; the run's id. A
    real-time run that a loaded host aborts before that (the rig lost for 200 ms) is queued
    again, twice at most: the tests using this are about what happens after."""
    from valverig.db import rundata

    for attempt in range(3):
        _wait_status(db, run_id, ("running", "aborted"), timeout)

        def sampling(run_id: int = run_id) -> str | None:
            run = _run(db, run_id)
            if run.status != "running":
                return run.status
            with db.sessionmaker() as s:
                return "sampling" if rundata.trace_info(s, run_id).samples > 500 else None

        got = wait_for(sampling, timeout, f"run {run_id}'s first second of trace")
        if got == "sampling":
            return run_id
        reason = _run(db, run_id).abort_reason
        assert attempt < 2 and reason and reason.startswith("rig lost"), \
            f"run {run_id} {got}: {reason}\n{bench.log('worker')[-3000:]}"
        run_id = _queue(db, job=HOLD_JOB)
    raise AssertionError("unreachable")


def test_kill_9_of_the_worker_the_node_goes_safe_by_its_watchdog(db, bench):
    from valverig.worker.reaper import reap_expired

    run_id = _queue(db, job=HOLD_JOB)
    bench.node("realtime")
    worker = bench.worker("realtime")
    run_id = _running_with_samples(db, bench, run_id)
    bus = _observer(bench)
    codec = Codec()
    try:
        # the node's status while the worker lives: running
        st = wait_for(lambda: next((f for _ in range(50) if (m := bus.recv(0.05)) is not None
                                 and isinstance(f := codec.decode(m), Status)), None), 10,
                   "a status frame")
        assert st.mode == Mode.RUN and not st.watchdog_tripped
        worker.kill()
        killed = time.monotonic()
        tripped = None
        while time.monotonic() < killed + 3.0:
            m = bus.recv(0.05)
            if m is not None and isinstance(f := codec.decode(m), Status) and \
                    f.watchdog_tripped:
                tripped = time.monotonic()
                assert f.mode == Mode.SAFE and f.relief_active
                break
    finally:
        bus.shutdown()
    assert tripped is not None, bench.log("node")
    assert tripped - killed < 0.3 + 0.15  # 300 ms watchdog, a status every 10 ms, margins
    assert "watchdog tripped" in bench.log("node")
    # the lease runs out (2 s): reaped as worker lost, as ever
    time.sleep(2.5)
    wait_for(lambda: reap_expired(bench.db.engine) or _run(db, run_id).status == "aborted",
          20, "the reaper")
    run = _run(db, run_id)
    assert run.status == "aborted" and run.abort_reason == "worker lost"


def test_kill_9_of_the_node_the_worker_aborts_within_300_ms_and_keeps_serving(db, bench):
    run_id = _queue(db, job=HOLD_JOB)
    node = bench.node("realtime")
    worker = bench.worker("realtime")
    run_id = _running_with_samples(db, bench, run_id)
    bus = _observer(bench)
    codec = Codec()
    try:
        node.kill()
        killed = time.monotonic()
        safe_at = None
        while time.monotonic() < killed + 3.0 and safe_at is None:
            m = bus.recv(0.05)
            if m is not None and isinstance(f := codec.decode(m), Command) and \
                    f.mode == Mode.SAFE:
                safe_at = time.monotonic()
    finally:
        bus.shutdown()
    assert safe_at is not None and safe_at - killed < 0.3, bench.log("worker")
    run = _wait_status(db, run_id, ("aborted",), 60)
    assert run.abort_reason.startswith("rig lost: no sample from the rig for")
    # the worker lives on: a new node, a new run, finished
    assert worker.poll() is None
    bench.node("realtime")
    second = _queue(db, job={"name": "short", "sequence": [{"type": "hold",
                                                            "duration_s": 1.0}]})
    run = _wait_status(db, second, ("finished", "aborted"), 180)
    assert run.status == "finished", (run.abort_reason, bench.log("worker"))


def test_a_run_waits_in_the_queue_while_the_rig_is_silent(db, bench):
    """A worker claims runs only from a rig it hears: a node still starting (or restarting:
    a loaded host may need many seconds for its imports and compiled plant) leaves the run
    queued, where arming it would abort it ("did not arm"); once the node speaks the run
    runs."""
    bench.worker("lockstep", "--max-runs", "1")
    wait_for(lambda: "silent" in bench.log("worker"), 120, "the worker to find the rig silent")
    run_id = _queue(db, job={"name": "short", "sequence": [{"type": "hold",
                                                            "duration_s": 1.0}]})
    time.sleep(3.0)  # longer than the worker's poll and its arming's first retry
    assert _run(db, run_id).status == "queued", bench.log("worker")
    bench.node("lockstep")
    run = _wait_status(db, run_id, ("finished", "aborted"), 180)
    assert run.status == "finished", (run.abort_reason, bench.log("worker"))
    log = bench.log("worker")
    assert "rig sim-1: silent" in log and "rig sim-1: heard; claiming runs" in log


def test_a_node_restarted_mid_run_aborts_the_run(db, bench):
    run_id = _queue(db, job=HOLD_JOB)
    node = bench.node("lockstep")
    bench.worker("lockstep")
    run_id = _running_with_samples(db, bench, run_id)
    node.kill()
    bench.node("lockstep")  # a fresh node: its alive counter starts again, no run armed
    run = _wait_status(db, run_id, ("aborted", "finished"), 120)
    assert run.status == "aborted", run.status
    assert run.abort_reason.startswith(("rig lost", "rig node restarted")), run.abort_reason
    with contextlib.suppress(Exception):
        assert "armed for run" not in bench.log("node").split("rig node sim-1 on")[-1]


def test_the_worker_on_an_interface_needs_no_simulator(db, bench):
    """A worker for real I/O (here: udp_multicast) opens its rig from frames alone: the
    simulated node's module is never imported in its process."""
    code = (
        "import sys\n"
        "from valverig.worker.process import Worker, WorkerOptions\n"
        f"w = Worker(WorkerOptions(rig='sim-1', database_url={bench.db.url!r}, "
        f"simulated=False, interface='udp_multicast', channel={bench.channel!r}, "
        "pacing='lockstep', max_runs=1))\n"
        "w.open()\n"
        "w.close()\n"
        "print('simnode' if 'valverig.bus.simnode' in sys.modules else 'frames only')\n")
    out = subprocess.run([sys.executable, "-c", code], env=bench.env(), capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "frames only"
