"""CAN faults injected into the simulated rig node (issue 9): dropped frames, delayed frames,
a silent node. A run completes within its criteria or aborts honestly, never a wrong verdict;
the safe state is always commanded."""

from __future__ import annotations

import io
import threading
import time

import can
import numpy as np
import pytest

from helpers.fakes import MemorySink, SimRig
from valverig.bus.codec import Codec, Command, Mode
from valverig.bus.simnode import SimulatedRigNode
from valverig.physics import RunSpec, simulate
from valverig.physics.sequence import Hold, Ramp

DEMO_CRITERIA = {"torque_rms_error_pct": {"max": 5.0, "marginal_above": 4.0},
                 "torque_peak_error_pct": {"max": 15.0},
                 "final_position_error_deg": {"max": 1.0}}
SEQ = [Hold(duration_s=1.0), Ramp(target_deg=30.0), Hold(duration_s=0.5)]


@pytest.fixture
def rig(request):
    channel = f"t-faults-{request.node.name}"
    sim = SimRig(channel)
    yield sim
    sim.close()


def _safe_commands(blf: bytes) -> list[float]:
    codec = Codec()
    out = []
    for msg in can.BLFReader(io.BytesIO(blf)):
        f = codec.decode(msg)
        if isinstance(f, Command) and f.mode == Mode.SAFE:
            out.append(msg.timestamp)
    return out


def test_one_percent_dropped_frames_completes_within_its_criteria(rig):
    node = rig.node
    node.faults.drop_fraction = 0.01
    sink = MemorySink()
    out = rig.run(1, RunSpec(sequence=SEQ), sink, criteria=DEMO_CRITERIA)
    assert out.status == "finished", out.abort_reason
    assert out.verdict == "pass"
    assert out.metrics["torque_rms_error_pct"] < 3.0


@pytest.mark.parametrize("loss", [0.01, 0.10, 0.25])
def test_lost_frames_in_lockstep_cost_resends_never_the_numbers(rig, loss):
    """Issue 15: a lost command or sample is asked for again (the Resend bit), so a lockstep
    run over a lossy transport equals the offline simulation, with the resends counted."""
    node = rig.node
    node.faults.drop_fraction = loss
    node.faults.drop_commands = loss
    spec = RunSpec(sequence=SEQ)
    sink = MemorySink()
    out = rig.run(2, spec, sink, criteria=DEMO_CRITERIA)
    assert out.status == "finished", out.abort_reason
    offline = simulate(spec)
    np.testing.assert_array_equal(sink.writer.trace()["torque_nm"], offline.trace["torque_nm"])
    assert out.loop_stats["link"]["resends"] > 0.5 * loss * out.samples


def test_delayed_frames_complete(rig):
    node = rig.node
    node.faults.delay_s = 0.005
    sink = MemorySink()
    out = rig.run(3, RunSpec(sequence=[Hold(duration_s=0.5), Ramp(target_deg=20.0)]), sink)
    assert out.status == "finished", out.abort_reason


def _realtime_rig(request, channel: str, bitrate: int | None = None) -> SimRig:
    """A real-time simulated node and the worker's rig on ``channel`` (a bandwidth-limited
    bus when ``bitrate`` is given)."""
    sim = SimRig(channel, "realtime", bitrate=bitrate)
    request.addfinalizer(sim.close)
    return sim


def _inject_after(node: SimulatedRigNode, periods: int, fault: str) -> list[float]:
    """Set ``node.faults.<fault>`` once the node has run ``periods`` periods of the run (not
    a wall-clock delay: under load the node may take long to load the run); returns the list
    that gets the fault's wall time."""
    at: list[float] = []

    def go() -> None:
        end = time.monotonic() + 60.0
        while node.periods < periods and time.monotonic() < end:
            time.sleep(0.005)
        at.append(time.time())
        setattr(node.faults, fault, True)

    threading.Thread(target=go, daemon=True).start()
    return at


def test_a_silent_node_aborts_within_300_ms_with_the_safe_state_commanded(request):
    rig = _realtime_rig(request, "t-faults-silent-rt")
    sink = MemorySink()
    silent_at = _inject_after(rig.node, 500, "silent")
    out = rig.run(4, RunSpec(sequence=[Hold(duration_s=600.0)]), sink)
    assert out.status == "aborted" and out.abort_reason.startswith("rig lost: no sample")
    safe = _safe_commands(sink.artifacts["can.blf"])
    assert safe and safe[0] - silent_at[0] < 0.3


def test_a_bandwidth_limited_bus_carries_a_normal_run(request):
    """The limit itself does not disturb a run: the protocol uses well under half the bus."""
    rig = _realtime_rig(request, "t-faults-limited-ok", 1_000_000)
    out = rig.run(6, RunSpec(sequence=[Hold(duration_s=1.0)]), MemorySink())
    assert out.status == "finished", out.abort_reason


def test_a_babbling_node_saturates_the_bus_and_the_run_aborts_with_a_bus_fault(request):
    rig = _realtime_rig(request, "t-faults-babble", 1_000_000)
    node = rig.node
    _inject_after(node, 250, "babble")  # half a second into the run
    t = time.monotonic()
    out = rig.run(5, RunSpec(sequence=[Hold(duration_s=600.0)]), MemorySink())
    assert time.monotonic() - t < 60
    assert out.status == "aborted"
    assert out.abort_reason.startswith("bus fault") and "saturated" in out.abort_reason
    assert out.safe_command_at is not None
    # the worker's frames cannot reach the rig on a saturated bus: the rig's own watchdog
    # takes it to the safe state
    end = time.monotonic() + 2.0
    while not node.watchdog_tripped and time.monotonic() < end:
        time.sleep(0.01)
    assert node.watchdog_tripped and node.mode != Mode.RUN
    node.faults.babble = False


def test_a_slow_node_is_waited_for_in_lockstep_and_asked_again(rig):
    """A sample made 0.4 s late (a node thread starved of its CPU) is asked for again and
    waited for: the run stays identical to the offline one."""
    node = rig.node
    real_send = node._send_measurement
    stalled: list[int] = []

    def stall_once(first: bool = False) -> None:
        if node.periods == 200 and not stalled:
            stalled.append(node.periods)
            time.sleep(0.4)
        real_send(first=first)

    node._send_measurement = stall_once
    spec = RunSpec(sequence=SEQ)
    sink = MemorySink()
    out = rig.run(5, spec, sink)
    assert stalled and out.status == "finished", out.abort_reason
    offline = simulate(spec)
    np.testing.assert_array_equal(sink.writer.trace()["torque_nm"], offline.trace["torque_nm"])
    assert out.metrics["torque_rms_error_pct"] == offline.metrics.torque_rms_error_pct
    assert out.loop_stats["link"]["resends"] >= 1


def test_a_node_silent_in_lockstep_is_a_lost_rig_within_a_second(rig):
    """Not late but gone: no frame at all for 1 s of asking again (a lockstep rig on a busy
    machine may be slow; real time allows 200 ms), then the safe state."""
    node = rig.node
    at = _inject_after(node, 300, "silent")
    sink = MemorySink()
    out = rig.run(7, RunSpec(sequence=SEQ), sink)
    assert out.status == "aborted" and out.abort_reason.startswith("rig lost: no sample")
    safe = _safe_commands(sink.artifacts["can.blf"])
    assert safe and 0.9 < safe[0] - at[0] < 2.0


def _hold_the_gil(seconds: float) -> None:
    """Stop every Python thread of the process for about ``seconds``, as a long garbage
    collection does: one C call that never releases the GIL."""
    n = 3_000_000
    t0 = time.monotonic()
    sum(range(n))
    per = max(time.monotonic() - t0, 1e-6) / n
    sum(range(int(seconds / per)))


def test_a_stall_of_the_whole_process_neither_trips_the_watchdog_nor_changes_the_run(rig):
    """Worker, node and bus threads all stopped for about 0.8 s (more than the node's 300 ms
    watchdog and the 0.25 s lockstep wait): the run finishes identical to the offline one."""
    node = rig.node
    stalls: list[float] = []

    def stall() -> None:
        end = time.monotonic() + 60.0
        while node.periods < 300 and time.monotonic() < end:
            time.sleep(0.002)
        t0 = time.monotonic()
        _hold_the_gil(0.8)  # aimed high: the calibration of the C loop varies with load
        stalls.append(time.monotonic() - t0)

    threading.Thread(target=stall, daemon=True).start()
    spec = RunSpec(sequence=SEQ)
    sink = MemorySink()
    out = rig.run(6, spec, sink)
    assert stalls and stalls[0] > 0.35
    assert out.status == "finished", out.abort_reason
    assert not node.watchdog_tripped
    offline = simulate(spec)
    np.testing.assert_array_equal(sink.writer.trace()["torque_nm"], offline.trace["torque_nm"])


def test_a_node_that_restarts_under_a_run_aborts_it_not_continues_it(request):
    """The node stops and a fresh one takes the bus (its alive counter starts again, its
    status shows no run armed): the worker aborts the run rather than drive a new rig."""
    channel = "t-faults-restart"
    rig = SimRig(channel)
    request.addfinalizer(rig.rig.close)
    first = rig.node
    fresh: list[SimulatedRigNode] = []

    def restart() -> None:
        end = time.monotonic() + 60.0
        while first.periods < 300 and time.monotonic() < end:
            time.sleep(0.002)
        first.stop()
        fresh.append(SimulatedRigNode(channel, pacing="lockstep", loader=rig.book).start())

    threading.Thread(target=restart, daemon=True).start()
    out = rig.run(8, RunSpec(sequence=[Hold(duration_s=600.0)]), MemorySink())
    for n in fresh:
        n.stop()
    assert out.status == "aborted"
    assert out.abort_reason.startswith("rig node restarted"), out.abort_reason
    assert fresh and fresh[0].run_id == 0  # the fresh node was never armed for it
