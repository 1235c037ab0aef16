"""The simulated rig node: lockstep stepping, and its own 300 ms watchdog."""

from __future__ import annotations

import time

import can

from valverig.bus.codec import Codec, Mode, Motion, Status
from valverig.bus.factory import open_bus
from valverig.bus.simnode import SimulatedRigNode
from valverig.physics import RunSpec
from valverig.physics.sequence import Hold


def _collect(bus: can.BusABC, codec: Codec, seconds: float) -> list:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = bus.recv(timeout=0.01)
        if msg is not None:
            out.append((time.monotonic(), codec.decode(msg)))
    return out


def test_lockstep_node_advances_one_period_per_command():
    node = SimulatedRigNode("t-lockstep", pacing="lockstep").start()
    bus = open_bus("virtual", "t-lockstep")
    codec = Codec()
    try:
        node.load(RunSpec(sequence=[Hold(duration_s=1.0)]))
        first = []
        end = time.monotonic() + 10.0
        while len(first) < 2 and time.monotonic() < end:  # loading compiles the plant once
            msg = bus.recv(timeout=0.05)
            f = codec.decode(msg) if msg is not None else None
            if isinstance(f, Motion):
                first.append(f)
        assert [f.sample for f in first] == [0, 1]
        for k in range(5):
            bus.send(codec.command(pressure_ref_bar=144.0, valve_command=0.0,
                                   positioner_setpoint_deg=0.0, distributor=1, mode=0,
                                   counter=k))
            # the period's answer (however long a loaded host takes), and nothing after it
            got: list[Motion] = []
            end = time.monotonic() + 10.0
            while not got and time.monotonic() < end:
                got = [f for _, f in _collect(bus, codec, 0.05) if isinstance(f, Motion)]
            got += [f for _, f in _collect(bus, codec, 0.05) if isinstance(f, Motion)]
            assert [f.sample for f in got] == [2 + k]
        assert node.periods == 5
        assert node.mode == Mode.RUN
    finally:
        bus.shutdown()
        node.stop()


def test_watchdog_puts_the_node_in_the_safe_state_when_the_worker_goes_silent():
    node = SimulatedRigNode("t-watchdog", pacing="realtime").start()
    bus = open_bus("virtual", "t-watchdog")
    codec = Codec()
    try:
        node.load(RunSpec(sequence=[Hold(duration_s=5.0)]))
        k = 0
        end = time.monotonic() + 20.0  # loading may compile the plant first
        while node.periods == 0 and time.monotonic() < end:
            bus.send(codec.command(pressure_ref_bar=144.0, valve_command=0.0,
                                   positioner_setpoint_deg=0.0, distributor=1, mode=0,
                                   counter=k))
            k += 1
            time.sleep(0.01)
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:  # the worker talks for 0.3 s ...
            bus.send(codec.command(pressure_ref_bar=144.0, valve_command=0.0,
                                   positioner_setpoint_deg=0.0, distributor=1, mode=0,
                                   counter=k))
            k += 1
            time.sleep(0.01)
        assert node.mode == Mode.RUN and not node.watchdog_tripped
        silent_from = time.monotonic()  # ... then falls silent
        frames = _collect(bus, codec, 0.6)
        trip = [t for t, f in frames if isinstance(f, Status) and f.watchdog_tripped]
        assert trip, "no status frame reported the watchdog"
        assert 0.25 <= trip[0] - silent_from <= 0.45
        assert node.mode == Mode.SAFE and node.watchdog_tripped
        assert node.safe_since is not None
        statuses = [f for _, f in frames if isinstance(f, Status)]
        assert statuses[-1].mode == Mode.SAFE and statuses[-1].relief_active
    finally:
        bus.shutdown()
        node.stop()


def test_the_simulated_node_sizes_the_default_actuator_like_the_cli():
    """A device without simulation parameters: the node runs the default actuator sized to
    the whole profile, as `valverig simulate` and the job checks do (a flat profile needs a
    bigger actuator than its maximum alone says)."""
    from valverig.physics import PositionerParameters, RigParameters
    from valverig.physics.default_actuator import default_positioner
    from valverig.physics.profiles import profile_from_dict
    from valverig.snapshot import run_spec as node_spec

    curve = {"angle_deg": [0.0, 80.0], "torque_nm": [3000.0, 3000.0]}
    snapshot = {"profile": {"name": "flat", "opening": curve, "closing": curve},
                "device": {"simulation": None}, "rig": {"parameters": {}},
                "sequence": {"steps": [{"type": "stroke"}]}, "strategy": "pressure_limitation"}
    spec = node_spec(snapshot)
    expected = default_positioner(profile_from_dict(snapshot["profile"]), RigParameters())
    assert spec.positioner == expected
    assert spec.positioner != PositionerParameters().scaled(3000.0 / 5000.0)


# --- the protocol of issue 15: arming by frame, lockstep order, resends ---------------------

def _frames(bus: can.BusABC, codec: Codec, until, seconds: float = 20.0) -> list:
    """Frames until ``until(frames)`` holds (or ``seconds``)."""
    out: list = []
    end = time.monotonic() + seconds
    while time.monotonic() < end and not until(out):
        msg = bus.recv(timeout=0.02)
        if msg is not None:
            f = codec.decode(msg)
            if f is not None:
                out.append(f)
    return out


def _motions(frames: list) -> list[int]:
    return [f.sample for f in frames if isinstance(f, Motion)]


class _Book:
    def __init__(self) -> None:
        self.calls: list[tuple[int, int]] = []
        self.fail = False

    def __call__(self, run_id: int, seed: int) -> RunSpec:
        self.calls.append((run_id, seed))
        if self.fail:
            raise RuntimeError("no such run in this test")
        return RunSpec(sequence=[Hold(duration_s=1.0)])


def _command(codec: Codec, k: int, *, resend: bool = False, mode: int = 0) -> can.Message:
    return codec.command(pressure_ref_bar=144.0, valve_command=0.0,
                         positioner_setpoint_deg=0.0, distributor=1, mode=mode, counter=k,
                         resend=resend)


def _armed(name: str, book: _Book, run_id: int = 77):
    node = SimulatedRigNode(name, pacing="lockstep", loader=book).start()
    bus = open_bus("virtual", name)
    codec = Codec()
    bus.send(codec.arm(run_id=run_id, seed=9, counter=1))
    frames = _frames(bus, codec, lambda fs: len(_motions(fs)) >= 2)
    return node, bus, codec, frames


def test_a_rig_arm_frame_arms_the_node_through_its_loader():
    book = _Book()
    node, bus, codec, frames = _armed("t-arm", book)
    try:
        assert book.calls == [(77, 9)]
        assert _motions(frames) == [0, 1]
        status = _frames(bus, codec, lambda fs: any(isinstance(f, Status) for f in fs))
        st = next(f for f in status if isinstance(f, Status))
        assert st.armed and st.armed_run == 77 and not st.protocol_fault
        assert node.run_id == 77
        # the same arming again (its frames were lost): the arming samples again, no reset
        bus.send(_command(codec, 0))
        assert _motions(_frames(bus, codec, lambda fs: 2 in _motions(fs))) == [2]
        bus.send(codec.arm(run_id=77, seed=9, counter=1))
        again = _motions(_frames(bus, codec, lambda fs: len(_motions(fs)) >= 3))
        assert again == [0, 1, 2] and node.periods == 1 and book.calls == [(77, 9)]
    finally:
        bus.shutdown()
        node.stop()


def test_lockstep_resend_repeats_the_sample_and_a_gap_or_repeat_is_a_protocol_fault():
    book = _Book()
    node, bus, codec, _ = _armed("t-order", book)
    try:
        bus.send(_command(codec, 10))  # the first after arming: any counter
        assert _motions(_frames(bus, codec, lambda fs: 2 in _motions(fs))) == [2]
        bus.send(_command(codec, 10, resend=True))  # its sample was lost: the same again
        assert _motions(_frames(bus, codec, lambda fs: len(_motions(fs)) >= 1)) == [2]
        assert node.periods == 1 and not node.protocol_fault
        bus.send(_command(codec, 11))
        assert _motions(_frames(bus, codec, lambda fs: 3 in _motions(fs))) == [3]
        bus.send(_command(codec, 11))  # a repeat without the resend bit
        st = _frames(bus, codec, lambda fs: any(isinstance(f, Status) and f.protocol_fault
                                                 for f in fs))
        assert any(isinstance(f, Status) and f.protocol_fault and f.command_gaps == 1
                   for f in st)
        assert node.mode == Mode.SAFE and node.periods == 1 + 1
        # re-arming clears the fault
        bus.send(codec.arm(run_id=78, seed=9, counter=2))
        _frames(bus, codec, lambda fs: len(_motions(fs)) >= 2)
        assert not node.protocol_fault and node.run_id == 78 and node.mode == Mode.RUN
        bus.send(_command(codec, 40))
        _frames(bus, codec, lambda fs: 2 in _motions(fs))
        bus.send(_command(codec, 42))  # a gap
        _frames(bus, codec, lambda fs: any(isinstance(f, Status) and f.protocol_fault
                                           for f in fs))
        assert node.protocol_fault and node.mode == Mode.SAFE
    finally:
        bus.shutdown()
        node.stop()


def test_a_run_the_node_cannot_load_is_a_sensor_fault_and_no_sample():
    book = _Book()
    book.fail = True
    node, bus, _, frames = _armed("t-arm-fails", book)
    try:
        st = [f for f in frames if isinstance(f, Status)]
        assert not _motions(frames)
        assert st and st[-1].sensor_fault and not st[-1].armed
        assert "no such run" in (node.fault or "")
    finally:
        bus.shutdown()
        node.stop()
