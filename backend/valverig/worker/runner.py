"""Executing one run over CAN: the snapshot's sequence, the torque controller of the physics
package (the same compiled ``control_period`` the offline simulator calls), interlocks, the
trace, criteria, and a safe end however the run ends.

Per control period k (t_k = k Tc): wait for sample k from the rig (lockstep: the next frame;
realtime: the absolute deadline), check the interlocks, run ``control_period``, send the
command frame, buffer the trace row. The trace goes to a writer thread in blocks of at most
0.1 s, so a slow database never stalls the loop. After the sequence: a depressurise phase
(pump unloaded, relief vented), then the criteria and the verdict.

The loop runs ``prep.n_ctrl`` periods at most: the sequence's and, after a sequence ending
with a ramp, the settle tail of ``valverig.physics.simulate`` (the last setpoint held until the
last stroke has arrived, at most 2 s), stopping on the same condition as the offline loop.
"""

from __future__ import annotations

import gc
import logging
import os
import queue
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import can
import numpy as np

from ..bus.codec import Distributor, Mode
from ..criteria import Criteria, evaluate, verdict
from ..physics.controllers.base import controller_init, mref_at
from ..physics.controllers.common import NC, NO, O_DIST, O_I, O_MFEED, O_MREF, O_PREF
from ..physics.kinematics import tau_m
from ..physics.metrics import MT_MMAX, MT_STABLE, NMT, metrics_from_arrays
from ..physics.sensors import angle_in_rad, angle_out_deg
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
from .link import RigLink, Sample
from .loop_timing import LoopTiming
from .metric_buffer import MetricBuffer

log = logging.getLogger(__name__)

WORKER_CHANNELS = (
    "time_s", "setpoint_deg", "angle_deg", "torque_ref_nm", "torque_nm", "pressure_ref_bar",
    "pressure_bar", "pressure_cap_bar", "pressure_annulus_bar", "supply_pressure_bar",
    "valve_command", "available_torque_nm",
)
_METRIC_CHANNELS = ("time_s", "setpoint_deg", "angle_deg", "torque_ref_nm", "torque_nm",
                    "available_torque_nm")
_COLS = [TRACE_CHANNELS.index(c) for c in WORKER_CHANNELS]
LOCKSTEP_TIMEOUT_S = 2.0  # lockstep (tests, scripts): no sample for this long is stale
LOCKSTEP_MISS_S = 0.25  # lockstep: a sample not here by then was lost (slow ones are waited for)
MAX_COUNTER_JUMP = 50
REALTIME_STALE_S = 0.2  # no new sample for this long in real time: stale
DEPRESSURISE_S = 2.0
DEPRESSURISED_BAR = 2.0
CANCEL_POLL_S = 0.05
FIRST_SAMPLE_S = 20.0
# the largest file one database value holds: SQLite's default SQLITE_MAX_LENGTH (10^9
# bytes) and PostgreSQL's 1 GB per bytea
MAX_ARTIFACT_BYTES = 1_000_000_000
CAN_LOG_NOT_STORED = "can.blf.not-stored.txt"
PRECHARGE_S = 60.0  # 1.3 L at 12 L/min takes 6.5 s (physics.md sec. 10)
WRITER_CLOSE_S = 600.0  # the trace waits this long for a restarting database
LEASE_RENEW_S = 1.0


class RunSink(Protocol):
    """What the runner needs from the run store (``valverig.worker.store.RunStore``)."""

    def renew(self, run_id: int) -> Any: ...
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


class RunExecutor:
    """Runs snapshots on one rig through ``link``; ``node`` is the simulated rig, if any."""

    def __init__(self, link: RigLink, *, pacing: str = "lockstep", node: Any = None,
                 cancel_check: Any = None, stop: threading.Event | None = None,
                 scratch_dir: Path | None = None) -> None:
        if pacing not in ("lockstep", "realtime"):
            raise ValueError("pacing must be lockstep or realtime")
        self.link = link
        # the after-run metrics' samples are kept there while a run runs (None: temp dir)
        self.scratch_dir = scratch_dir
        self.pacing = pacing
        self.node = node
        self.cancel_check = cancel_check
        self.stop = stop or threading.Event()
        self.safe_command_at: float | None = None

    # the rig's safe state --------------------------------------------------------------------
    def command_safe(self, mode: Mode = Mode.SAFE, setpoint_deg: float = 0.0) -> None:
        """Safe state first (DESIGN.md sec. 4): relief open, valves in float centre, the
        positioner setpoint held."""
        msg = self.link.codec.command(pressure_ref_bar=0.0, valve_command=0.0,
                                      positioner_setpoint_deg=setpoint_deg,
                                      distributor=int(Distributor.FLOAT), mode=int(mode),
                                      counter=0)
        try:
            self.link.send(msg)
        except Exception as err:
            log.error("safe-state command failed: %s", err)
        if self.safe_command_at is None:
            self.safe_command_at = time.time()

    def _sample_coming(self, expect: int) -> bool:
        """Lockstep with the simulated node in this process: whether sample ``expect`` is
        still to come (not made yet, or made and sent) rather than lost on the bus. A thread
        stalled for a quarter of a second (a long garbage collection, a starved CPU) must
        not turn into a lost sample: the run would then differ from ``valverig simulate``.
        Without the node (another process, real hardware), a late sample counts as lost."""
        node = self.node
        if node is None or not hasattr(node, "last_made_sample"):
            return False
        made = node.last_made_sample
        if made is None:
            return True  # nothing made since the run was loaded
        ahead = (expect - made) & 0xFFFF
        if 0 < ahead < 0x8000:
            return True  # not made yet
        dropped = node.last_dropped_sample
        return dropped is None or (dropped - expect) & 0xFFFF != 0

    def _wait_sample(self, expect: int, deadline: float | None) -> Sample:
        """Sample ``expect`` (lockstep) or the newest one by ``deadline`` (realtime)."""
        q = self.link.samples
        if self.pacing == "lockstep":
            # block on the queue: a thread woken by the frame costs ~10 us here, while
            # polling (even yielding) makes the bus threads wait for the GIL
            start = time.monotonic()
            end = start + LOCKSTEP_MISS_S
            while True:
                now = time.monotonic()
                left = end - now
                if left <= 0:
                    if self._sample_coming(expect) and now - start < LOCKSTEP_TIMEOUT_S:
                        end = now + LOCKSTEP_MISS_S  # late, not lost: a lockstep run waits
                        continue
                    raise _NoSampleError
                try:
                    s = q.get(timeout=left)
                except queue.Empty:
                    continue  # late or lost: decided above
                d = (s.counter - expect) & 0xFFFF
                if d == 0:
                    return s
                if d < 0x8000:
                    if d <= MAX_COUNTER_JUMP:  # frames before it were lost on the bus
                        return s
                    raise AbortError(f"stale measurements: sample counter jumped from {expect} "
                                     f"to {s.counter}")
                # an older sample arriving late: already replaced, skip it
        # realtime: sleep to the deadline, then take the newest sample. Neither spinning nor
        # yielding before it helps here: measured on this project's 2-vCPU virtual machines
        # both make it worse (a busy core is throttled by the host; a yielding loop takes
        # the GIL from the bus threads), while the phase alignment of the deadlines
        # (:meth:`_phase_to_rig`) keeps the other threads away from the loop's wake-up.
        assert deadline is not None
        left = deadline - time.monotonic()
        if left > 0:
            time.sleep(left)
        newest = None
        while True:
            try:
                newest = q.get_nowait()
            except queue.Empty:
                break
        if newest is None:
            raise _NoSampleError
        return newest

    def execute(self, run_id: int, spec: RunSpec, sink: RunSink, *,
                criteria: dict | None = None, device_max_torque_nm: float | None = None,
                record_dir: Path | None = None, device_rated_torque_nm: float | None = None,
                device_simulated: bool = True) -> Outcome:
        """Run ``spec`` as run ``run_id``; always ends with the rig in its safe state."""
        t_wall = time.perf_counter()
        self.safe_command_at = None
        prep = prepare(spec)
        p = prep.rec
        tc = float(p["Tc"])
        run_deg = spec.profile.run_deg if spec.profile else 90.0
        half = 0.5 * run_deg
        run_rad = float(p["run"])
        p_arr = np.array([p])
        rig = spec.rig
        tau_max = float(np.max(tau_m(np.linspace(-0.5 * run_deg, 0.5 * run_deg, 181) * DEG,
                                     rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)))
        inter = Interlocks(rig.pressure_limit_bar,
                           tau_max * rig.cap_area_m2 * rig.pressure_limit_bar * BAR,
                           device_max_torque_nm, run_deg, prep.max_torque_nm, tc,
                           source_name="supply" if spec.strategy == "flow_control" else "node")
        channels = list(WORKER_CHANNELS)
        units = {c: TRACE_UNITS[c] for c in channels}
        writer = sink.trace_writer(run_id, channels, units)
        tmp = self._can_log_file(run_id, record_dir or self.scratch_dir)
        self.link.drain()
        self.link.start_recording(tmp)
        watch = _Watch(sink, run_id, self.cancel_check)
        wthread = threading.Thread(target=watch.run, name=f"lease-{run_id}", daemon=True)
        wthread.start()
        cs = np.zeros(NC)
        o = np.zeros(NO)
        m = np.zeros(NM)
        io = np.zeros(5)
        loop = np.zeros(NL)
        new_loop_state(loop)
        metrics = np.zeros(NMT)
        metrics[MT_MMAX] = prep.max_torque_nm
        metrics[MT_STABLE] = 1.0
        strokes = np.full(prep.seq.n, np.nan)
        block = np.full((max(1, round(0.1 / tc)), len(TRACE_CHANNELS)), np.nan)
        n_block = 0
        samples = 0
        timing = LoopTiming(tc)  # bounded: an endurance run's periods are many
        # the available-torque channel, as the offline simulator computes it (same function)
        avail_model = spec.positioner if device_simulated else None
        i_t, i_a, i_av = (TRACE_CHANNELS.index(c) for c in ("time_s", "angle_deg",
                                                            "available_torque_nm"))
        # the channels the trace metrics need after the run, on disk (an endurance job
        # would otherwise grow the worker by 86 MB an hour at 500 Hz)
        kept = MetricBuffer(len(_METRIC_CHANNELS), self.scratch_dir)
        keep_cols = [TRACE_CHANNELS.index(c) for c in _METRIC_CHANNELS]

        def flush(nb: int) -> None:
            block[:nb, i_av] = available_torque_channel(block[:nb, i_t], block[:nb, i_a],
                                                        prep.seq, avail_model,
                                                        device_rated_torque_nm)
            kept.append(block[:nb, keep_cols])
            writer.put({c: block[:nb, j].copy() for c, j in zip(channels, _COLS, strict=True)})

        status = "finished"
        reason: str | None = None
        kinds = prep.seg[0]
        a_ref = float(p["alpha_c"])
        self._last_counter = 0
        self._counter_at = time.monotonic()  # when the sample counter last moved
        t0_unix: float | None = None
        old_switch = sys.getswitchinterval()
        gc_was = gc.isenabled()
        try:
            if self.pacing == "realtime":
                # a thread that wants the GIL waits at most this long for the loop and
                # vice versa; lockstep keeps the default: a thread woken by a frame then runs
                # through without being preempted, which is what throughput needs
                sys.setswitchinterval(0.0001)
            if self.pacing == "realtime":
                gc.collect()
                gc.freeze()
                gc.disable()
            if self.node is not None:
                self.node.load(spec)
            s0 = self._first(prep)
            if spec.strategy == "pressure_limitation":
                s0 = self._precharge(prep, s0)
            last = s0
            last_rx = time.monotonic()
            self._fill(m, s0, run_rad)
            controller_init(cs, m, p, m[M_TORQUE])
            t0 = time.monotonic()
            if self.pacing == "realtime":
                t0 = self._phase_to_rig(t0, tc)
            t0_unix = time.time() + (t0 - time.monotonic())
            self._counter_at = max(t0, time.monotonic())
            for k in range(prep.n_ctrl):
                if settled(k, prep.n_seq, loop):
                    break  # the settle tail after the sequence is over (as offline)
                deadline = t0 + k * tc
                try:
                    s = self._wait_sample(k + 1, deadline)
                    last_rx = time.monotonic()
                except _NoSampleError:
                    # realtime: the rig's clock and ours drift, a period may bring no frame;
                    # lockstep: the frame was lost on the bus. Go on with the last sample.
                    s = last
                    quiet = time.monotonic() - last_rx
                    if self.pacing == "lockstep" and quiet >= LOCKSTEP_TIMEOUT_S:
                        raise AbortError("stale measurements: no sample from the rig for "
                                         f"{quiet * 1e3:.0f} ms") from None
                if self.pacing == "realtime":
                    timing.tick(time.monotonic())
                    now = time.monotonic()
                    if (s.counter - self._last_counter) & 0xFFFF == 0:
                        # wall time, not periods: a loop catching up after an overrun runs
                        # many periods at once, each finding the same sample
                        quiet = now - self._counter_at
                        if quiet >= REALTIME_STALE_S:
                            raise AbortError(
                                "stale measurements: no new sample from the rig for "
                                f"{quiet * 1e3:.0f} ms (counter {s.counter})")
                    else:
                        self._counter_at = now
                self._last_counter = s.counter
                last = s
                self._check_link()
                io[0], io[1], io[2], io[3], io[4] = (s.angle_deg, s.torque_nm, s.cap_bar,
                                                     s.annulus_bar, s.source_bar)
                a_ref = worker_period_rec(k, p_arr, *prep.prof, *prep.seg, io, m, cs, o, loop,
                                          metrics, strokes, block, n_block)
                setpoint_deg = angle_out_deg(a_ref, run_rad)
                self.link.send(self.link.codec.command(
                    pressure_ref_bar=o[O_PREF] / BAR, valve_command=o[O_I],
                    positioner_setpoint_deg=setpoint_deg,
                    distributor=_dist(o[O_DIST]), mode=int(Mode.RUN), counter=k))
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
                    flush(n_block)
                    n_block = 0
                    failed = getattr(writer, "error", None)
                    if failed is not None:  # the trace cannot be kept: stop measuring
                        raise AbortError(f"trace not stored: {failed}")
                if watch.cancel.is_set():
                    raise AbortError("cancelled by the operator", status="cancelled")
                if self.stop.is_set():
                    raise AbortError("worker stopped before the run ended")
                if watch.lost.is_set():
                    raise AbortError("lease lost: the database no longer lists this worker")
        except AbortError as ab:
            self.command_safe(setpoint_deg=a_ref / DEG + half)
            status, reason = ab.status, ab.reason
        except can.CanError as err:  # a command frame could not be sent
            self.link.bus_error = err
            self.command_safe(setpoint_deg=a_ref / DEG + half)
            status, reason = "aborted", f"bus fault: {err}"
        except Exception as err:
            self.command_safe(setpoint_deg=a_ref / DEG + half)
            log.exception("run %s failed", run_id)
            status, reason = "aborted", f"worker error: {type(err).__name__}: {err}"
        finally:
            sys.setswitchinterval(old_switch)
            if self.pacing == "realtime":
                if gc_was:
                    gc.enable()
                gc.unfreeze()
        if n_block:
            flush(n_block)
        # every run ends with a depressurise phase (pump unloaded, relief vented)
        log.debug("run %s loop done in %.2f s", run_id, time.perf_counter() - t_wall)
        depress_csv = self._depressurise(a_ref / DEG + half, status == "finished")
        log.debug("run %s depressurised at %.2f s", run_id, time.perf_counter() - t_wall)
        close_strokes(loop, strokes)
        writer_error = None
        try:
            writer.close(timeout=WRITER_CLOSE_S)
        except Exception as err:
            writer_error = err
        self.link.stop_recording()
        try:
            sink.store_artifact(run_id, "depressurise.csv", depress_csv.encode(), "text/csv")
        except Exception as err:
            log.error("depressurise phase of run %s not stored: %s", run_id, err)
        self._store_can_log(sink, run_id, tmp)
        # the lease stays renewed until the trace and the CAN log are stored and the metrics
        # computed (an endurance run's take a while: the reaper must not call it lost)
        met = metrics_from_arrays(metrics, strokes, prep.seq).to_dict()
        met.pop("time_on_stops_s", None)  # the rig does not see the actuator's stops
        try:
            if kept.rows:
                cols = kept.array()
                met.update(trace_metrics({c: cols[:, j]
                                          for j, c in enumerate(_METRIC_CHANNELS)}, prep.seq))
                del cols
        finally:
            kept.close()
            watch.stop.set()
            wthread.join(timeout=2.0)
        results: list[dict] = []
        verd = None
        if writer_error is not None and status == "finished":
            status, reason = "aborted", f"trace not stored: {writer_error}"
        if status == "finished" and criteria:
            results = evaluate(Criteria.model_validate(criteria), met)
            verd = verdict(results)
        stats = timing.stats() if timing.started else None
        if stats is not None and t0_unix is not None:
            stats["t0_unix_s"] = t0_unix  # wall time of the sequence's t = 0
        return Outcome(status, verd, reason, met if samples else None, results, samples, stats,
                       time.perf_counter() - t_wall, self.safe_command_at)

    @staticmethod
    def _can_log_file(run_id: int, directory: Path | None) -> Path:
        """The file the run's CAN log is recorded into: in ``directory`` (created if need
        be), else, if that cannot be used, in the temp directory."""
        for d in ((directory, None) if directory is not None else (None,)):
            try:
                if d is not None:
                    Path(d).mkdir(parents=True, exist_ok=True)
                fd, name = tempfile.mkstemp(prefix=f"valverig-run-{run_id}-", suffix=".blf",
                                            dir=d)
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

    def _phase_to_rig(self, now: float, tc: float) -> float:
        """The loop's first deadline, half a period after the rig's samples arrive: each
        period then finds a fresh sample waiting, and the bus and rig threads have done
        their work for it before the loop wakes (no contention at the loop's deadline)."""
        end = now + 0.05
        rx = self.link.last_sample_s
        while rx <= now - 2 * tc and time.monotonic() < end:  # wait for a current sample
            time.sleep(tc / 4)
            rx = self.link.last_sample_s
        t0 = rx + 0.5 * tc
        while t0 < time.monotonic() + 0.1 * tc:
            t0 += tc
        return t0

    def _precharge(self, prep, s0: Sample) -> Sample:
        """Arming (physics.md sec. 8.6): before t = 0 the node is charged to the first
        point's Pstat on the annulus, the positioner held closed; start when within 1 bar.
        A rig that is already charged (the simulated rig starts so) starts at once."""
        p = prep.rec
        # Pstat (eq. 4) where the valve is, as the controller will compute it at t = 0
        alpha0 = angle_in_rad(s0.angle_deg, float(p["run"]))
        tau = float(tau_m(alpha0, p["R"], p["xp"], p["yc"]))
        target_bar = mref_at(alpha0, 1.0, *prep.prof) / (tau * float(p["A_ann"])) / BAR
        pref_bar = max(target_bar - float(p["Q_pump"] / p["k_rv"]) / BAR, 0.0)
        tol_bar = float(p["revB_tol"]) / BAR
        setpoint = angle_out_deg(alpha0, float(p["run"]))
        end = time.monotonic() + PRECHARGE_S
        s, k = s0, 0
        while abs(s.source_bar - target_bar) >= tol_bar:
            if time.monotonic() > end:
                raise AbortError(f"pre-charge failed: the node reached {s.source_bar:.1f} of "
                                 f"{target_bar:.1f} bar in {PRECHARGE_S:.0f} s")
            self.link.send(self.link.codec.command(
                pressure_ref_bar=pref_bar, valve_command=0.0, positioner_setpoint_deg=setpoint,
                distributor=int(Distributor.ANNULUS), mode=int(Mode.RUN), counter=k))
            k += 1
            try:
                s = self.link.samples.get(timeout=0.1)
            except queue.Empty:
                continue
            if self.pacing == "realtime":
                time.sleep(float(p["Tc"]))
        return s

    def _first(self, prep) -> Sample:
        """The arming sample (counter 0): the rig at rest, pre-charged (physics.md sec. 8.6)."""
        try:
            return self._wait_first()
        except queue.Empty:
            raise AbortError("stale measurements: the rig sends no samples") from None

    def _wait_first(self) -> Sample:
        # arming: a real rig answers at once; a simulated one may compile its plant first
        end = time.monotonic() + FIRST_SAMPLE_S
        while True:
            s = self.link.samples.get(timeout=max(0.0, end - time.monotonic()))
            if s.counter == 0:
                return s

    def _check_link(self) -> None:
        hw = self.link.interlock
        if hw:
            raise AbortError(hw)
        if self.link.bus_error is not None:
            raise AbortError(f"bus fault: {self.link.bus_error}")

    @staticmethod
    def _fill(m: np.ndarray, s: Sample, run: float) -> None:
        m[M_ALPHA] = angle_in_rad(s.angle_deg, run)
        m[M_TORQUE] = s.torque_nm
        m[M_PCAP] = s.cap_bar * BAR
        m[M_PANN] = s.annulus_bar * BAR
        m[M_PS] = s.source_bar * BAR
        m[M_PN] = s.source_bar * BAR

    def _depressurise(self, setpoint_deg: float, clean: bool) -> str:
        """Vent the rig: depressurise mode until the pressures are low (or a time limit).
        Returns the phase's own trace as CSV (it is not part of the sequence's trace)."""
        end = time.monotonic() + DEPRESSURISE_S
        t0 = time.monotonic()
        k = 0
        mode = Mode.DEPRESSURISE if clean else Mode.SAFE
        rows = ["time_s,angle_deg,pressure_cap_bar,pressure_annulus_bar,source_pressure_bar"]
        while time.monotonic() < end:
            try:
                self.link.send(self.link.codec.command(
                    pressure_ref_bar=0.0, valve_command=0.0,
                    positioner_setpoint_deg=setpoint_deg,
                    distributor=int(Distributor.FLOAT), mode=int(mode), counter=k))
            except Exception as err:  # keep trying until the time limit
                if k == 0:
                    log.error("depressurise command failed: %s", err)
            k += 1
            try:
                s = self.link.samples.get(timeout=0.05)
            except queue.Empty:
                continue
            rows.append(f"{time.monotonic() - t0:.4f},{s.angle_deg:.4f},{s.cap_bar:.2f},"
                        f"{s.annulus_bar:.2f},{s.source_bar:.2f}")
            if max(s.cap_bar, s.annulus_bar, s.source_bar) < DEPRESSURISED_BAR:
                break
            if self.pacing == "realtime":
                time.sleep(0.01)
        return "\n".join(rows) + "\n"


class _NoSampleError(Exception):
    pass


def _dist(v: float) -> int:
    if v > 0.5:
        return int(Distributor.ANNULUS)
    if v < -0.5:
        return int(Distributor.CAP)
    return int(Distributor.FLOAT)


__all__ = ["WORKER_CHANNELS", "AbortError", "Outcome", "RunExecutor"]
