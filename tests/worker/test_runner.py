"""The worker's control loop over CAN against the simulated rig node (no database):
same numbers as offline, interlocks, cancel, and the CAN log."""

from __future__ import annotations

import io
import threading
import time

import can
import numpy as np
import pytest

from helpers.fakes import MemorySink, SimRig
from valverig.bus.codec import Codec, Command, Mode
from valverig.physics import RunSpec, simulate
from valverig.physics.sequence import Hold, Ramp
from valverig.worker.runner import WORKER_CHANNELS

SHORT = [Hold(duration_s=0.5), Ramp(target_deg=30.0, speed_deg_s=8.0), Hold(duration_s=3.0)]


@pytest.fixture
def rig(request):
    channel = f"t-runner-{request.node.name}"
    sim = SimRig(channel)
    yield sim
    sim.close()


def _commands(blf: bytes) -> list[tuple[float, Command]]:
    codec = Codec()
    reader = can.BLFReader(io.BytesIO(blf))
    out = []
    for msg in reader:
        f = codec.decode(msg)
        if isinstance(f, Command):
            out.append((msg.timestamp, f))
    return out


@pytest.mark.parametrize("strategy", ["pressure_limitation", "flow_control"])
def test_lockstep_run_over_can_equals_the_offline_simulation(rig, strategy):
    spec = RunSpec(strategy=strategy)
    sink = MemorySink()
    out = rig.run(1, spec, sink)
    assert out.status == "finished", out.abort_reason
    offline = simulate(spec)
    tr = sink.writer.trace()
    assert list(tr) == list(WORKER_CHANNELS)
    # floor(T f) + 1 samples for a sequence of T = 24.969 s at f = 500 Hz
    assert len(tr["time_s"]) == out.samples == int(np.floor(24.96918 * 500)) + 1
    d = tr["torque_nm"] - offline.trace["torque_nm"]
    assert np.sqrt(np.mean(d**2)) / 5000 < 0.005  # within 0.5 % RMS of the profile maximum
    np.testing.assert_array_equal(tr["torque_nm"], offline.trace["torque_nm"])
    assert out.metrics["torque_rms_error_pct"] == offline.metrics.torque_rms_error_pct
    assert "can.blf" in sink.artifacts


def test_every_run_ends_depressurised_through_the_safe_valves(rig):
    node = rig.node
    sink = MemorySink()
    out = rig.run(2, RunSpec(sequence=SHORT), sink)
    assert out.status == "finished"
    cmds = _commands(sink.artifacts["can.blf"])
    assert cmds[-1][1].mode == Mode.DEPRESSURISE
    assert node.mode == Mode.DEPRESSURISE
    # the depressurise phase has its own trace, down to low pressure
    lines = sink.artifacts["depressurise.csv"].decode().splitlines()
    assert lines[0].startswith("time_s,") and len(lines) > 10
    last = [float(v) for v in lines[-1].split(",")]
    assert max(last[2:]) < 2.0


@pytest.mark.parametrize(
    ("fault", "needle"),
    [
        ("estop", "emergency stop pressed"),
        ("guard_door_open", "guard door open"),
        ("freeze_counter", "stale measurements"),
        ("pressure_offset_bar", "over-pressure"),
    ],
)
def test_interlocks_command_the_safe_state_before_the_abort_is_recorded(rig, fault, needle):
    node = rig.node
    sink = MemorySink()

    def inject() -> None:
        time.sleep(0.6)
        setattr(node.faults, fault, 300.0 if fault == "pressure_offset_bar" else True)

    threading.Thread(target=inject, daemon=True).start()
    out = rig.run(3, RunSpec(sequence=[Hold(duration_s=600.0)]), sink)
    recorded_at = time.time()
    assert out.status == "aborted"
    assert needle in out.abort_reason
    safe = [(t, c) for t, c in _commands(sink.artifacts["can.blf"]) if c.mode == Mode.SAFE]
    assert safe, "no safe-state command in the CAN log"
    assert safe[0][0] <= recorded_at
    assert node.mode != Mode.RUN


def test_cancel_reaches_the_safe_state_within_100_ms(rig):
    sink = MemorySink(cancel_at=time.monotonic() + 1.0)
    ex = rig.executor(cancel_check=sink.cancel_requested)
    t_cancel_wall = time.time() + (sink.cancel_at - time.monotonic())
    out = rig.run(4, RunSpec(sequence=[Hold(duration_s=600.0)]), sink, executor=ex)
    assert out.status == "cancelled"
    safe = [t for t, c in _commands(sink.artifacts["can.blf"]) if c.mode == Mode.SAFE]
    assert safe and safe[0] - t_cancel_wall < 0.1


def test_tracking_error_beyond_the_abort_limit_aborts(rig):
    """A torque transducer reading 4 kN·m off: the controller's bounded correction cannot
    close the gap, so the run aborts rather than emulate a wrong valve."""
    node = rig.node
    node.faults.torque_offset_nm = -4000.0
    sink = MemorySink()
    out = rig.run(5, RunSpec(sequence=SHORT), sink)
    assert out.status == "aborted"
    assert "tracking error beyond the abort limit" in out.abort_reason


@pytest.mark.parametrize("failure", ["too_large", "refused"])
def test_a_can_log_the_archive_cannot_take_is_kept_on_disk_with_a_note(rig, tmp_path,
                                                                        monkeypatch, failure):
    """An endurance run's CAN log outgrows what one database value holds (1 GB, about 16 h
    at 500 Hz); the database may also refuse it. The run's outcome is stored all the same,
    the log stays on the worker's disk and a note artifact says why and where."""
    from valverig.worker import runner


    class Refusing(MemorySink):
        def store_artifact(self, run_id, kind, data, media_type):
            if kind == "can.blf":
                raise RuntimeError("value too long for type bytea")
            super().store_artifact(run_id, kind, data, media_type)

    if failure == "too_large":
        monkeypatch.setattr(runner, "MAX_ARTIFACT_BYTES", 1000)
        sink = MemorySink()
    else:
        sink = Refusing()
    scratch = tmp_path / "spool"  # not there yet: the worker makes it
    out = rig.run(7, RunSpec(sequence=SHORT), sink,
                  executor=rig.executor(scratch_dir=scratch))
    assert out.status == "finished", out.abort_reason
    assert "can.blf" not in sink.artifacts
    note = sink.artifacts[runner.CAN_LOG_NOT_STORED].decode()
    kept = scratch / "valverig-run-7-can.blf"
    assert str(kept) in note
    assert ("more than a database value holds" in note if failure == "too_large"
            else "value too long" in note)
    assert _commands(kept.read_bytes())[-1][1].mode == Mode.DEPRESSURISE  # the whole log
    assert [p.name for p in scratch.iterdir()] == [kept.name]  # nothing else left behind


def test_an_unusable_scratch_directory_falls_back_to_the_temp_directory(rig, tmp_path):
    blocked = tmp_path / "not-a-directory"
    blocked.write_text("a file where the spool directory should be")
    sink = MemorySink()
    out = rig.run(8, RunSpec(sequence=SHORT), sink,
                  executor=rig.executor(scratch_dir=blocked))
    assert out.status == "finished", out.abort_reason
    assert _commands(sink.artifacts["can.blf"])[-1][1].mode == Mode.DEPRESSURISE
    assert out.metrics["cycles_completed"] is None and "strokes" in out.metrics
