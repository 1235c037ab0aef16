"""The control worker process: one per rig. Registers and heartbeats its rig, claims queued
runs one at a time, executes them over CAN (simulated rig node or real I/O) and records the
outcome; reaps runs of workers that died. The only place where database and bus meet.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import tempfile
import threading
import time
import uuid
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import bindparam, select
from sqlalchemy.exc import InterfaceError, OperationalError

from ..bus.factory import open_bus
from ..db.migrate import current_revision, head_revision
from ..db.models import Run
from ..db.session import make_engine
from ..physics.simulate import warm_up
from .link import RigLink
from .runner import RunExecutor
from .store import RigBusyError, RunStore

log = logging.getLogger(__name__)
HEARTBEAT_S = 1.0
REAP_S = 2.0


# built once: the cancel poll runs 20 times a second beside the control loop
_CANCEL_Q = select(Run.cancel_requested).where(Run.id == bindparam("run_id"))


DB_OUTAGE_S = 600.0  # how long a finished run's outcome waits for the database


def with_database(fn, what: str, *, stop: threading.Event, limit_s: float = DB_OUTAGE_S):
    """Call ``fn`` until the database answers: the rig is safe, the outcome must not be lost
    because the database restarted (``OperationalError`` and the like)."""
    end = time.monotonic() + limit_s
    delay = 0.2
    while True:
        try:
            return fn()
        except (OperationalError, InterfaceError) as err:  # not a refusal: that is final
            if time.monotonic() > end:
                raise
            log.warning("%s: database unavailable (%s); retrying", what,
                        str(err).splitlines()[0][:200])
            if stop.wait(delay) and time.monotonic() > end:
                raise
            delay = min(delay * 2, 5.0)


class WorkerConfigError(RuntimeError):
    """The worker cannot start: an unknown schema, rig or interface."""


def require_known_schema(engine) -> None:
    """Refuse a database whose schema is not the one this version knows (DESIGN.md sec. 5:
    upgrade once, from one place)."""
    cur, head = current_revision(engine), head_revision()
    if cur != head:
        raise WorkerConfigError(
            f"the database schema is {cur or 'empty'}, this worker knows {head}: run "
            "`valverig db upgrade` once, from one place, with the matching version")


@dataclass(frozen=True)
class WorkerOptions:
    rig: str
    database_url: str
    simulated: bool = True
    interface: str = "virtual"
    channel: str | None = None
    bitrate: int = 1_000_000
    pacing: str = "lockstep"
    lease_s: float = 10.0
    poll_s: float = 0.2
    max_runs: int | None = None
    seed: int = 1
    standby: bool = False  # wait for a busy rig instead of refusing to start
    spool_dir: str | None = None  # trace spool during database outages (None: temp dir)
    cpu: str = "none"  # pin the worker's threads to one CPU: "auto" (lockstep workers), "none"
    # or a CPU number


def pin_to_cpu(choice: str, key: str) -> int | None:
    """Pin the calling thread, and the threads it starts afterwards, to one CPU.

    The worker's threads (control loop, simulated node, bus notifier) hand every frame to
    each other and the GIL runs one of them at a time anyway: on one CPU a hand-off costs
    about 10 us, across the CPUs of a virtual machine up to 100 us (measured here: lockstep
    3-5x real time unpinned, 10-11x pinned). ``auto`` picks the CPU from ``key`` (the rig's
    name), so that workers of several rigs spread over the machine."""
    if choice == "none":
        return None
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return None
    if choice == "auto":
        if len(cpus) < 2:
            return None
        cpu = cpus[zlib.crc32(key.encode()) % len(cpus)]
    else:
        try:
            cpu = int(choice)
        except ValueError:
            raise WorkerConfigError(f"--cpu must be auto, none or a CPU number, not {choice!r}"
                                    ) from None
        if cpu not in cpus:
            raise WorkerConfigError(f"--cpu {cpu}: this process may run on CPUs {cpus}")
    os.sched_setaffinity(0, {cpu})
    return cpu


class _Patient:
    """The run store as the runner sees it: artefacts wait for a restarting database."""

    def __init__(self, store: RunStore, spool_dir: Path) -> None:
        self._store = store
        self._spool_dir = spool_dir

    def renew(self, run_id: int):
        return self._store.renew(run_id)

    def trace_writer(self, run_id: int, channels: list[str], units: dict[str, str]):
        spool = self._spool_dir / f"run-{run_id}-{os.getpid()}.spool"
        return with_database(lambda: self._store.trace_writer(run_id, channels, units,
                                                              spool_path=spool),
                             "trace writer", stop=threading.Event())

    def finish(self, run_id: int, **kw: Any) -> None:
        self._store.finish(run_id, **kw)

    def store_artifact(self, run_id: int, kind: str, data: bytes, media_type: str) -> None:
        with_database(lambda: self._store.store_artifact(run_id, kind, data, media_type),
                      f"store {kind}", stop=threading.Event())


def spec_from_snapshot(snapshot: dict, *, seed: int = 1):
    """The run as the physics package describes it (controllers, sequence, rig; for a
    simulated rig also the device's simulation parameters)."""
    from ..bus.simnode import node_spec

    return node_spec(snapshot, seed=seed)


class Worker:
    def __init__(self, opts: WorkerOptions) -> None:
        self.opts = opts
        self.stop = threading.Event()
        self.engine = make_engine(opts.database_url)
        require_known_schema(self.engine)
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:{opts.rig}:{uuid.uuid4().hex[:6]}"
        self.spool_dir = Path(opts.spool_dir) if opts.spool_dir else (
            Path(tempfile.gettempdir()) / "valverig-spool")
        self.store = RunStore(self.engine, worker_id=self.worker_id, lease_s=opts.lease_s)
        self.runs_done = 0
        self._local = threading.local()
        self.node: Any = None
        self.link: RigLink | None = None

    def _cancel_requested(self, run_id: int) -> bool:
        # one connection per polling thread, kept open: a fresh one per poll costs ~1 ms
        c = getattr(self._local, "conn", None)
        if c is None:
            c = self._local.conn = self.engine.connect()
        try:
            value = c.execute(_CANCEL_Q, {"run_id": run_id}).scalar()
            c.rollback()
        except Exception:
            self._local.conn = None
            c.close()
            raise
        return bool(value)

    def _background(self) -> None:
        last_reap = 0.0
        while not self.stop.wait(HEARTBEAT_S):
            try:
                if self.registered:
                    self.store.heartbeat(self.opts.rig)
                if time.monotonic() - last_reap >= REAP_S:
                    last_reap = time.monotonic()
                    for rid in self.store.reap_expired():
                        log.warning("run %s aborted: worker lost", rid)
            except Exception as err:
                log.warning("heartbeat failed: %s", err)

    def open(self) -> None:
        o = self.opts
        # before any of the worker's threads start; "auto" pins lockstep workers only: a
        # real-time loop gained nothing measurable here and would share its one CPU with
        # the trace writer's database work
        cpu = pin_to_cpu(o.cpu if o.cpu != "auto" or o.pacing == "lockstep" else "none", o.rig)
        if cpu is not None:
            log.info("worker threads on CPU %d", cpu)
        self.registered = False
        try:
            self.store.register_rig(o.rig)
            self.registered = True
        except RigBusyError:
            if not o.standby:
                raise
            log.info("rig %s is busy: standing by", o.rig)
        warm_up()  # compile before the first run, so the first sample is not late
        if o.simulated:
            from ..bus.simnode import SimulatedRigNode

            channel = o.channel or f"valverig-{o.rig}-{os.getpid()}"
            self.node = SimulatedRigNode(channel, pacing=o.pacing).start()
            bus = open_bus("virtual", channel)
        else:
            bus = open_bus(o.interface, o.channel or "can0", o.bitrate)
        self.link = RigLink(bus)
        self.executor = RunExecutor(self.link, pacing=o.pacing, node=self.node,
                                    cancel_check=self._cancel_requested, stop=self.stop,
                                    scratch_dir=self.spool_dir)

    def serve_forever(self) -> int:
        bg = threading.Thread(target=self._background, name="worker-heartbeat", daemon=True)
        bg.start()
        try:
            while not self.stop.is_set():
                if self.opts.max_runs is not None and self.runs_done >= self.opts.max_runs:
                    break
                if not self.registered:
                    try:
                        self.store.register_rig(self.opts.rig)
                        self.registered = True
                        log.info("rig %s: taking over", self.opts.rig)
                    except RigBusyError:
                        self.stop.wait(1.0)
                        continue
                try:
                    claimed = self.store.claim_next(self.opts.rig)
                except (OperationalError, InterfaceError) as err:
                    log.warning("claim: database unavailable (%s)", str(err).splitlines()[0])
                    self.stop.wait(1.0)
                    continue
                if claimed is None:
                    self.stop.wait(self.opts.poll_s)
                    continue
                self.run_one(claimed)
        finally:
            self.stop.set()
            bg.join(timeout=2.0)
            self.close()
        return 0

    def run_one(self, claimed) -> None:
        snap = claimed.snapshot
        try:
            spec = spec_from_snapshot(snap, seed=self.opts.seed)
        except Exception as err:
            self.store.finish(claimed.run_id, status="aborted", metrics=None,
                              criteria_results=[], verdict=None,
                              abort_reason=f"snapshot not runnable: {err}", loop_stats=None)
            return
        log.info("run %s on %s: %s, %s", claimed.run_id, self.opts.rig, spec.strategy,
                 spec.profile.name if spec.profile else "")
        t_exec = time.perf_counter()
        out = self.executor.execute(
            claimed.run_id, spec, _Patient(self.store, self.spool_dir),
            criteria=snap.get("criteria"),
            device_max_torque_nm=(snap.get("device") or {}).get("max_allowable_torque_nm"),
            device_rated_torque_nm=(snap.get("device") or {}).get("rated_torque_nm"),
            # the simulated node runs a positioner model even without device parameters
            device_simulated=self.node is not None
            or bool((snap.get("device") or {}).get("simulation")))
        never = threading.Event()
        with_database(lambda: self.store.renew(claimed.run_id), "renew", stop=never)
        with_database(lambda: self.store.finish(
            claimed.run_id, status=out.status, metrics=out.metrics,
            criteria_results=out.criteria_results, verdict=out.verdict,
            abort_reason=out.abort_reason, loop_stats=out.loop_stats), "finish", stop=never)
        self.runs_done += 1
        log.info("run %s executed in %.2f s wall", claimed.run_id, time.perf_counter() - t_exec)
        log.info("run %s %s%s", claimed.run_id, out.status,
                 f" ({out.abort_reason})" if out.abort_reason else
                 f", verdict {out.verdict}" if out.verdict else "")

    def close(self) -> None:
        try:
            if getattr(self, "registered", False):
                self.store.release_rig(self.opts.rig)
        except Exception as err:
            log.warning("could not release rig %s: %s", self.opts.rig, err)
        if self.link is not None:
            self.link.close()
        if self.node is not None:
            self.node.stop()
        self.engine.dispose()


def run_worker(opts: WorkerOptions) -> int:
    w = Worker(opts)

    def _stop(_sig, _frm) -> None:
        w.stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    w.open()
    return w.serve_forever()
