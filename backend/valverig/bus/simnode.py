"""The simulated rig node: the physics plant (N = 1) behind the rig's CAN protocol.

It lives on a python-can virtual bus in its own thread and answers only through frames, like
real rig I/O: each control period it applies the last command (pressure reference, valve
command and distributor one period late, the I/O latency of physics.md sec. 8.2 step 9; the
positioner setpoint and the mode at once), advances the plant and sends the measurements with
a sample counter. Its own watchdog puts it in the safe state of DESIGN.md sec. 4 when no
command or heartbeat arrived for 300 ms.

Pacing: ``lockstep`` advances one control period per command frame, as fast as the CPU
allows (deterministic); ``realtime`` advances on absolute wall-clock deadlines.

Faults can be injected for tests (:class:`Faults`): e-stop and guard-door bits, a stuck
sample counter, a pressure-sensor offset, a silent node.
"""

from __future__ import annotations

import contextlib
import random
import threading
import time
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
from .codec import Codec, Command, Distributor, Heartbeat, Mode
from .factory import open_bus

WATCHDOG_S = 0.3
# the node's loop comes round every few milliseconds; a longer gap is its own stall
OWN_STALL_S = 0.05
STATUS_PERIOD_S = 0.01
HEARTBEAT_PERIOD_S = 0.1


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
    delay_s: float = 0.0  # measurement frames leave this late
    babble: bool = False  # a faulty device floods the bus with top-priority frames


class SimulatedRigNode:
    """A simulated rig's I/O node on virtual CAN channel ``channel``."""

    def __init__(self, channel: str, *, pacing: str = "lockstep", watchdog_s: float = WATCHDOG_S,
                 bus_bitrate: int | None = None):
        if pacing not in ("lockstep", "realtime"):
            raise ValueError("pacing must be lockstep or realtime")
        self.channel = channel
        self.pacing = pacing
        self.watchdog_s = watchdog_s
        self.faults = Faults()
        self._codec = Codec()
        self._bus = open_bus("virtual", channel, bus_bitrate or 1_000_000,
                             limit_bandwidth=bus_bitrate is not None)
        self._bus_bitrate = bus_bitrate
        self._babbler: threading.Thread | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pending_spec: RunSpec | None = None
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
        self.last_made_sample: int | None = None
        self.last_dropped_sample: int | None = None

    # lifecycle -----------------------------------------------------------------------------
    def start(self) -> SimulatedRigNode:
        self._thread = threading.Thread(target=self._run, name=f"simnode-{self.channel}",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._bus.shutdown()

    def load(self, spec: RunSpec) -> None:
        """Mount a device and set the rig up for a run (the simulated world's configuration,
        not a bus message): the node resets to the shared initial state (sec. 8.6) and sends
        sample 0."""
        with self._lock:
            self._pending_spec = spec

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def watchdog_tripped(self) -> bool:
        return self._tripped

    # internals -----------------------------------------------------------------------------
    def _reset(self, spec: RunSpec) -> None:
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
        self._run = float(p["run"])
        self._n_sub = int(p["n_sub"])
        self._tc = float(p["Tc"])
        self._flow = float(p["strategy"]) > 0.5
        self._sample_counter = 0
        self._mode = Mode.RUN
        self._tripped = False
        self._loaded = True
        self.periods = 0
        self.safe_since = None
        self.last_made_sample = self.last_dropped_sample = None
        self._last_rx = time.monotonic()
        # the arming sample (counter 0) initialises the controller with Mref(0), as offline;
        # sample 1 is the measurement at t = 0
        self._send_measurement(first=True)
        self._sample_counter = 1
        self._send_measurement()

    def _send(self, msg) -> None:
        # a bus error must not kill the node: real I/O keeps its outputs safe regardless
        with contextlib.suppress(can.CanError):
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
        drop = self.faults.drop_fraction
        dropped = False
        if not (drop > 0.0 and self._fault_rng.random() < drop):
            self._send(self._codec.motion(angle_deg=angle_out_deg(m[M_ALPHA], self._run),
                                          torque_nm=m[M_TORQUE] + self.faults.torque_offset_nm,
                                          sample=n))
        else:
            dropped = True
        if not (drop > 0.0 and self._fault_rng.random() < drop):
            self._send(self._codec.pressures(cap_bar=m[M_PCAP] / BAR + off,
                                             annulus_bar=m[M_PANN] / BAR + off,
                                             source_bar=source / BAR + off, sample=n))
        else:
            dropped = True
        # what a lockstep worker in this process asks when a sample is late: lost on the
        # bus, or not made yet (a stalled thread, a long garbage collection)
        if dropped:
            self.last_dropped_sample = n
        self.last_made_sample = n

    def _send_status(self) -> None:
        if self.faults.silent:
            return
        self._status_counter += 1
        self._send(self._codec.status(
            mode=int(self._mode), estop=self.faults.estop,
            guard_door_open=self.faults.guard_door_open,
            relief_active=self._mode != Mode.RUN, watchdog_tripped=self._tripped,
            counter=self._status_counter))

    def _go_safe(self, mode: Mode = Mode.SAFE) -> None:
        if self._mode == Mode.RUN:
            self.safe_since = time.monotonic()
        self._mode = mode
        self._u[U_SAFE] = 1.0
        self._pending[U_SAFE] = 1.0

    def _apply(self, cmd: Command) -> None:
        """A command frame: setpoint and mode now; Pref, valve and distributor next period."""
        interlocked = self.faults.estop or self.faults.guard_door_open or self._tripped
        if cmd.mode != Mode.RUN or interlocked:
            self._go_safe(Mode.SAFE if cmd.mode == Mode.RUN else cmd.mode)
        elif self._mode != Mode.RUN:
            # leaving the safe state needs a fresh load (re-arming), as on the real rig
            pass
        self._u[U_THREF] = angle_in_rad(cmd.positioner_setpoint_deg, self._run)
        self._u[U_I] = self._pending[U_I]
        self._u[U_PREF] = self._pending[U_PREF]
        self._u[U_DIST] = self._pending[U_DIST]
        self._pending[U_I] = cmd.valve_command
        self._pending[U_PREF] = cmd.pressure_ref_bar * BAR
        self._pending[U_DIST] = {Distributor.FLOAT: 0.0, Distributor.ANNULUS: 1.0,
                                 Distributor.CAP: -1.0}[cmd.distributor]

    def _advance(self) -> None:
        plant_advance_rec(self._x, self._d, self._p_arr, self._u, self._n_sub, self._scratch)
        self.periods += 1
        if not self.faults.freeze_counter:
            self._sample_counter += 1
        self._send_measurement()

    def _watchdog(self, now: float) -> None:
        if self._loaded and not self._tripped and now - self._last_rx > self.watchdog_s:
            self._tripped = True
            self._go_safe()
            self._send_status()

    def _babble(self) -> None:
        """A faulty device on the same bus, sending ID 0 (it wins every arbitration) as fast as
        its controller lets it while the fault lasts."""
        bus = open_bus("virtual", self.channel, self._bus_bitrate or 1_000_000,
                       limit_bandwidth=self._bus_bitrate is not None)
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

    def _run(self) -> None:
        state = {"status": 0.0, "hb": 0.0}
        next_t = time.monotonic()
        last_safe_advance = last_iter = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                spec, self._pending_spec = self._pending_spec, None
            if spec is not None:
                self._reset(spec)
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
                frame = self._codec.decode(msg)
                if isinstance(frame, Command):
                    self._last_rx = now
                    if self._loaded:
                        self._apply(frame)
                        if self.pacing == "lockstep":
                            self._advance()
                elif isinstance(frame, Heartbeat) and frame.sender == "worker":
                    self._last_rx = now
                msg = self._bus.recv(timeout=0.0)
            if self._loaded:
                self._watchdog(now)
                if self.pacing == "realtime" and now >= next_t:
                    self._advance()
                    next_t += self._tc
                    if now - next_t > 0.1:  # fell far behind: resynchronise, do not burst
                        next_t = now + self._tc
                elif self.pacing == "lockstep" and self._tripped and \
                        now - last_safe_advance >= self._tc:
                    # without a worker the vented rig still settles in wall-clock time
                    self._advance()
                    last_safe_advance = now
                if self.pacing == "lockstep" and not self._tripped:
                    last_safe_advance = now
            self._housekeeping(now, state)


def node_spec(snapshot: dict, *, seed: int = 1) -> RunSpec:
    """The RunSpec a simulated node runs for a run's snapshot (profile, device, rig, job)."""
    from ..physics import ControllerSettings, PositionerParameters, RigParameters
    from ..physics.default_actuator import default_positioner
    from ..physics.profiles import profile_from_dict
    from ..physics.record import SimOptions
    from ..physics.sequence import parse_sequence

    prof = profile_from_dict(snapshot["profile"])
    dev = snapshot.get("device") or {}
    sim = dev.get("simulation") or dev.get("simulation_parameters")
    rig = RigParameters(**snapshot["rig"]["parameters"]) if "parameters" in snapshot.get(
        "rig", {}) else RigParameters()
    # without the device's own model: the default actuator sized to the profile, the one
    # the job checks and `valverig simulate` use
    positioner = PositionerParameters(**sim) if sim else default_positioner(prof, rig)
    ctrl = ControllerSettings(**snapshot.get("controller", {}))
    seq = parse_sequence(snapshot["sequence"]["steps"] if isinstance(snapshot.get("sequence"),
                                                                     dict)
                         else snapshot["sequence"])
    return RunSpec(strategy=snapshot["strategy"], profile=prof, rig=rig, positioner=positioner,
                   controller=ctrl, sequence=seq, options=SimOptions(seed=seed))
