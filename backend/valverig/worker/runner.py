"""Executing one run over CAN: the snapshot's sequence, the torque controller of the physics
package (the same compiled ``control_period`` the offline simulator calls), interlocks, the
trace, criteria, and a safe end however the run ends.

The rig is behind one boundary (:class:`valverig.worker.rig.Rig`: real I/O, a rig-node
process, or a simulated node beside the worker on the in-process bus, all the same CAN
frames). Per control period k (t_k = k Tc): the rig's sample of the period (lockstep: the one
answering the last command; realtime: the newest at the absolute deadline), the interlocks,
``control_period``, the period's command, the trace row. The trace goes to a writer thread
in blocks of at most 0.1 s, so a slow database never stalls the loop. After the sequence: a
depressurise phase (pump unloaded, relief vented), then the criteria and the verdict.

Operator prompts (sequence steps ``prompt``, :attr:`ExpandedSequence.prompts`): before the
period of the prompt's sequence time, the rig goes to its safe hold
(:meth:`valverig.worker.rig.Rig.hold_safe`), the trace so far is flushed and the run waits
(status ``waiting_for_operator``) until the operator confirms (the store reports the run
``running`` again), the operator cancels, the worker stops or the prompt's ``timeout_s``
passes (the run is aborted). The sequence's clock stands still meanwhile: the trace has no
rows for the wait, its ``time_s`` goes on from the prompt's instant. After the confirmation a
pressure-limitation run charges its node again (the pre-charge of the run's start), then the
periods go on where they stopped.

The loop runs ``prep.n_ctrl`` periods at most: the sequence's and, after a sequence ending
with a ramp, the settle tail of ``valverig.physics.simulate`` (the last setpoint held until the
last stroke has arrived, at most 2 s), stopping on the same condition as the offline loop.
"""

from __future__ import annotations

import gc
import logging
import os
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..bus.codec import Distributor, Mode, measurement_ranges
from ..criteria import Criteria, evaluate, verdict
from ..physics.controllers.base import controller_init, mref_at
from ..physics.controllers.common import NC, NO, O_DIST, O_I, O_MFEED, O_MREF, O_PREF
from ..physics.kinematics import tau_m
from ..physics.metrics import MT_MMAX, MT_STABLE, NMT, metrics_from_arrays
from ..physics.sensors import angle_in_rad, angle_out_deg
from ..physics.sequence import PromptPoint
from ..physics.signature import GoldenRun, deviation_metrics
from ..physics.simulate import (
    NL,
    TRACE_CHANNELS,
    TRACE_UNITS,
    RunSpec,
    available_torque_channel,
    close_strokes,
    new_loop_state,
    prepare,
    settled,
    worker_period_rec,
)
from ..physics.state import M_ALPHA, M_PANN, M_PCAP, M_PN, M_PS, M_TORQUE, NM
from ..physics.trace_metrics import trace_metrics
from ..physics.units import BAR, DEG
from .interlocks import Interlocks
from .link import Sample
from .metric_buffer import MetricBuffer
from .orphans import can_log_prefix
from .rig import Rig, RigCommand, RigError
from .store import LeaseLostError

log = logging.getLogger(__name__)

WORKER_CHANNELS = (
    "time_s", "setpoint_deg", "angle_deg", "torque_ref_nm", "torque_nm", "pressure_ref_bar",
    "pressure_bar", "pressure_cap_bar", "pressure_annulus_bar", "supply_pressure_bar",
    "valve_command", "available_torque_nm",
)
_METRIC_CHANNELS = ("time_s", "setpoint_deg", "angle_deg", "torque_ref_nm", "torque_nm",
                    "available_torque_nm")
_COLS = [TRACE_CHANNELS.index(c) for c in WORKER_CHANNELS]
_KEEP_COLS = [TRACE_CHANNELS.index(c) for c in _METRIC_CHANNELS]
# each measured channel's column and the range its CAN signal carries (saturation)
_RANGES = [(c, TRACE_CHANNELS.index(c), lo, hi) for c, (lo, hi) in measurement_ranges().items()]
_I_T, _I_A, _I_AV = (TRACE_CHANNELS.index(c) for c in ("time_s", "angle_deg",
                                                         "available_torque_nm"))
CANCEL_POLL_S = 0.05
PROMPT_POLL_S = 0.05  # the confirmation (and the safe hold's upkeep) polled this often
MAX_REASON_CHARS = 500
LOCKSTEP_GC_THRESHOLD = 50_000  # allocations between young-generation collections
# the largest file one database value holds: SQLite's default SQLITE_MAX_LENGTH (10^9
# bytes) and PostgreSQL's 1 GB per bytea
MAX_ARTIFACT_BYTES = 1_000_000_000
CAN_LOG_NOT_STORED = "can.blf.not-stored.txt"
PRECHARGE_S = 60.0  # 1.3 L at 12 L/min takes 6.5 s (physics.md sec. 10)
WRITER_CLOSE_S = 600.0  # the trace waits this long for a restarting database
LEASE_RENEW_S = 1.0


class RunSink(Protocol):
    """What the runner needs from the run store (``valverig.worker.store.RunStore``); the
    prompt methods only for a sequence with operator prompts."""

    def renew(self, run_id: int) -> Any: ...
    def await_operator(self, run_id: int, *, step: int, message: str,
                       timeout_s: float) -> None: ...
    def prompt_confirmed(self, run_id: int) -> bool: ...
    def prompt_unanswered(self, run_id: int) -> bool: ...
    def trace_writer(self, run_id: int, channels: list[str], units: dict[str, str]) -> Any: ...
    def finish(self, run_id: int, **kw: Any) -> None: ...
    def store_artifact(self, run_id: int, kind: str, data: bytes, media_type: str) -> None: ...


class AbortError(Exception):
    def __init__(self, reason: str, status: str = "aborted"):
        super().__init__(reason)
        self.reason = reason
        self.status = status


@dataclass
class Outcome:
    status: str
    verdict: str | None
    abort_reason: str | None
    metrics: dict | None
    criteria_results: list[dict]
    samples: int
    loop_stats: dict | None
    wall_s: float
    safe_command_at: float | None = None


def worker_error(err: BaseException, what: str | None = None) -> str:
    """The abort reason of a run that failed in the worker: ``worker error: <type>: <msg>``
    (the message's first line, bounded, without NUL, which PostgreSQL text cannot hold)."""
    text = str(err).splitlines()[0] if str(err) else ""
    where = f" in {what}" if what else ""
    reason = f"worker error{where}: {type(err).__name__}: {text}".replace("\x00", "\\0")
    return reason[:MAX_REASON_CHARS]


@dataclass
class _Watch:
    """Lease renewal and cancel polling off the control loop's path."""

    sink: RunSink
    run_id: int
    cancel_check: Any
    cancel: threading.Event = field(default_factory=threading.Event)
    lost: threading.Event = field(default_factory=threading.Event)
    stop: threading.Event = field(default_factory=threading.Event)

    def run(self) -> None:
        last_renew = 0.0
        last_warned = -1e9
        while not self.stop.wait(CANCEL_POLL_S):
            now = time.monotonic()
            try:
                if now - last_renew >= LEASE_RENEW_S:
                    last_renew = now
                    r = self.sink.renew(self.run_id)
                    if not getattr(r, "ok", True):
                        self.lost.set()
                    if getattr(r, "cancel_requested", False):
                        self.cancel.set()
                if self.cancel_check is not None and self.cancel_check(self.run_id):
                    self.cancel.set()
            except Exception as err:  # a DB outage must not stop the loop; say it once
                if now - last_warned > 10.0:
                    last_warned = now
                    log.warning("lease/cancel check failed (the run goes on): %s",
                                str(err).splitlines()[0])


@dataclass
class _Run:
    """One run's working set: made by the set-up, advanced by the loop, closed by the end
    phase. Its resources stay None until opened, so the end phase closes what was opened."""

    run_id: int
    spec: RunSpec
    t_wall: float
    prep: Any = None
    inter: Interlocks | None = None
    half: float = 45.0  # half the run [deg]: the rig angle α is the opening angle minus it
    a_ref: float = 0.0  # the last setpoint as the rig angle α [rad]
    metrics: np.ndarray = field(default_factory=lambda: np.zeros(NMT))
    strokes: np.ndarray | None = None
    loop: np.ndarray = field(default_factory=lambda: np.zeros(NL))
    block: np.ndarray | None = None
    n_block: int = 0
    samples: int = 0
    saturated: dict[str, int] = field(default_factory=dict)  # samples at a signal's end
    avail_model: Any = None
    rated_torque_nm: float | None = None
    writer: Any = None
    can_log: Path | None = None
    recording: bool = False
    watch: _Watch | None = None
    watch_thread: threading.Thread | None = None
    kept: MetricBuffer | None = None
    golden: GoldenRun | None = None  # the job's golden run to compare the signature with
    commanded: bool = False  # the rig was set up for this run: it ends depressurised
    t0_unix: float | None = None
    status: str = "finished"
    reason: str | None = None
    sink: Any = None
    # the operator prompts by the control period they come before (sequence order)
    prompts: dict[int, list[PromptPoint]] = field(default_factory=dict)


class RunExecutor:
    """Runs snapshots on one :class:`~valverig.worker.rig.Rig`."""

    def __init__(self, rig: Rig, *, cancel_check: Any = None,
                 stop: threading.Event | None = None, scratch_dir: Path | None = None,
                 log_owner: str | None = None) -> None:
        self.rig = rig
        self.pacing = rig.pacing
        # the after-run metrics' samples are kept there while a run runs (None: temp dir)
        self.scratch_dir = scratch_dir
        # the worker's id in the CAN log's file name: a log its death leaves behind is then
        # matched to the run it recorded (valverig.worker.orphans)
        self.log_owner = log_owner
        self.cancel_check = cancel_check
        self.stop = stop or threading.Event()
        # the positioner setpoint last commanded [deg], held by a safe state outside a loop
        self.setpoint_deg = 0.0

    @property
    def safe_command_at(self) -> float | None:
        return self.rig.safe_command_at

    def command_safe(self, setpoint_deg: float | None = None) -> None:
        """The safe state now (DESIGN.md sec. 4): relief open, valves in float centre, the
        positioner setpoint held."""
        self.rig.safe(self.setpoint_deg if setpoint_deg is None else setpoint_deg)

    def execute(self, run_id: int, spec: RunSpec, sink: RunSink, *,
                criteria: dict | None = None, device_max_torque_nm: float | None = None,
                record_dir: Path | None = None, device_rated_torque_nm: float | None = None,
                device_simulated: bool = True, golden: GoldenRun | None = None) -> Outcome:
        """Run ``spec`` as run ``run_id``; always ends with the rig in its safe state.
        With ``golden``, the metrics include ``signature_deviation_pct`` against that run
        (before the criteria are judged).

        Never raises: whatever fails, in the set-up (:meth:`_setup`, :meth:`_open`), the loop
        (:meth:`_loop`) or after it (:meth:`_end`: the rest of the trace, the CAN log, the
        metrics and criteria), ends this run ``aborted`` with the error as its reason, the
        safe state commanded and the trace so far kept; the worker goes on to its next run."""
        run = _Run(run_id=run_id, spec=spec, t_wall=time.perf_counter(), golden=golden)
        try:
            self._setup(run, device_max_torque_nm=device_max_torque_nm,
                        device_rated_torque_nm=device_rated_torque_nm,
                        device_simulated=device_simulated)
            self._open(run, sink, record_dir or self.scratch_dir)
        except Exception as err:  # the run cannot start; the rig stays as it is, safe
            log.exception("run %s could not be set up", run_id)
            self.command_safe(setpoint_deg=self.setpoint_deg)
            run.status, run.reason = "aborted", worker_error(err)
        else:
            self._loop(run)
        return self._end(run, sink, criteria)

    def _setup(self, run: _Run, *, device_max_torque_nm: float | None,
               device_rated_torque_nm: float | None, device_simulated: bool) -> None:
        """The run's model and limits, no I/O: the prepared sequence and controllers (the
        same :func:`prepare` as offline), the interlocks, the loop's arrays."""
        spec = run.spec
        prep = run.prep = prepare(spec)
        p = prep.rec
        tc = float(p["Tc"])
        run_deg = spec.profile.run_deg if spec.profile else 90.0
        run.half = 0.5 * run_deg
        rig = spec.rig
        tau_max = float(np.max(tau_m(np.linspace(-0.5 * run_deg, 0.5 * run_deg, 181) * DEG,
                                     rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)))
        run.inter = Interlocks(rig.pressure_limit_bar,
                               tau_max * rig.cap_area_m2 * rig.pressure_limit_bar * BAR,
                               device_max_torque_nm, run_deg, prep.max_torque_nm, tc,
                               source_name="supply" if spec.strategy == "flow_control"
                               else "node")
        new_loop_state(run.loop)
        run.metrics[MT_MMAX] = prep.max_torque_nm
        run.metrics[MT_STABLE] = 1.0
        run.strokes = np.full(prep.seq.n, np.nan)
        run.block = np.full((max(1, round(0.1 / tc)), len(TRACE_CHANNELS)), np.nan)
        self.rig.reset_run_stats(tc)  # its loop timing is bounded: endurance runs are long
        # the available-torque channel, as the offline simulator computes it (same function)
        run.avail_model = spec.positioner if device_simulated else None
        run.rated_torque_nm = device_rated_torque_nm
        run.a_ref = float(p["alpha_c"])
        for pp in prep.seq.prompts:
            run.prompts.setdefault(min(pp.period(tc), prep.n_seq - 1), []).append(pp)

    def _open(self, run: _Run, sink: RunSink, directory: Path | None) -> None:
        """The run's resources, each kept in ``run`` as soon as it exists (so that
        :meth:`_end` closes exactly what was opened): the trace writer, the CAN log, the
        lease watch, the after-run metrics' buffer."""
        run.sink = sink
        run.writer = sink.trace_writer(run.run_id, list(WORKER_CHANNELS),
                                       {c: TRACE_UNITS[c] for c in WORKER_CHANNELS})
        run.can_log = self._can_log_file(run.run_id, directory, self.log_owner)
        run.recording = self.rig.start_recording(run.can_log)
        if not run.recording:
            run.can_log.unlink(missing_ok=True)
            run.can_log = None
        run.watch = _Watch(sink, run.run_id, self.cancel_check)
        run.watch_thread = threading.Thread(target=run.watch.run, name=f"lease-{run.run_id}",
                                            daemon=True)
        run.watch_thread.start()
        # the channels the trace metrics need after the run, on disk (an endurance job
        # would otherwise grow the worker by 86 MB an hour at 500 Hz)
        run.kept = MetricBuffer(len(_METRIC_CHANNELS), self.scratch_dir)

    @staticmethod
    def _flush(run: _Run, nb: int) -> None:
        """The first ``nb`` rows of the block to the trace writer and the metrics' buffer."""
        block = run.block
        assert block is not None and run.kept is not None and run.writer is not None
        block[:nb, _I_AV] = available_torque_channel(block[:nb, _I_T], block[:nb, _I_A],
                                                     run.prep.seq, run.avail_model,
                                                     run.rated_torque_nm)
        run.kept.append(block[:nb, _KEEP_COLS])
        for name, col, lo, hi in _RANGES:
            v = block[:nb, col]
            n = int(np.count_nonzero((v <= lo) | (v >= hi)))
            if n:
                run.saturated[name] = run.saturated.get(name, 0) + n
        run.writer.put({c: block[:nb, j].copy()
                        for c, j in zip(WORKER_CHANNELS, _COLS, strict=True)})

    def _loop(self, run: _Run) -> None:
        """The control loop (module doc). Leaves ``run.status`` and ``run.reason`` set; a run
        that does not finish has had the safe state commanded first."""
        spec, prep, rig = run.spec, run.prep, self.rig
        assert run.inter is not None and run.block is not None
        assert run.strokes is not None and run.watch is not None
        p = prep.rec
        half = run.half
        run_rad = float(p["run"])
        p_arr = np.array([p])
        inter, block, watch, writer = run.inter, run.block, run.watch, run.writer
        metrics, strokes, loop = run.metrics, run.strokes, run.loop
        cs = np.zeros(NC)
        o = np.zeros(NO)
        m = np.zeros(NM)
        io = np.zeros(5)
        n_block = 0
        samples = 0
        kinds = prep.seg[0]
        a_ref = run.a_ref
        old_switch = sys.getswitchinterval()
        gc_was = gc.isenabled()
        gc_thresholds = gc.get_threshold()
        try:
            if self.pacing == "realtime":
                # a thread that wants the GIL waits at most this long for the loop and
                # vice versa; lockstep keeps the default: a thread woken by a frame then runs
                # through without being preempted, which is what throughput needs
                sys.setswitchinterval(0.0001)
                gc.collect()
                gc.freeze()
                gc.disable()
            else:
                # the frames of each period are short-lived objects freed by their reference
                # counts; collecting the young generation every 700 of them cost a lockstep
                # run 8 % of its time (measured): collect seldom, over the run's own objects
                gc.freeze()
                gc.set_threshold(LOCKSTEP_GC_THRESHOLD, *gc_thresholds[1:])
            run.commanded = True  # from here on the rig may be pressurised: depressurise
            with rig.armed(run.run_id, seed=spec.options.seed,
                           setpoint_deg=a_ref / DEG + half,
                           check=lambda: self._interrupted(watch)) as s0:
                if self.pacing == "realtime":
                    rig.start_clock()
                if spec.strategy == "pressure_limitation":
                    self._precharge(prep, s0, watch)
                self._fill(m, s0, run_rad)
                controller_init(cs, m, p, m[M_TORQUE])
                run.t0_unix = time.time()
                for k in range(prep.n_ctrl):
                    if settled(k, prep.n_seq, loop):
                        break  # the settle tail after the sequence is over (as offline)
                    if k in run.prompts:
                        if n_block:  # viewers see the run up to the prompt
                            self._flush(run, n_block)
                            n_block = 0
                        self._prompts(run, run.prompts[k], angle_out_deg(a_ref, run_rad))
                    s = rig.sample()
                    if k == 0:
                        run.t0_unix = time.time()  # the sequence's t = 0
                    io[0], io[1], io[2], io[3], io[4] = (s.angle_deg, s.torque_nm, s.cap_bar,
                                                         s.annulus_bar, s.source_bar)
                    a_ref = worker_period_rec(k, p_arr, *prep.prof, *prep.seg, io, m, cs, o,
                                              loop, metrics, strokes, block, n_block)
                    rig.command(RigCommand(o[O_PREF] / BAR, o[O_I], angle_out_deg(a_ref, run_rad),
                                           _dist(o[O_DIST]), Mode.RUN))
                    reason = inter.check(
                        cap_bar=s.cap_bar, annulus_bar=s.annulus_bar, source_bar=s.source_bar,
                        torque_nm=s.torque_nm, angle_deg=s.angle_deg,
                        ramp=kinds[int(loop[0])] == 1 and k < prep.n_seq,
                        torque_error_nm=o[O_MREF] - o[O_MFEED])
                    if reason:
                        raise AbortError(reason)
                    n_block += 1
                    samples += 1
                    if n_block == block.shape[0]:
                        self._flush(run, n_block)
                        n_block = 0
                        failed = getattr(writer, "error", None)
                        if failed is not None:  # the trace cannot be kept: stop measuring
                            raise AbortError(f"trace not stored: {failed}")
                    self._interrupted(watch)
                    if watch.lost.is_set():
                        raise AbortError("lease lost: the database no longer lists this "
                                         "worker")
        except AbortError as ab:
            run.status, run.reason = ab.status, ab.reason
        except RigError as err:  # the rig's boundary commanded the safe state on the way out
            run.status, run.reason = "aborted", err.reason
        except Exception as err:
            log.exception("run %s failed", run.run_id)
            run.status, run.reason = "aborted", worker_error(err)
        finally:
            sys.setswitchinterval(old_switch)
            if self.pacing == "realtime" and gc_was:
                gc.enable()
            gc.set_threshold(*gc_thresholds)
            gc.unfreeze()
            run.n_block, run.samples, run.a_ref = n_block, samples, a_ref
            self.setpoint_deg = a_ref / DEG + half

    def _prompts(self, run: _Run, prompts: list[PromptPoint], setpoint_deg: float) -> None:
        """Operator prompts before a period (module doc): the safe hold, a wait for each
        prompt's confirmation in turn, then (pressure limitation) the node charged again.
        AbortError on a timeout, the operator's cancel, the worker's stop or a lost lease;
        RigError from the rig meanwhile."""
        rig, watch = self.rig, run.watch
        assert watch is not None and run.inter is not None
        s = rig.hold_safe(setpoint_deg)
        for pp in prompts:
            self._check_hold(run, s)
            self._wait_for_operator(run, pp)
        rig.end_hold()
        if run.spec.strategy == "pressure_limitation":
            self._precharge(run.prep, rig.sample(), watch)

    def _check_hold(self, run: _Run, s: Sample | None) -> None:
        """The worker's pressure, torque and angle interlocks on a sample of the safe hold."""
        assert run.inter is not None
        if s is None:
            return
        reason = run.inter.check(cap_bar=s.cap_bar, annulus_bar=s.annulus_bar,
                                 source_bar=s.source_bar, torque_nm=s.torque_nm,
                                 angle_deg=s.angle_deg, ramp=False, torque_error_nm=0.0)
        if reason:
            raise AbortError(reason)

    def _wait_for_operator(self, run: _Run, pp: PromptPoint) -> None:
        """One prompt: the run waits (status waiting_for_operator) until the store reports
        it confirmed. The timeout is judged on this worker's clock from the moment the wait
        was recorded; a database that does not answer meanwhile delays the confirmation,
        never the timeout."""
        watch, sink = run.watch, run.sink
        assert watch is not None and sink is not None
        sink.await_operator(run.run_id, step=pp.step, message=pp.message,
                            timeout_s=pp.timeout_s)
        log.info("run %s waits for the operator (step %d): %s", run.run_id, pp.step, pp.message)
        end = time.monotonic() + pp.timeout_s
        last_warned = -1e9
        while True:
            self._interrupted(watch)
            if watch.lost.is_set():
                raise AbortError("lease lost: the database no longer lists this worker")
            self._check_hold(run, self.rig.keep_hold())
            try:
                if sink.prompt_confirmed(run.run_id):
                    break
                if time.monotonic() >= end:
                    if sink.prompt_unanswered(run.run_id):
                        raise AbortError(f"operator prompt not confirmed within "
                                         f"{pp.timeout_s:g} s (step {pp.step}: "
                                         f"{pp.message})"[:MAX_REASON_CHARS])
                    break  # the confirmation came first
            except AbortError:
                raise
            except LeaseLostError as err:  # reaped meanwhile: the run is not ours any more
                raise AbortError(f"lease lost: {err}"[:MAX_REASON_CHARS]) from err
            except Exception as err:  # a DB outage: the rig stays in its hold; say it once
                now = time.monotonic()
                if now - last_warned > 10.0:
                    last_warned = now
                    log.warning("run %s: prompt poll failed (still waiting): %s", run.run_id,
                                str(err).splitlines()[0])
                if now >= end:  # no confirmation seen in time: the run ends, the rig safe
                    raise AbortError(f"operator prompt not confirmed within "
                                     f"{pp.timeout_s:g} s (the database did not answer: "
                                     f"{type(err).__name__})") from err
            self.stop.wait(PROMPT_POLL_S)
        log.info("run %s: prompt of step %d confirmed", run.run_id, pp.step)

    def _guarded(self, run: _Run, what: str, fn: Callable[[], Any], *,
                 aborts: bool = True) -> Any:
        """``fn()`` for one step after the loop. A failure is logged; if ``aborts``, a run
        that was finishing ends ``aborted`` with the error as its reason and the safe state
        is commanded again (the steps after this one still run)."""
        try:
            return fn()
        except Exception as err:
            log.exception("run %s: %s failed", run.run_id, what)
            if aborts:
                self.command_safe(setpoint_deg=self.setpoint_deg)
                if run.status == "finished":
                    run.status, run.reason = "aborted", worker_error(err, what)
            return None

    def _end(self, run: _Run, sink: RunSink, criteria: dict | None) -> Outcome:
        """After the loop, however it ended: the rest of the trace, the depressurise phase,
        the CAN log, the metrics, the criteria; each step guarded (:meth:`_guarded`)."""
        prep = run.prep
        if run.n_block:
            self._guarded(run, "trace", lambda: self._flush(run, run.n_block))
        depress_csv = None
        if run.commanded:
            # every run ends with a depressurise phase (pump unloaded, relief vented)
            log.debug("run %s loop done in %.2f s", run.run_id, time.perf_counter() - run.t_wall)
            depress_csv = self._guarded(run, "depressurise", lambda: self.rig.depressurise(
                self.setpoint_deg, clean=run.status == "finished"))
            log.debug("run %s depressurised at %.2f s", run.run_id,
                      time.perf_counter() - run.t_wall)
        if run.strokes is not None:
            self._guarded(run, "strokes", lambda: close_strokes(run.loop, run.strokes))
        writer_error = None
        if run.writer is not None:
            try:
                run.writer.close(timeout=WRITER_CLOSE_S)
            except Exception as err:
                writer_error = err
        if run.recording:
            self._guarded(run, "CAN log", self.rig.stop_recording, aborts=False)
        if depress_csv is not None:
            self._guarded(run, "depressurise phase", lambda: sink.store_artifact(
                run.run_id, "depressurise.csv", depress_csv.encode(), "text/csv"),
                aborts=False)
        if run.can_log is not None:
            self._guarded(run, "CAN log", lambda: self._store_can_log(sink, run.run_id,
                                                                     run.can_log),
                          aborts=False)
        # the lease stays renewed until the trace and the CAN log are stored and the metrics
        # computed (an endurance run's take a while: the reaper must not call it lost)
        met = None
        try:
            if prep is not None and run.strokes is not None:
                met = self._guarded(run, "metrics", lambda: self._metrics(run))
        finally:
            if run.kept is not None:
                self._guarded(run, "metric buffer", run.kept.close, aborts=False)
            if run.watch is not None:
                run.watch.stop.set()
            if run.watch_thread is not None:
                run.watch_thread.join(timeout=2.0)
        results: list[dict] = []
        verd = None
        if writer_error is not None and run.status == "finished":
            run.status, run.reason = "aborted", f"trace not stored: {writer_error}"
        if run.status == "finished" and criteria and met is not None:
            scored = self._guarded(run, "criteria", lambda: self._score(criteria, met))
            if scored is not None:
                results, verd = scored
        timing = self.rig.timing
        stats = timing.stats() if run.prep is not None and timing.started else None
        if stats is not None and run.t0_unix is not None:
            stats["t0_unix_s"] = run.t0_unix  # wall time of the sequence's t = 0
        if run.prep is not None and run.commanded:
            # what the run's validity is judged by, beside the timing (valverig.validity)
            stats = {**(stats or {}), "pacing": self.pacing, "samples": run.samples,
                     "saturated": run.saturated}
        if run.commanded:
            link = self.rig.stats.to_dict()
            stats = {**(stats or {}), "link": link} if stats is not None or any(
                link.values()) else stats
        return Outcome(run.status, verd, run.reason, met if run.samples else None, results,
                       run.samples, stats, time.perf_counter() - run.t_wall,
                       self.safe_command_at)

    @staticmethod
    def _metrics(run: _Run) -> dict:
        """The run's metrics: the loop's streamed ones and those of the kept trace channels."""
        met = metrics_from_arrays(run.metrics, run.strokes, run.prep.seq).to_dict()
        met.pop("time_on_stops_s", None)  # the rig does not see the actuator's stops
        if run.kept is not None and run.kept.rows:
            cols = run.kept.array()
            trace = {c: cols[:, j] for j, c in enumerate(_METRIC_CHANNELS)}
            met.update(trace_metrics(trace, run.prep.seq))
            if run.golden is not None:
                met.update(deviation_metrics(run.golden, trace,
                                             max_torque_nm=float(run.prep.max_torque_nm)))
        return met

    @staticmethod
    def _score(criteria: dict, met: dict) -> tuple[list[dict], str | None]:
        results = evaluate(Criteria.model_validate(criteria), met)
        return results, verdict(results)

    @staticmethod
    def _can_log_file(run_id: int, directory: Path | None, owner: str | None = None) -> Path:
        """The file the run's CAN log is recorded into: in ``directory`` (created if need
        be), else, if that cannot be used, in the temp directory; named after the run and
        the worker ``owner`` (:func:`valverig.worker.orphans.can_log_prefix`)."""
        for d in ((directory, None) if directory is not None else (None,)):
            try:
                if d is not None:
                    Path(d).mkdir(parents=True, exist_ok=True)
                fd, name = tempfile.mkstemp(prefix=can_log_prefix(run_id, owner),
                                            suffix=".blf", dir=d)
            except OSError as err:
                if d is None:
                    raise
                log.warning("scratch directory %s cannot be used (%s): the CAN log of run %s "
                            "is recorded in the temp directory", d, err, run_id)
                continue
            os.close(fd)
            return Path(name)
        raise AssertionError("unreachable")

    def _store_can_log(self, sink: Any, run_id: int, tmp: Path) -> None:
        """The run's CAN log as its artifact ``can.blf``. A log too large for a database
        value (more than about 16 h of run at 500 Hz: 61 MB an hour) or one the database
        refuses is not deleted: it stays on this worker's disk, and the artifact
        ``can.blf.not-stored.txt`` says why and where."""
        try:
            size = tmp.stat().st_size
            if size <= MAX_ARTIFACT_BYTES:
                sink.store_artifact(run_id, "can.blf", tmp.read_bytes(),
                                    "application/octet-stream")
                tmp.unlink(missing_ok=True)
                return
            reason = (f"{size / 1e6:.0f} MB, more than a database value holds "
                      f"({MAX_ARTIFACT_BYTES / 1e6:.0f} MB)")
        except Exception as err:  # the run's outcome is stored regardless
            reason = f"{type(err).__name__}: {err}"
        kept = tmp.with_name(f"valverig-run-{run_id}-can.blf")
        try:
            tmp.replace(kept)
        except OSError:
            kept = tmp
        log.error("CAN log of run %s not stored (%s); kept on this worker at %s", run_id,
                  reason, kept)
        note = (f"The CAN log of run {run_id} was not stored in the archive: {reason}.\n"
                f"It is kept on the worker's machine {socket.gethostname()} at {kept}.\n")
        try:
            sink.store_artifact(run_id, CAN_LOG_NOT_STORED, note.encode(), "text/plain")
        except Exception as err:
            log.error("note on run %s's CAN log not stored either: %s", run_id, err)

    def _interrupted(self, watch: _Watch) -> None:
        """Abort on the operator's cancel or the worker's stop (SIGTERM)."""
        if watch.cancel.is_set():
            raise AbortError("cancelled by the operator", status="cancelled")
        if self.stop.is_set():
            raise AbortError("worker stopped before the run ended")

    def _precharge(self, prep: Any, s0: Sample, watch: _Watch) -> None:
        """Arming (physics.md sec. 8.6): before t = 0 the node is charged to the first
        point's Pstat on the annulus, the positioner held closed; start when within 1 bar.
        A rig that is already charged (the simulated rig starts so) starts at once; its
        last sample is then the loop's first."""
        p = prep.rec
        # Pstat (eq. 4) where the valve is, as the controller will compute it at t = 0
        alpha0 = angle_in_rad(s0.angle_deg, float(p["run"]))
        tau = float(tau_m(alpha0, p["R"], p["xp"], p["yc"]))
        target_bar = mref_at(alpha0, 1.0, *prep.prof) / (tau * float(p["A_ann"])) / BAR
        pref_bar = max(target_bar - float(p["Q_pump"] / p["k_rv"]) / BAR, 0.0)
        tol_bar = float(p["revB_tol"]) / BAR
        charge = RigCommand(pref_bar, 0.0, angle_out_deg(alpha0, float(p["run"])),
                            Distributor.ANNULUS, Mode.RUN)
        end = time.monotonic() + PRECHARGE_S
        s = self.rig.sample()
        while abs(s.source_bar - target_bar) >= tol_bar:
            self._interrupted(watch)  # a real rig's charge takes seconds
            if time.monotonic() > end:
                raise AbortError(f"pre-charge failed: the node reached {s.source_bar:.1f} of "
                                 f"{target_bar:.1f} bar in {PRECHARGE_S:.0f} s")
            self.rig.command(charge)
            s = self.rig.sample()

    @staticmethod
    def _fill(m: np.ndarray, s: Sample, run: float) -> None:
        m[M_ALPHA] = angle_in_rad(s.angle_deg, run)
        m[M_TORQUE] = s.torque_nm
        m[M_PCAP] = s.cap_bar * BAR
        m[M_PANN] = s.annulus_bar * BAR
        m[M_PS] = s.source_bar * BAR
        m[M_PN] = s.source_bar * BAR



def _dist(v: float) -> Distributor:
    if v > 0.5:
        return Distributor.ANNULUS
    if v < -0.5:
        return Distributor.CAP
    return Distributor.FLOAT


__all__ = ["WORKER_CHANNELS", "AbortError", "Outcome", "RunExecutor"]
