"""CAN faults injected into the simulated rig node (issue 9): dropped frames, delayed frames,
a silent node. A run completes within its criteria or aborts honestly, never a wrong verdict;
the safe state is always commanded."""

from __future__ import annotations

import io
import threading
import time

import can
import pytest
from fakes import MemorySink

from valverig.bus.codec import Codec, Command, Mode
from valverig.bus.factory import open_bus
from valverig.bus.simnode import SimulatedRigNode
from valverig.physics import RunSpec
from valverig.physics.sequence import Hold, Ramp
from valverig.worker.link import RigLink
from valverig.worker.runner import RunExecutor

DEMO_CRITERIA = {"torque_rms_error_pct": {"max": 5.0, "marginal_above": 4.0},
                 "torque_peak_error_pct": {"max": 15.0},
                 "final_position_error_deg": {"max": 1.0}}
SEQ = [Hold(duration_s=1.0), Ramp(target_deg=30.0), Hold(duration_s=0.5)]


@pytest.fixture
def rig(request):
    channel = f"t-faults-{request.node.name}"
    node = SimulatedRigNode(channel, pacing="lockstep").start()
    link = RigLink(open_bus("virtual", channel))
    yield node, link
    link.close()
    node.stop()


def _safe_commands(blf: bytes) -> list[float]:
    codec = Codec()
    out = []
    for msg in can.BLFReader(io.BytesIO(blf)):
        f = codec.decode(msg)
        if isinstance(f, Command) and f.mode == Mode.SAFE:
            out.append(msg.timestamp)
    return out


def test_one_percent_dropped_frames_completes_within_its_criteria(rig):
    node, link = rig
    node.faults.drop_fraction = 0.01
    sink = MemorySink()
    out = RunExecutor(link, pacing="lockstep", node=node).execute(
        1, RunSpec(sequence=SEQ), sink, criteria=DEMO_CRITERIA)
    assert out.status == "finished", out.abort_reason
    assert out.verdict == "pass"
    assert out.metrics["torque_rms_error_pct"] < 3.0


def test_ten_percent_dropped_frames_completes_or_aborts_stale_never_a_wrong_verdict(rig):
    node, link = rig
    node.faults.drop_fraction = 0.10
    sink = MemorySink()
    out = RunExecutor(link, pacing="lockstep", node=node).execute(
        2, RunSpec(sequence=SEQ), sink, criteria=DEMO_CRITERIA)
    if out.status == "aborted":
        assert "stale measurements" in out.abort_reason
        assert out.verdict is None
    else:
        assert out.status == "finished"
        # the verdict is what the measured metrics say, judged like any run
        rms = out.metrics["torque_rms_error_pct"]
        assert (out.verdict == "pass") == (rms <= 4.0 and out.metrics[
            "torque_peak_error_pct"] <= 15.0 and out.metrics["final_position_error_deg"] <= 1.0)


def test_delayed_frames_complete(rig):
    node, link = rig
    node.faults.delay_s = 0.005
    sink = MemorySink()
    out = RunExecutor(link, pacing="lockstep", node=node).execute(
        3, RunSpec(sequence=[Hold(duration_s=0.5), Ramp(target_deg=20.0)]), sink)
    assert out.status == "finished", out.abort_reason


def _realtime_rig(request, channel: str, bitrate: int | None = None):
    """A real-time simulated node and the worker's link on ``channel`` (a bandwidth-limited
    bus when ``bitrate`` is given)."""
    node = SimulatedRigNode(channel, pacing="realtime", bus_bitrate=bitrate).start()
    link = RigLink(open_bus("virtual", channel, bitrate or 1_000_000,
                            limit_bandwidth=bitrate is not None))
    request.addfinalizer(node.stop)
    request.addfinalizer(link.close)
    return node, link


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
    node, link = _realtime_rig(request, "t-faults-silent-rt")
    sink = MemorySink()
    silent_at = _inject_after(node, 500, "silent")
    out = RunExecutor(link, pacing="realtime", node=node).execute(
        4, RunSpec(sequence=[Hold(duration_s=600.0)]), sink)
    assert out.status == "aborted" and "stale measurements" in out.abort_reason
    safe = _safe_commands(sink.artifacts["can.blf"])
    assert safe and safe[0] - silent_at[0] < 0.3


def test_a_bandwidth_limited_bus_carries_a_normal_run(request):
    """The limit itself does not disturb a run: the protocol uses well under half the bus."""
    node, link = _realtime_rig(request, "t-faults-limited-ok", 1_000_000)
    out = RunExecutor(link, pacing="realtime", node=node).execute(
        6, RunSpec(sequence=[Hold(duration_s=1.0)]), MemorySink())
    assert out.status == "finished", out.abort_reason


def test_a_babbling_node_saturates_the_bus_and_the_run_aborts_with_a_bus_fault(request):
    node, link = _realtime_rig(request, "t-faults-babble", 1_000_000)
    _inject_after(node, 250, "babble")  # half a second into the run
    t = time.monotonic()
    out = RunExecutor(link, pacing="realtime", node=node).execute(
        5, RunSpec(sequence=[Hold(duration_s=600.0)]), MemorySink())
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


def test_a_stalled_node_is_waited_for_in_lockstep_not_taken_for_a_lost_frame(rig):
    """A sample made 0.4 s late (a thread stalled by a long garbage collection or a starved
    CPU; the lockstep wait for a lost frame is 0.25 s) is waited for: the run stays
    identical to the offline simulation."""
    import numpy as np

    from valverig.physics import simulate
    from valverig.worker.runner import LOCKSTEP_MISS_S

    node, link = rig
    real_send = node._send_measurement
    stalled: list[int] = []

    def stall_once(first: bool = False) -> None:
        if node.periods == 200 and not stalled:
            stalled.append(node.periods)
            time.sleep(LOCKSTEP_MISS_S + 0.15)
        real_send(first=first)

    node._send_measurement = stall_once
    spec = RunSpec(sequence=SEQ)
    sink = MemorySink()
    out = RunExecutor(link, pacing="lockstep", node=node).execute(5, spec, sink)
    assert stalled and out.status == "finished", out.abort_reason
    offline = simulate(spec)
    np.testing.assert_array_equal(sink.writer.trace()["torque_nm"], offline.trace["torque_nm"])
    assert out.metrics["torque_rms_error_pct"] == offline.metrics.torque_rms_error_pct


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
    import numpy as np

    from valverig.physics import simulate

    node, link = rig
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
    out = RunExecutor(link, pacing="lockstep", node=node).execute(6, spec, sink)
    assert stalls and stalls[0] > 0.35
    assert out.status == "finished", out.abort_reason
    assert not node.watchdog_tripped
    offline = simulate(spec)
    np.testing.assert_array_equal(sink.writer.trace()["torque_nm"], offline.trace["torque_nm"])
