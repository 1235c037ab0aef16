"""The rig as the control loop sees it: one boundary, whatever is behind it.

    Rig                 the template (python-can's ``BusABC`` style): the public methods own
     |                  the protocol's command counter, the pairing of commands and samples,
     |                  staleness and timing checks, the safe state and the depressurise
     |                  phase; a backend overrides only the small ``_send_frame`` /
     |                  ``_recv_sample`` part
     +-- CanRig         the rig's CAN protocol (``rig.dbc``) over any python-can bus: real
                        I/O, a ``valverig rig-node`` process on ``udp_multicast`` or
                        ``vcan``, or a simulated node started beside it on the in-process
                        ``virtual`` bus (the same frames in every case)

A run goes::

    with rig.armed(run_id, seed=1) as first:   # the arming sample; safe state on any exit
        while ...:                             # one control period:
            sample = rig.sample()              #   its measurement
            rig.command(command)               #   its command
        rig.hold_safe(setpoint_deg)            # an operator prompt: the safe hold,
        while waiting: rig.keep_hold()         #   kept while the operator is asked,
        rig.end_hold()                         #   then the periods go on
    rig.depressurise(setpoint_deg)             # the end of every run

The **safe hold** of an operator prompt has the hydraulic outputs of the safe state (pressure
reference 0: the relief valve fully open; valve command 0 and the distributor in its float
centre: both chambers to tank) and the positioner setpoint held, but it is commanded in the
``RUN`` mode, so the rig stays armed for the run (the safe state latches until the rig is
armed again). Its watchdog goes on judging the worker: the worker heartbeat (10 Hz) and, in
real time, the hold command repeated every :data:`HOLD_RESEND_S`. In lockstep the rig
advances one period per command: it advances one period under the hold command, then stands
still until the run goes on.

:meth:`Rig.sample` is the current period's measurement: until a command ends the period,
asking again gives the same sample. **Lockstep** (the rig advances one control period per
command): the sample answering the last command is waited for; a command or a sample lost
on the transport costs a *resend* (the same command with the ``Resend`` bit: the rig sends
that period's sample again and does not advance), never the run, so a lockstep run over a
lossy transport gives the same numbers as over a perfect one. **Real time** (the rig samples
on its own clock): the loop sleeps to the period's absolute deadline and takes the newest
sample.

The errors form a small tree::

    RigError (RuntimeError)
     +-- RigLostError (+ TimeoutError)     no sample (lockstep: no frame) for RIG_LOST_S
     +-- RigInterlockError                 the rig's status forbids running: e-stop, guard
     |                                     door, its watchdog, a fault, a protocol fault
     +-- RigRestartedError                 the rig lost its arming mid-run (a restart)
     +-- RigBusError (+ OSError)           a frame could not be sent (can.CanError wrapped)
     +-- RigProtocolError (+ ValueError)   a sample counter that jumped past what loss explains
"""

from __future__ import annotations

import logging
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import can

from ..bus.codec import Distributor, Mode
from .link import RigLink, Sample
from .loop_timing import LoopTiming

log = logging.getLogger(__name__)

RIG_LOST_S = 0.2  # real time: no sample for this long, the rig is lost (its watchdog: 0.3 s)
# lockstep: no frame of the rig at all for this long (a simulated rig on a busy machine is
# slow, not lost: its status frames still come), or frames but not the sample waited for
LOCKSTEP_LOST_S = 1.0
LOCKSTEP_STALE_S = 2.0
ARM_S = 20.0  # arming: a simulated rig may load and compile its plant first
RIG_HEARD_S = 1.0  # between runs: a rig silent this long is not there (it sends 10 frames/s)
ARM_FAULT_S = 1.0  # arming: a fault the rig reports this long after the request is its answer
RESEND_FIRST_S = 0.002  # lockstep: a sample not here by then is asked for again
RESEND_MAX_S = 0.01  # and again at least this often (a resend costs one frame)
OWN_STALL_S = 0.05  # a gap in our own waiting this long is our stall (a GC), not the rig's
HOLD_RESEND_S = 0.05  # real time: the safe hold's command again this often
DEPRESSURISE_S = 2.0
DEPRESSURISED_BAR = 2.0


class RigError(RuntimeError):
    """The rig cannot go on with the run; ``reason`` says why, in words."""

    @property
    def reason(self) -> str:
        return str(self)


class RigLostError(RigError, TimeoutError):
    pass


class RigInterlockError(RigError):
    pass


class RigRestartedError(RigError):
    pass


class RigBusError(RigError, OSError):
    pass


class RigProtocolError(RigError, ValueError):
    pass


@dataclass(frozen=True)
class RigCommand:
    """One control period's command, in the units of the rig's protocol."""

    pressure_ref_bar: float
    valve_command: float
    positioner_setpoint_deg: float
    distributor: Distributor = Distributor.FLOAT
    mode: Mode = Mode.RUN



@dataclass
class LinkStats:
    """What the transport cost a run (stored with its loop statistics)."""

    resends: int = 0
    late_samples: int = 0  # real time: periods that found no new sample
    skipped_samples: int = 0  # samples older than the one waited for (duplicates, late)
    jumped_samples: int = 0  # samples lost before the one taken

    def to_dict(self) -> dict[str, int]:
        return {"resends": self.resends, "late_samples": self.late_samples,
                "skipped_samples": self.skipped_samples, "jumped_samples": self.jumped_samples}


@dataclass
class _RunState:
    run_id: int
    seed: int
    expect: int = 1  # lockstep: the sample counter the next sample() waits for
    current: Sample | None = None  # the period's sample, until a command ends the period
    last: Sample | None = None
    last_command: tuple[RigCommand, int] | None = None  # and its counter
    last_sample_at: float = field(default_factory=time.monotonic)
    deadline: float | None = None
    armed_at: float | None = None  # when its arming sample came
    hold_sent_at: float = 0.0  # real time: when the safe hold's command was last sent


class Rig(ABC):
    """The template: what every rig does the same way (module doc)."""

    def __init__(self, *, pacing: str, period_s: float = 0.002) -> None:
        if pacing not in ("lockstep", "realtime"):
            raise ValueError("pacing must be lockstep or realtime")
        self.pacing = pacing
        self.period_s = period_s
        self.stats = LinkStats()
        self.timing = LoopTiming(period_s)
        self.safe_command_at: float | None = None
        self._run: _RunState | None = None
        self._safe_setpoint_deg = 0.0
        # the command counter runs on across runs: the rig checks its succession in lockstep
        # (the first command after arming may have any value)
        self._counter = 0
        self._arm_counter = 0

    # the backend's part ---------------------------------------------------------------------
    @abstractmethod
    def _send_command(self, command: RigCommand, counter: int, resend: bool) -> None:
        """Put one command on the transport."""

    @abstractmethod
    def _send_arm(self, run_id: int, seed: int, counter: int) -> None:
        """Ask the rig to arm for ``run_id`` (``counter`` numbers the arming: the same
        counter again asks for its samples again)."""

    @abstractmethod
    def _recv_sample(self, timeout: float) -> Sample | None:
        """The next complete sample, or None after ``timeout``."""

    @abstractmethod
    def _drain(self) -> None:
        """Forget samples received so far."""

    @abstractmethod
    def _last_frame_at(self) -> float:
        """When any frame of the rig last arrived (monotonic)."""

    @abstractmethod
    def _last_heard_at(self) -> float:
        """When the rig's latest status or heartbeat arrived (monotonic; 0: never)."""

    @abstractmethod
    def _check_status(self, run_id: int | None, *, interlocks: bool = True) -> None:
        """Raise RigInterlockError / RigRestartedError / RigBusError from what the rig and
        the transport report (``interlocks``: the rig's status too)."""

    def start_recording(self, path: Path) -> bool:
        """Record the run's traffic into ``path``; False: this rig keeps no such log."""
        return False

    def stop_recording(self) -> int:
        """Close the recording; returns how many frames it holds."""
        return 0

    def close(self) -> None:  # noqa: B027 - a backend with nothing to close keeps this
        """Release the transport."""

    def _hold(self) -> None:  # noqa: B027 - a backend that reads on demand anyway keeps this
        """A run begins: the loop's thread reads the transport itself from now on."""

    def _release(self) -> None:  # noqa: B027
        """The run's loop is over."""

    # the public part ------------------------------------------------------------------------
    def reset_run_stats(self, period_s: float) -> None:
        self.period_s = period_s
        self.stats = LinkStats()
        self.timing = LoopTiming(period_s)
        self.safe_command_at = None

    @contextmanager
    def armed(self, run_id: int, *, seed: int = 1, setpoint_deg: float = 0.0,
              check: Callable[[], None] | None = None) -> Iterator[Sample]:
        """Arm the rig for a run and give its arming sample (counter 0). Leaving the block, the
        rig is made safe whatever happened: the safe state first when the block raises; the
        depressurise mode (vented, the safe end of a run) when it ends normally. The caller
        then runs the depressurise phase (:meth:`depressurise`)."""
        self._safe_setpoint_deg = setpoint_deg
        self._hold()
        try:
            yield self.arm(run_id, seed=seed, check=check)
        except BaseException:
            self.safe(self._safe_setpoint_deg)
            raise
        else:
            self.safe(self._safe_setpoint_deg, mode=Mode.DEPRESSURISE)
        finally:
            self._run = None
            self._release()

    def heard(self, within_s: float = RIG_HEARD_S) -> bool:
        """Whether the rig spoke (a status or heartbeat frame) within ``within_s``: a worker
        claims a run only from a rig it hears, so that a node still starting (or restarting)
        leaves the run waiting in the queue instead of aborting it for want of an arming."""
        return time.monotonic() - self._last_heard_at() < within_s

    def hold_setpoint(self, setpoint_deg: float) -> None:
        """The positioner setpoint the safe state holds if the run ends now."""
        self._safe_setpoint_deg = setpoint_deg

    def arm(self, run_id: int, *, seed: int = 1,
            check: Callable[[], None] | None = None) -> Sample:
        """Ask the rig to arm for ``run_id`` and wait for its arming sample (counter 0).
        ``check`` is called while waiting (it may raise: an operator's cancel)."""
        self._drain()
        self._run = run = _RunState(run_id, seed)
        self._send_arm_frame(run)
        start = time.monotonic()
        end = start + ARM_S
        next_ask = start + 1.0
        while time.monotonic() < end:
            s = self._recv_sample(0.05)
            if s is not None and s.counter == 0:
                run.last_sample_at = run.armed_at = time.monotonic()
                # the newest measurement: a real-time first period that finds nothing newer
                # (a loaded host, a slow node) counts it late and takes this one
                run.last = s
                return s
            # a status read before the arming may still be the previous run's (a tripped
            # watchdog): a fault counts once the rig had time to answer
            try:
                self._check_status(None, interlocks=time.monotonic() - start >= ARM_FAULT_S)
            except RigInterlockError as err:
                raise RigInterlockError(f"the rig could not arm for run {run_id}: {err} (the "
                                        "rig node's console says why)") from err
            if check is not None:
                check()
            if time.monotonic() >= next_ask:  # the arming frame or its answer lost
                self._send_arm_frame(run, again=True)
                next_ask = time.monotonic() + 1.0
        raise RigLostError(f"rig lost: it did not arm for run {run_id} within {ARM_S:.0f} s "
                           "(no arming sample)")

    def sample(self) -> Sample:
        """The current period's measurement (module doc)."""
        run = self._require_run()
        if run.current is not None:
            return run.current
        self._check_status(run.run_id)
        if self.pacing == "lockstep":
            s = self._lockstep_sample(run)
        else:
            s = self._realtime_sample(run)
        run.current = run.last = s
        return s

    def command(self, command: RigCommand) -> None:
        """The current period's command: it ends the period (lockstep: the rig advances)."""
        run = self._require_run()
        self.hold_setpoint(command.positioner_setpoint_deg)
        self._send(command, self._counter, resend=False)
        run.last_command = (command, self._counter)
        self._counter = (self._counter + 1) & 0xFF
        run.current = None

    def hold_safe(self, setpoint_deg: float) -> Sample:
        """An operator prompt: command the safe hold (module doc) now; the rig's sample under
        it (lockstep: the one answering it; real time: the newest)."""
        run = self._require_run()
        if self.pacing == "lockstep":
            self.sample()  # the period's sample: the hold is this period's command
        self.command(RigCommand(0.0, 0.0, setpoint_deg, Distributor.FLOAT, Mode.RUN))
        if self.pacing == "lockstep":
            return self.sample()
        self.timing.pause()
        run.hold_sent_at = time.monotonic()
        end = run.hold_sent_at + RIG_LOST_S
        while time.monotonic() < end:
            s = self._recv_sample(0.01)
            if s is not None:
                run.last, run.last_sample_at = s, time.monotonic()
                return s
        self._check_status(run.run_id)
        raise RigLostError(f"rig lost: no sample from the rig for {RIG_LOST_S * 1e3:.0f} ms "
                           "in the safe hold")

    def keep_hold(self) -> Sample | None:
        """While the safe hold lasts (call it every few tens of milliseconds): the rig's status
        is checked (an e-stop, a tripped watchdog, a restart raise RigError); in real time
        the hold command is sent again (every HOLD_RESEND_S) and the newest sample returned
        (RigLostError when none came for RIG_LOST_S). Lockstep: nothing is sent, the rig
        stands still; None."""
        run = self._require_run()
        self._check_status(run.run_id)
        if self.pacing == "lockstep":
            return None
        now = time.monotonic()
        if now - run.hold_sent_at >= HOLD_RESEND_S and run.last_command is not None:
            cmd = run.last_command[0]
            self._send(cmd, self._counter, resend=False)
            run.last_command = (cmd, self._counter)
            self._counter = (self._counter + 1) & 0xFF
            run.hold_sent_at = now
        newest = None
        while (s := self._recv_sample(0.0)) is not None:
            newest = s
        if newest is not None:
            run.last, run.last_sample_at = newest, now
        elif now - run.last_sample_at >= RIG_LOST_S:
            raise RigLostError(f"rig lost: no sample from the rig for "
                               f"{(now - run.last_sample_at) * 1e3:.0f} ms in the safe hold")
        return newest

    def end_hold(self) -> None:
        """The operator confirmed: the control periods go on (real time: on a new clock, the
        wait not counted as an overrun)."""
        run = self._require_run()
        if self.pacing == "realtime":
            run.current = None
            run.deadline = None
            self.timing.pause()

    def start_clock(self) -> None:
        """Real time: the first deadline, half a period after the rig's latest sample, so
        each period finds a fresh sample waiting."""
        run = self._require_run()
        now = time.monotonic()
        t0 = max(run.last_sample_at, now - self.period_s) + 0.5 * self.period_s
        while t0 < now + 0.1 * self.period_s:
            t0 += self.period_s
        run.deadline = t0
        run.last_sample_at = max(run.last_sample_at, now)

    def safe(self, setpoint_deg: float | None = None, *, mode: Mode = Mode.SAFE) -> None:
        """Command the safe state now (``mode``: SAFE, or DEPRESSURISE at a run's clean end;
        idempotent; never raises)."""
        sp = self._safe_setpoint_deg if setpoint_deg is None else setpoint_deg
        cmd = RigCommand(0.0, 0.0, sp, Distributor.FLOAT, mode)
        try:
            self._send_command(cmd, self._counter, False)
        except Exception as err:  # the rig's own watchdog is the next layer
            log.error("safe-state command failed: %s", err)
        self._counter = (self._counter + 1) & 0xFF
        if self._run is not None:
            self._run.current = None
        if self.safe_command_at is None and mode == Mode.SAFE:
            self.safe_command_at = time.time()

    def depressurise(self, setpoint_deg: float, *, clean: bool) -> str:
        """Vent the rig: depressurise mode (after a clean end; the safe state otherwise)
        until the pressures are low or DEPRESSURISE_S passed. Returns the phase's trace as
        CSV."""
        mode = Mode.DEPRESSURISE if clean else Mode.SAFE
        cmd = RigCommand(0.0, 0.0, setpoint_deg, Distributor.FLOAT, mode)
        rows = ["time_s,angle_deg,pressure_cap_bar,pressure_annulus_bar,source_pressure_bar"]
        t0 = time.monotonic()
        end = t0 + DEPRESSURISE_S
        while time.monotonic() < end:
            try:
                self._send_command(cmd, self._counter, False)
            except Exception as err:  # keep trying until the time limit
                if len(rows) == 1:
                    log.error("depressurise command failed: %s", err)
            self._counter = (self._counter + 1) & 0xFF
            s = self._recv_sample(0.05)
            if s is None:
                continue
            rows.append(f"{time.monotonic() - t0:.4f},{s.angle_deg:.4f},{s.cap_bar:.2f},"
                        f"{s.annulus_bar:.2f},{s.source_bar:.2f}")
            if max(s.cap_bar, s.annulus_bar, s.source_bar) < DEPRESSURISED_BAR:
                break
            if self.pacing == "realtime":
                time.sleep(0.01)
        return "\n".join(rows) + "\n"

    # internals ------------------------------------------------------------------------------
    def _require_run(self) -> _RunState:
        if self._run is None:
            raise RuntimeError("the rig is not armed: call arm() first")
        return self._run

    def _send(self, command: RigCommand, counter: int, *, resend: bool) -> None:
        try:
            self._send_command(command, counter, resend)
        except can.CanError as err:
            raise RigBusError(f"bus fault: {err}") from err

    def _send_arm_frame(self, run: _RunState, *, again: bool = False) -> None:
        if not again:
            self._arm_counter = (self._arm_counter + 1) & 0xFF
        try:
            self._send_arm(run.run_id, run.seed, self._arm_counter)
        except can.CanError as err:
            raise RigBusError(f"bus fault: {err}") from err

    def _ask_again(self, run: _RunState) -> None:
        """Lockstep: the sample waited for did not come: the last command again (flagged as a
        resend), or, before the first command, the arming again (its samples are sent
        again)."""
        self.stats.resends += 1
        if run.last_command is None:
            self._send_arm_frame(run, again=True)
        else:
            command, counter = run.last_command
            self._send(command, counter, resend=True)

    def _lockstep_sample(self, run: _RunState) -> Sample:
        """The sample answering the last command (or the first after arming): wait, ask
        again on silence; give up after LOCKSTEP_LOST_S without any frame of the rig, or
        LOCKSTEP_STALE_S without that sample (time this thread itself did not run, a garbage
        collection that stopped the whole process, not counted)."""
        wait = RESEND_FIRST_S
        last_woke = waited_from = time.monotonic()
        stale: Sample | None = None  # a sample that came, but not the one waited for
        while True:
            s = self._recv_sample(wait)
            now = time.monotonic()
            if now - last_woke > wait + OWN_STALL_S:
                waited_from += now - last_woke - wait  # our own stall is not the rig's
            last_woke = now
            if s is not None:
                d = (s.counter - run.expect) & 0xFFFF
                if d == 0:
                    run.expect = (run.expect + 1) & 0xFFFF
                    run.last_sample_at = now
                    return s
                if d < 0x8000:
                    raise RigProtocolError(
                        f"stale measurements: sample counter jumped from {run.expect} to "
                        f"{s.counter} in lockstep")
                self.stats.skipped_samples += 1  # an older one (a resend's duplicate)
                stale = s
            self._check_status(run.run_id)
            waited = now - waited_from
            silent = now - max(waited_from, self._last_frame_at())
            if silent >= LOCKSTEP_LOST_S:
                raise RigLostError(f"rig lost: no sample from the rig for {waited * 1e3:.0f} "
                                   "ms")
            if waited >= LOCKSTEP_STALE_S:
                what = (f"the rig's sample counter stays at {stale.counter}" if stale is not None
                        else "the rig answers no command")
                raise RigProtocolError(f"stale measurements: {what} (waited "
                                       f"{waited * 1e3:.0f} ms for sample {run.expect})")
            if s is None:
                self._ask_again(run)
                wait = min(wait * 2, RESEND_MAX_S)

    def _realtime_sample(self, run: _RunState) -> Sample:
        """Sleep to the period's absolute deadline, then take the newest sample. Neither
        spinning nor yielding before it helps (measured on this project's 2-vCPU machines:
        a busy core is throttled by the host; a yielding loop takes the GIL from the bus
        threads)."""
        if run.deadline is None:
            self.start_clock()
        assert run.deadline is not None
        left = run.deadline - time.monotonic()
        if left > 0:
            time.sleep(left)
        now = time.monotonic()
        self.timing.tick(now)
        run.deadline += self.period_s
        newest = None
        while True:
            s = self._recv_sample(0.0)
            if s is None:
                break
            newest = s
        if newest is None or newest.counter == (run.last.counter if run.last else -1):
            self.stats.late_samples += 1
            # wall time, not periods: a loop catching up after an overrun runs many periods
            # at once, each finding the same sample
            quiet = now - run.last_sample_at
            if quiet >= RIG_LOST_S:
                raise RigLostError(f"rig lost: no sample from the rig for {quiet * 1e3:.0f} ms")
            if run.last is None:  # not armed through arm(): nothing to fall back on yet
                raise RigLostError("rig lost: no sample from the rig yet")
            return run.last
        if run.last is not None:
            # periods the loop did not see (its own overruns, or frames lost): counted, as a
            # real-time loop takes the newest measurement whatever came before it
            jump = (newest.counter - run.last.counter) & 0xFFFF
            if jump >= 0x8000:
                self.stats.skipped_samples += 1
                return run.last
            self.stats.jumped_samples += max(0, jump - 1)
        run.last_sample_at = now
        return newest


class CanRig(Rig):
    """The rig's CAN protocol over a python-can bus (:class:`RigLink`: the listener that
    pairs measurement frames into samples, the worker heartbeat, the BLF recording)."""

    def __init__(self, bus: can.BusABC, *, pacing: str, period_s: float = 0.002,
                 direct_read: bool = True) -> None:
        """``direct_read``: the run's loop reads the bus in its own thread (a transport
        between processes); False for python-can's in-process virtual bus
        (:class:`RigLink`)."""
        super().__init__(pacing=pacing, period_s=period_s)
        self.link = RigLink(bus, direct_read=direct_read)

    def _send_command(self, command: RigCommand, counter: int, resend: bool) -> None:
        self.link.send(self.link.codec.command(
            pressure_ref_bar=command.pressure_ref_bar, valve_command=command.valve_command,
            positioner_setpoint_deg=command.positioner_setpoint_deg,
            distributor=int(command.distributor), mode=int(command.mode), counter=counter,
            resend=resend))

    def _send_arm(self, run_id: int, seed: int, counter: int) -> None:
        self.link.expect_arming(run_id)
        self.link.send(self.link.codec.arm(run_id=run_id, seed=seed, counter=counter))

    def _recv_sample(self, timeout: float) -> Sample | None:
        return self.link.poll(timeout)

    def _hold(self) -> None:
        self.link.hold()

    def _release(self) -> None:
        self.link.release()

    def _drain(self) -> None:
        self.link.drain()

    def _last_frame_at(self) -> float:
        return self.link.last_frame_at

    def _last_heard_at(self) -> float:
        return max(self.link.status_at, self.link.rig_heartbeat_at)

    def io_status(self) -> dict | None:
        """The latest status frame as JSON (``rigs.io_status``), or None before one came."""
        st, at = self.link.status, self.link.status_wall
        if st is None or at is None:
            return None
        return {"estop": st.estop, "guard_door_open": st.guard_door_open,
                "relief_active": st.relief_active, "watchdog_tripped": st.watchdog_tripped,
                "sensor_fault": st.sensor_fault, "over_pressure_fault": st.over_pressure_fault,
                "armed": st.armed, "protocol_fault": st.protocol_fault,
                "mode": Mode(st.mode).name.lower(),
                "at": datetime.fromtimestamp(at, UTC).isoformat()}

    def start_recording(self, path: Path) -> bool:
        self.link.start_recording(path)
        return True

    def stop_recording(self) -> int:
        return self.link.stop_recording()

    def _check_status(self, run_id: int | None, *, interlocks: bool = True) -> None:
        link = self.link
        if link.bus_error is not None:
            err, link.bus_error = link.bus_error, None  # the next run tries the bus again
            raise RigBusError(f"bus fault: {err}")
        if not interlocks:
            return
        hw = link.interlock
        if hw:
            raise RigInterlockError(hw)
        st = link.status
        if st is not None and st.protocol_fault:
            raise RigInterlockError(f"rig protocol fault: commands out of order "
                                    f"({st.command_gaps} missing or repeated)")
        armed_at = self._run.armed_at if self._run is not None else None
        if run_id is not None and link.restarted_at is not None and armed_at is not None \
                and link.restarted_at > armed_at:
            # (a rig node that started while the run was being armed is the one that armed)
            raise RigRestartedError("rig node restarted mid-run (its alive counter began "
                                    "again): the run cannot continue on a fresh rig")
        if run_id is not None and st is not None and link.status_since_arm and (
                not st.armed or st.armed_run != run_id & 0xFFFF):
            raise RigRestartedError("rig node restarted or disarmed mid-run (its status "
                                    "shows no run armed)")

    def close(self) -> None:
        self.link.close()
