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
            got = [f for _, f in _collect(bus, codec, 0.05) if isinstance(f, Motion)]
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
        t_end = time.monotonic() + 0.3
        k = 0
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
    from valverig.bus.simnode import node_spec
    from valverig.physics import PositionerParameters, RigParameters
    from valverig.physics.default_actuator import default_positioner
    from valverig.physics.profiles import profile_from_dict

    curve = {"angle_deg": [0.0, 80.0], "torque_nm": [3000.0, 3000.0]}
    snapshot = {"profile": {"name": "flat", "opening": curve, "closing": curve},
                "device": {"simulation": None}, "rig": {"parameters": {}},
                "sequence": {"steps": [{"type": "stroke"}]}, "strategy": "pressure_limitation"}
    spec = node_spec(snapshot)
    expected = default_positioner(profile_from_dict(snapshot["profile"]), RigParameters())
    assert spec.positioner == expected
    assert spec.positioner != PositionerParameters().scaled(3000.0 / 5000.0)
