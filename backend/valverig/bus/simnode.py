"""The simulated rig node: the physics plant (N = 1) behind the rig's CAN protocol.

It lives on a python-can virtual bus in its own thread and answers only through frames, like
real rig I/O: each control period it applies the last command (pressure reference, valve
command and distributor one period late, the I/O latency of physics.md sec. 8.2 step 9; the
positioner setpoint and the mode at once), advances the plant and sends the measurements with
a sample counter. Its own watchdog puts it in the safe state of DESIGN.md sec. 4 when no
command or heartbeat arrived for 300 ms.

Pacing: ``lockstep`` advances one control period per command frame, as fast as the CPU
allows (deterministic); ``realtime`` advances on absolute wall-clock deadlines.

The node runs on any python-can bus: the in-process ``virtual`` bus beside a worker, or its
own process (``valverig rig-node``) on ``udp_multicast`` or ``vcan``. It arms for a run when
the worker's ``RigArm`` frame names one: its ``loader`` (the simulated rig's side channel,
:mod:`valverig.worker.node_runs`: the run's snapshot from the database) gives the run's
model, and the node resets to the shared initial state and sends the arming sample. Arming
again with the same arm counter only sends the arming samples again (their frames were
lost). In lockstep the CommandCounter orders the commands: the next one executes, a command
flagged ``Resend`` that repeats the last one makes the node send that period's sample once
more (a frame lost on the transport), and a gap or an unflagged repeat is a protocol fault:
the safe state, the ``ProtocolFault`` bit, the count in ``CommandGaps``. Its status says
whether it is armed and for which run (``Armed``, ``ArmedRun``), so a worker sees a node
that restarted under its run. Every transition is logged (watchdog, safe state, armed, run
ended, faults).

Faults can be injected for tests (:class:`Faults`): e-stop and guard-door bits, a stuck
sample counter, a pressure-sensor offset, a silent node.

A plant that fails (its set-up raises, or it diverges: a state no longer finite) is the node's
own fault, as an internal fault of real I/O would be: the node goes to the safe state, sets
the sensor-fault bit of its status, sends no more samples, and its thread goes on, so that
the worker aborts that run and the next run (a fresh :meth:`SimulatedRigNode.load`) finds a
live rig.
"""

from __future__ import annotations

import contextlib
import logging
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from ..physics.plant import derivatives, plant_advance_rec
from ..physics.sensors import angle_in_rad, angle_out_deg, new_rng, sample_rec
from ..physics.simulate import RunSpec, initial_state, prepare
from ..physics.state import (
    D_MC,
    D_PANN,
    D_PCAP,
    M_ALPHA,
    M_PANN,
    M_PCAP,
    M_PN,
    M_PS,
    M_TORQUE,
    NM,
    NU,
    U_DIST,
    U_I,
    U_PREF,
    U_SAFE,
    U_THREF,
    X_PN,
)
from ..physics.units import BAR
from .codec import (
    ID_MOTION,
    ID_PRESSURE,
    Arm,
    Codec,
    Command,
    Distributor,
    Heartbeat,
    Mode,
    ProtocolError,
)
from .factory import open_bus
from .udp import LoopbackMulticastBus

WATCHDOG_S = 0.3
# the node's loop comes round every few milliseconds; a longer gap is its own stall
OWN_STALL_S = 0.05
STATUS_PERIOD_S = 0.01
HEARTBEAT_PERIOD_S = 0.1
log = logging.getLogger(__name__)


@dataclass
class Faults:
    """Injected faults (tests and demos); the node reads them each period."""

    estop: bool = False
    guard_door_open: bool = False
    freeze_counter: bool = False
    pressure_offset_bar: float = 0.0
    torque_offset_nm: float = 0.0
    silent: bool = False
    drop_fraction: float = 0.0  # each measurement frame is lost with this probability
    drop_commands: float = 0.0  # each command frame received is lost with this probability
    delay_s: float = 0.0  # measurement frames leave this late
    babble: bool = False  # a faulty device floods the bus with top-priority frames


Loader = Callable[[int, int], RunSpec]


class SimulatedRigNode:
    """A simulated rig's I/O node on the virtual CAN channel ``channel``, or on ``bus``."""

    def __init__(self, channel: str | None = None, *, bus: can.BusABC | None = None,
                 pacing: str = "lockstep", watchdog_s: float = WATCHDOG_S,
                 bus_bitrate: int | None = None, name: str | None = None,
                 loader: Loader | None = None, transport_loss: float = 0.0):
        if pacing not in ("lockstep", "realtime"):
            raise ValueError("pacing must be lockstep or realtime")
        if (channel is None) == (bus is None):
            raise ValueError("give the node a virtual channel or a bus, one of them")
        self.channel = channel or str(getattr(bus, "channel_info", "bus"))
        self.name = name or self.channel
        self.pacing = pacing
        self.watchdog_s = watchdog_s
        self.faults = Faults(drop_fraction=transport_loss, drop_commands=transport_loss)
        self.loader = loader
        self._codec = Codec()
        self._bus = bus if bus is not None else open_bus(
            "virtual", channel or "valverig", bus_bitrate or 1_000_000,
            limit_bandwidth=bus_bitrate is not None)
        self._bus_bitrate = bus_bitrate
        self._babbler: threading.Thread | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pending_spec: tuple[RunSpec, int] | None = None
        self._load_failed: str | None = None
        self._loaded = False
        self._mode = Mode.SAFE
        self._tripped = False
        self._last_rx = time.monotonic()
        self._sample_counter = 0
        self._status_counter = 0
        self._hb_counter = 0
        self.periods = 0
        self.safe_since: float | None = None
        self._fault_rng = random.Random(12345)
        self.fault: str | None = None  # the plant's failure, in words, until the next load
        # arming and the protocol's state
        self.run_id = 0  # the run armed for (0: none)
        self._arming: tuple[int, int] | None = None  # (run id, arm counter) being served
        self._arm_frames: list[can.Message] = []  # the arming samples' frames
        self._last_frames: list[can.Message] = []  # the latest sample's frames
        self._last_cmd: int | None = None  # the last command counter executed
        self.protocol_fault = False
        self.command_gaps = 0
        self._announced_mode: Mode | None = None

    # lifecycle -----------------------------------------------------------------------------
    def start(self) -> SimulatedRigNode:
        self._thread = threading.Thread(target=self._loop, name=f"simnode-{self.name}",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._bus.shutdown()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def load(self, spec: RunSpec, run_id: int = 0) -> None:
        """Mount a device and arm the rig for a run locally (the simulated world's
        configuration; over the bus a ``RigArm`` frame does it through the ``loader``): the
        node resets to the shared initial state (sec. 8.6) and sends sample 0."""
        with self._lock:
            self._pending_spec = (spec, run_id)
            self.fault = None  # statuses from now on: the previous run's fault is over

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def watchdog_tripped(self) -> bool:
        return self._tripped

    # internals -----------------------------------------------------------------------------
    def _reset(self, spec: RunSpec, run_id: int) -> None:
        self._loaded = False  # until the new run's state is complete
        prep = prepare(spec)
        self._prep = prep
        p = prep.rec
        self._p = p
        self._p_arr = np.array([p])
        self._x = np.zeros(16)
        self._d = np.zeros(24)
        self._scratch = np.zeros((6, 16))
        self._m = np.zeros(NM)
        self._u = np.zeros(NU)
        self._rng = new_rng(spec.options.seed)
        self._m0 = initial_state(self._x, self._d, p, *prep.prof)
        self._u[U_THREF] = p["alpha_c"]
        self._u[U_DIST] = 1.0
        self._u[U_PREF] = self._x[X_PN] - p["Q_pump"] / p["k_rv"]
        self._pending = self._u.copy()
        derivatives(self._x, p, self._u, self._d, self._scratch[0], self._scratch[5])
        self._d[D_MC] = self._scratch[5][4]
        self._d[D_PCAP] = self._scratch[5][5]
        self._d[D_PANN] = self._scratch[5][6]
        self._run_rad = float(p["run"])
        self._n_sub = int(p["n_sub"])
        self._tc = float(p["Tc"])
        self._flow = float(p["strategy"]) > 0.5
        self._sample_counter = 0
        self._mode = Mode.RUN
        self._tripped = False
        self._loaded = True
        self.periods = 0
        self.safe_since = None
        self.run_id = run_id
        self._last_cmd = None
        self.protocol_fault = False
        self.command_gaps = 0
        self._announced_mode = Mode.RUN
        self._last_rx = time.monotonic()
        log.info("rig %s: armed for run %s (%s, %s)", self.name, run_id or "(local)",
                 spec.strategy, spec.profile.name if spec.profile else "")
        # the status first: the worker reads the samples after it, not after the previous
        # run's status (a fault of that run would abort this one)
        self._send_status()
        # the arming sample (counter 0) initialises the controller with Mref(0), as offline;
        # sample 1 is the measurement at t = 0
        self._send_measurement(first=True)
        self._arm_frames = list(self._last_frames)
        self._sample_counter = 1
        self._send_measurement()
        self._arm_frames += self._last_frames

    def _fault(self, what: str) -> None:
        """The plant failed (module doc): safe state, the sensor-fault bit, no samples."""
        log.error("rig %s: %s; safe state until the next run", self.name, what)
        self.fault = what
        if self._loaded:
            self._go_safe()
        else:
            self._mode = Mode.SAFE
        self._loaded = False
        self._send_status()

    def _load_now(self, spec: RunSpec, run_id: int) -> None:
        try:
            self._reset(spec, run_id)
        except Exception as err:  # the model cannot start: this run's fault, not the node's end
            self._fault(f"plant set-up failed: {type(err).__name__}: {err}")

    def _arm(self, frame: Arm) -> None:
        """A ``RigArm`` frame: arm for its run through the loader (in a thread of its own:
        the database read must not stop the node's heartbeat), or, the same arming again,
        send its samples again."""
        key = (frame.run_id, frame.counter)
        if key == self._arming:
            if self._loaded and self.run_id == frame.run_id:
                self._send(*self._arm_frames,
                           *(self._last_frames if self._last_cmd is not None else ()))
            return
        self._arming = key
        self._loaded = False  # no samples of the previous run from now on
        self.run_id = 0
        if self.loader is None:
            self._fault(f"asked to arm for run {frame.run_id}, but this node has no way to "
                        "read runs")
            return
        log.info("rig %s: arming for run %s", self.name, frame.run_id)

        def load() -> None:
            try:
                spec = self.loader(frame.run_id, frame.seed)  # type: ignore[misc]
            except Exception as err:
                with self._lock:
                    self._load_failed = f"cannot arm for run {frame.run_id}: {err}"
                return
            with self._lock:
                if self._arming == key:
                    self._pending_spec = (spec, frame.run_id)
                    self.fault = None

        threading.Thread(target=load, name=f"arm-{frame.run_id}", daemon=True).start()

    def _step(self) -> None:
        """:meth:`_advance`, or the node's fault if the plant fails."""
        try:
            self._advance()
        except Exception as err:  # e.g. a division by zero in the plant: the run's fault
            self._fault(f"plant failed: {type(err).__name__}: {err}")

    def _send(self, *msgs: can.Message) -> None:
        """Send frames (none from a silent node; measurement frames lost at the
        fault-injected rate); frames sent together go in one datagram on udp_multicast."""
        if self.faults.silent:
            return
        drop = self.faults.drop_fraction
        if drop > 0.0:
            msgs = tuple(m for m in msgs if m.arbitration_id not in (ID_MOTION, ID_PRESSURE)
                         or self._fault_rng.random() >= drop)
        # a bus error must not kill the node: real I/O keeps its outputs safe regardless
        with contextlib.suppress(can.CanError):
            if isinstance(self._bus, LoopbackMulticastBus):
                if msgs:
                    self._bus.send_many(msgs)
            else:
                for msg in msgs:
                    self._bus.send(msg)

    def _send_measurement(self, first: bool = False) -> None:
        if self.faults.silent:
            return
        sample_rec(self._x, self._d, self._p_arr, self._rng, self._m)
        m = self._m
        if first:
            m[M_TORQUE] = self._m0
        off = self.faults.pressure_offset_bar
        source = m[M_PS] if self._flow else m[M_PN]
        n = self._sample_counter
        if self.faults.delay_s > 0.0:
            time.sleep(self.faults.delay_s)
        # kept as sent: asked again (a resend), the node sends the same frames, not a new
        # noise draw
        self._last_frames = [
            self._codec.motion(angle_deg=angle_out_deg(m[M_ALPHA], self._run_rad),
                               torque_nm=m[M_TORQUE] + self.faults.torque_offset_nm, sample=n),
            self._codec.pressures(cap_bar=m[M_PCAP] / BAR + off,
                                  annulus_bar=m[M_PANN] / BAR + off,
                                  source_bar=source / BAR + off, sample=n)]
        self._send(*self._last_frames)

    def _send_status(self) -> None:
        if self.faults.silent:
            return
        self._status_counter += 1
        self._send(self._codec.status(
            mode=int(self._mode), estop=self.faults.estop,
            guard_door_open=self.faults.guard_door_open,
            relief_active=self._mode != Mode.RUN, watchdog_tripped=self._tripped,
            sensor_fault=self.fault is not None, counter=self._status_counter,
            armed=self._loaded, protocol_fault=self.protocol_fault,
            command_gaps=self.command_gaps, armed_run=self.run_id if self._loaded else 0))

    def _go_safe(self, mode: Mode = Mode.SAFE) -> None:
        if self._mode == Mode.RUN:
            self.safe_since = time.monotonic()
        self._mode = mode
        self._u[U_SAFE] = 1.0
        self._pending[U_SAFE] = 1.0
        self._announce(mode)

    def _announce(self, mode: Mode, why: str = "") -> None:
        """Log a change of the node's mode once (the console of a rig-node process shows
        each transition)."""
        if mode == self._announced_mode:
            return
        self._announced_mode = mode
        run = f"run {self.run_id}" if self.run_id else "the run"
        if mode == Mode.DEPRESSURISE:
            log.info("rig %s: %s ended: depressurising", self.name, run)
        elif mode == Mode.SAFE:
            log.warning("rig %s: safe state%s (%s)", self.name, f": {why}" if why else "", run)

    def _command(self, cmd: Command) -> None:
        """A command frame, in the protocol's order (module doc)."""
        if self.pacing == "realtime":
            if self._last_cmd is not None and cmd.counter != (self._last_cmd + 1) & 0xFF \
                    and not cmd.resend:
                self.command_gaps += 1  # lost frames; the newest command is applied anyway
            self._last_cmd = cmd.counter
            self._apply(cmd)
            return
        if self._last_cmd is None or cmd.counter == (self._last_cmd + 1) & 0xFF or (
                cmd.mode != Mode.RUN and not cmd.resend):
            # the next command; a safe-state or depressurise command is taken whatever its
            # counter (after an abort, the worker's commands of the lost periods are gone)
            self._last_cmd = cmd.counter
            self._apply(cmd)
            self._step()
            return
        if cmd.counter == self._last_cmd:
            if cmd.resend:  # its sample was lost: the same frames once more
                self._send(*self._last_frames)
                return
            what = f"command {cmd.counter} repeated"
        elif cmd.resend:
            return  # a resend of an older command, answered already
        else:
            what = f"command {cmd.counter} after {self._last_cmd} (a gap)"
        self.command_gaps += 1
        if not self.protocol_fault:
            self.protocol_fault = True
            log.error("rig %s: protocol fault: %s; safe state until the next arming",
                      self.name, what)
        self._go_safe()
        self._send_status()

    def _apply(self, cmd: Command) -> None:
        """A command frame: setpoint and mode now; Pref, valve and distributor next period."""
        interlocked = self.faults.estop or self.faults.guard_door_open or self._tripped
        if cmd.mode != Mode.RUN or interlocked:
            self._go_safe(Mode.SAFE if cmd.mode == Mode.RUN else cmd.mode)
        elif self._mode != Mode.RUN:
            # leaving the safe state needs a fresh load (re-arming), as on the real rig
            pass
        self._u[U_THREF] = angle_in_rad(cmd.positioner_setpoint_deg, self._run_rad)
        self._u[U_I] = self._pending[U_I]
        self._u[U_PREF] = self._pending[U_PREF]
        self._u[U_DIST] = self._pending[U_DIST]
        self._pending[U_I] = cmd.valve_command
        self._pending[U_PREF] = cmd.pressure_ref_bar * BAR
        self._pending[U_DIST] = {Distributor.FLOAT: 0.0, Distributor.ANNULUS: 1.0,
                                 Distributor.CAP: -1.0}[cmd.distributor]

    def _advance(self) -> None:
        plant_advance_rec(self._x, self._d, self._p_arr, self._u, self._n_sub, self._scratch)
        if not np.isfinite(self._x).all():
            self._fault("the simulated plant diverged (its state is no longer finite)")
            return
        self.periods += 1
        if not self.faults.freeze_counter:
            self._sample_counter += 1
        self._send_measurement()

    def _watchdog(self, now: float) -> None:
        if self._loaded and not self._tripped and now - self._last_rx > self.watchdog_s:
            self._tripped = True
            log.warning("rig %s: watchdog tripped: no command or heartbeat for %.0f ms",
                        self.name, (now - self._last_rx) * 1e3)
            self._go_safe()
            self._send_status()

    def _babble(self) -> None:
        """A faulty device on the same bus, sending ID 0 (it wins every arbitration) as fast as
        its controller lets it while the fault lasts."""
        bus = open_bus("virtual", self.channel, self._bus_bitrate or 1_000_000,
                       limit_bandwidth=self._bus_bitrate is not None)  # virtual buses only
        junk = can.Message(arbitration_id=0x000, data=b"\xff" * 8, is_extended_id=False)
        try:
            while self.faults.babble and not self._stop.is_set():
                try:
                    bus.send(junk)
                except can.CanError:
                    time.sleep(0.0002)  # its transmit buffer is full: it retries at once
        finally:
            bus.shutdown()

    def _housekeeping(self, now: float, state: dict) -> None:
        if self.faults.babble and (self._babbler is None or not self._babbler.is_alive()):
            self._babbler = threading.Thread(target=self._babble, daemon=True,
                                             name=f"babbler-{self.channel}")
            self._babbler.start()
        interlocked = self.faults.estop or self.faults.guard_door_open
        if interlocked and self._loaded and self._mode == Mode.RUN:
            self._go_safe()
        if now - state["status"] >= STATUS_PERIOD_S:
            state["status"] = now
            self._send_status()
        if now - state["hb"] >= HEARTBEAT_PERIOD_S:
            state["hb"] = now
            self._hb_counter += 1
            if not self.faults.silent:
                self._send(self._codec.heartbeat(sender="rig", counter=self._hb_counter))

    def _loop(self) -> None:
        state = {"status": 0.0, "hb": 0.0}
        next_t = time.monotonic()
        last_safe_advance = last_iter = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                pending, self._pending_spec = self._pending_spec, None
                failed, self._load_failed = self._load_failed, None
            if failed is not None:
                self._fault(failed)
            if pending is not None:
                self._load_now(*pending)
                next_t = time.monotonic()
            if self.pacing == "lockstep":
                msg = self._bus.recv(timeout=0.005)
            else:
                # real time: sleep to the period's deadline, then take what arrived. Blocking
                # on the bus instead would make every command frame wake this thread (a
                # futex wake costs the sender tens of microseconds on a virtual machine,
                # with the GIL held) for work that waits for the deadline anyway.
                left = next_t - time.monotonic()
                if left > 0:
                    time.sleep(min(left, 0.005))
                msg = self._bus.recv(timeout=0.0)
            now = time.monotonic()
            if now - last_iter > OWN_STALL_S:
                # this thread itself did not run (a long garbage collection stops every
                # thread of the process, the worker's too): that is not the worker's
                # silence, which the watchdog judges only while the node is running
                self._last_rx = min(now, self._last_rx + (now - last_iter))
            last_iter = now
            while msg is not None:
                try:
                    frame = self._codec.decode(msg)
                except ProtocolError as err:  # a frame of ours that does not decode
                    log.warning("rig %s: %s", self.name, err)
                    frame = None
                if isinstance(frame, Command):
                    lost = self.faults.drop_commands
                    if not (lost > 0.0 and self._fault_rng.random() < lost):
                        self._last_rx = now
                        if self._loaded:
                            self._command(frame)
                elif isinstance(frame, Arm):
                    self._last_rx = now
                    self._arm(frame)
                elif isinstance(frame, Heartbeat) and frame.sender == "worker":
                    self._last_rx = now
                msg = self._bus.recv(timeout=0.0)
            if self._loaded:
                self._watchdog(now)
                if self.pacing == "realtime" and now >= next_t:
                    self._step()
                    next_t += self._tc
                    if now - next_t > 0.1:  # fell far behind: resynchronise, do not burst
                        next_t = now + self._tc
                elif self.pacing == "lockstep" and self._tripped and \
                        now - last_safe_advance >= self._tc:
                    # without a worker the vented rig still settles in wall-clock time
                    self._step()
                    last_safe_advance = now
                if self.pacing == "lockstep" and not self._tripped:
                    last_safe_advance = now
            self._housekeeping(now, state)
