"""The control worker process: one per rig. Registers and heartbeats its rig, claims queued
runs one at a time, executes them over CAN (simulated rig node or real I/O) and records the
outcome; reaps runs of workers that died. The only place where database and bus meet.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
import uuid
import zlib
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from sqlalchemy import bindparam, select
from sqlalchemy.exc import InterfaceError, OperationalError

from ..bus.factory import open_bus
from ..db.migrate import current_revision, head_revision
from ..db.models import Run
from ..db.session import make_engine
from ..physics.signature import GoldenRun, golden_signature
from ..physics.simulate import warm_up
from ..snapshot import read_snapshot
from .node_runs import raise_priority
from .orphans import default_spool_dir, log_dirs, sweep
from .rig import RIG_HEARD_S, CanRig
from .runner import Outcome, RunExecutor, worker_error
from .store import LeaseLostError, RigBusyError, RunStore

log = logging.getLogger(__name__)
HEARTBEAT_S = 1.0
REAP_S = 2.0


# built once: the cancel poll runs 20 times a second beside the control loop
_CANCEL_Q = select(Run.cancel_requested).where(Run.id == bindparam("run_id"))


DB_OUTAGE_S = 600.0  # how long a finished run's outcome waits for the database
NO_GOLDEN_RUN = "the job had no golden run when this run was queued"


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

    def await_operator(self, run_id: int, *, step: int, message: str, timeout_s: float
                       ) -> None:
        # the run must not wait unseen: a restarting database is waited for
        with_database(lambda: self._store.await_operator(
            run_id, step=step, message=message, timeout_s=timeout_s), "operator prompt",
            stop=threading.Event())

    def prompt_confirmed(self, run_id: int) -> bool:
        return self._store.prompt_confirmed(run_id)

    def prompt_unanswered(self, run_id: int) -> bool:
        return self._store.prompt_unanswered(run_id)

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


class Worker:
    def __init__(self, opts: WorkerOptions) -> None:
        self.opts = opts
        self.stop = threading.Event()
        self.engine = make_engine(opts.database_url)
        require_known_schema(self.engine)
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:{opts.rig}:{uuid.uuid4().hex[:6]}"
        self.spool_dir = Path(opts.spool_dir) if opts.spool_dir else default_spool_dir()
        self.store = RunStore(self.engine, worker_id=self.worker_id, lease_s=opts.lease_s)
        self.runs_done = 0
        self._heard = True  # whether the rig was heard at the last look (logged on changes)
        self._opened_at = 0.0
        self._local = threading.local()
        self.node: Any = None  # the simulated rig node beside this worker (--simulated)
        self.rig: CanRig | None = None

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
                    self.store.heartbeat(self.opts.rig, self._io_status())
                if time.monotonic() - last_reap >= REAP_S:
                    last_reap = time.monotonic()
                    for rid in self.store.reap_expired():
                        log.warning("run %s aborted: worker lost", rid)
                    self._sweep_can_logs()
            except Exception as err:
                log.warning("heartbeat failed: %s", err)

    def _io_status(self) -> dict | None:
        try:
            return self.rig.io_status() if self.rig is not None else None
        except Exception as err:  # the heartbeat goes on without it
            log.debug("rig status not readable: %s", err)
            return None

    def _sweep_can_logs(self) -> None:
        """CAN logs that dead workers on this machine left for their runs, attached
        (:mod:`valverig.worker.orphans`): at start-up and with every reaping pass."""
        try:
            sweep(self.engine, log_dirs(self.spool_dir))
        except Exception as err:  # the database away: the next pass tries again
            log.warning("CAN log sweep failed: %s: %s", type(err).__name__, err)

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
            # the in-process simulated rig: a CAN rig on the virtual bus, and the simulated
            # node started beside it, reading runs as a rig-node process does
            from ..bus.simnode import SimulatedRigNode
            from .node_runs import SnapshotLoader

            # a virtual bus of its own: two workers in one process (tests) never share one
            channel = o.channel or f"valverig-{self.worker_id}"
            self.node = SimulatedRigNode(channel, pacing=o.pacing, name=o.rig,
                                         loader=SnapshotLoader(self.engine, o.rig)).start()
            bus = open_bus("virtual", channel)
        else:
            # real I/O or a rig-node process: frames only (no simulator in this process)
            bus = open_bus(o.interface, o.channel or "can0", o.bitrate)
        if raise_priority():
            log.info("scheduling priority raised")
        self.rig = CanRig(bus, pacing=o.pacing, direct_read=not o.simulated and
                          o.interface != "virtual")
        self.executor = RunExecutor(self.rig, cancel_check=self._cancel_requested,
                                    stop=self.stop, scratch_dir=self.spool_dir,
                                    log_owner=self.worker_id)
        self._sweep_can_logs()
        self._opened_at = time.monotonic()  # the rig's first frames are due from here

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
                if not self._rig_heard():
                    self.stop.wait(self.opts.poll_s)
                    continue
                try:
                    claimed = self.store.claim_next(self.opts.rig)
                except (OperationalError, InterfaceError) as err:
                    log.warning("claim: database unavailable (%s)", str(err).splitlines()[0])
                    self.stop.wait(1.0)
                    continue
                except LeaseLostError as err:
                    # the rig's registration ran out (heartbeats lost to a locked or absent
                    # database) or was taken over: register again, or stand by, never exit
                    log.warning("%s; registering the rig again", err)
                    self.registered = False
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

    def _rig_heard(self) -> bool:
        """Whether the rig is there to take a run; the change is logged once each way."""
        heard = self.rig is None or self.rig.heard()
        if not heard and time.monotonic() - self._opened_at < RIG_HEARD_S:
            return False  # just opened: the rig's first frames are on their way
        if heard != self._heard:
            self._heard = heard
            if heard:
                log.info("rig %s: heard; claiming runs", self.opts.rig)
            else:
                log.warning("rig %s: silent (no status or heartbeat frame for %.0f s); its "
                            "runs wait in the queue until it is heard", self.opts.rig,
                            RIG_HEARD_S)
        return heard

    def run_one(self, claimed) -> None:
        """Execute one claimed run and record its outcome. A run can never end the worker:
        whatever fails for it (its snapshot, its execution, recording its outcome) ends that
        run ``aborted`` with the error as its reason, the rig in its safe state, and the
        worker goes on to the next run."""
        t_exec = time.perf_counter()
        try:
            out = self._execute(claimed)
        except Exception as err:  # the one catch-all of a run, at the run's boundary
            log.exception("run %s failed in the worker", claimed.run_id)
            self.executor.command_safe(setpoint_deg=self.executor.setpoint_deg)
            out = Outcome("aborted", None, worker_error(err), None, [], 0, None,
                          time.perf_counter() - t_exec, self.executor.safe_command_at)
        self._record(claimed.run_id, out)
        self.runs_done += 1
        log.info("run %s executed in %.2f s wall", claimed.run_id, time.perf_counter() - t_exec)
        log.info("run %s %s%s", claimed.run_id, out.status,
                 f" ({out.abort_reason})" if out.abort_reason else
                 f", verdict {out.verdict}" if out.verdict else "")

    def _execute(self, claimed) -> Outcome:
        try:
            snap = read_snapshot(claimed.snapshot)
            spec = snap.setup().run_spec(seed=self.opts.seed)
        except Exception as err:
            return Outcome("aborted", None, f"snapshot not runnable: {err}", None, [], 0, None,
                           0.0)
        log.info("run %s on %s: %s, %s", claimed.run_id, self.opts.rig, spec.strategy,
                 spec.profile.name if spec.profile else "")
        golden = None
        if snap.golden_run_id is not None:
            golden = self._golden(snap.golden_run_id)
        elif "signature_deviation_pct" in ((snap.criteria or {}).get("metrics") or {}):
            # a criterion asks for the metric: say why it has no number (it fails)
            golden = GoldenRun(None, None, NO_GOLDEN_RUN)
        return self.executor.execute(
            claimed.run_id, spec, _Patient(self.store, self.spool_dir),
            criteria=snap.criteria,
            device_max_torque_nm=snap.device.max_allowable_torque_nm,
            device_rated_torque_nm=snap.device.rated_torque_nm,
            device_simulated=snap.device_simulated, golden=golden)

    def _golden(self, run_id: int) -> GoldenRun:
        """The golden run's signature, read before the run starts (so the run's end does not
        wait for it); one that cannot be read gives the metric no number, with the reason,
        and the run goes on."""
        try:
            trace = with_database(lambda: self.store.golden_trace(run_id), "golden run",
                                  stop=self.stop, limit_s=30.0)
        except Exception as err:
            log.warning("golden run %s not readable: %s", run_id, err)
            return GoldenRun(run_id, None, f"the golden run {run_id}'s trace could not be "
                             f"read: {type(err).__name__}: {str(err).splitlines()[0][:200]}")
        if isinstance(trace, str):
            return GoldenRun(run_id, None, trace)
        return GoldenRun(run_id, golden_signature(trace["angle_deg"], trace["torque_nm"],
                                                  trace["setpoint_deg"]))

    def _record(self, run_id: int, out: Outcome) -> None:
        """Store the run's outcome (waiting for a restarting database). A run this worker no
        longer holds (reaped while the database was away) keeps what the reaper wrote; an
        outcome the database refuses is stored as an abort that says so."""
        never = threading.Event()
        try:
            with_database(lambda: self.store.renew(run_id), "renew", stop=never)
            with_database(lambda: self.store.finish(
                run_id, status=out.status, metrics=out.metrics,
                criteria_results=out.criteria_results, verdict=out.verdict,
                abort_reason=out.abort_reason, loop_stats=out.loop_stats), "finish",
                stop=never)
            return
        except LeaseLostError as err:
            log.warning("run %s: outcome %s not recorded: %s", run_id, out.status, err)
            return
        except Exception as err:
            log.exception("run %s: outcome %s not recorded", run_id, out.status)
            refused = err
        try:  # the bare outcome, which any database takes
            with_database(lambda: self.store.finish(
                run_id, status="aborted", metrics=None, criteria_results=[], verdict=None,
                abort_reason=worker_error(refused, "recording the outcome"), loop_stats=None),
                "finish", stop=never)
        except Exception:  # its lease expires: the reaper ends it ("worker lost")
            log.exception("run %s: not even its abort could be recorded", run_id)

    def close(self) -> None:
        try:
            if getattr(self, "registered", False):
                self.store.release_rig(self.opts.rig)
        except Exception as err:
            log.warning("could not release rig %s: %s", self.opts.rig, err)
        if self.rig is not None:
            self.rig.close()
        if self.node is not None:
            self.node.stop()
        self.engine.dispose()


def stop_on_signals(*events: threading.Event) -> None:
    """SIGTERM and SIGINT set ``events``: the worker stops cleanly (its run aborted into the
    safe state, its rig released). The handler ignores further signals before it sets them:
    a second signal (systemd signals the whole control group and ``serve`` its workers too,
    a terminal's Ctrl-C reaches the process group, the parent's death sends one more) that
    arrived inside ``Event.set`` would run the handler again in the same thread, which would
    then wait forever for the lock the first one holds."""

    def handle(_sig: int, _frame: FrameType | None) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, signal.SIG_IGN)
        for e in events:
            e.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, handle)


def run_worker(opts: WorkerOptions) -> int:
    w = Worker(opts)
    stop_on_signals(w.stop)
    w.open()
    return w.serve_forever()
