"""The settle tail over CAN: a run whose last stroke lags the end of its sequence goes on,
holding the last setpoint, until the valve arrives, in the worker exactly as offline
(``valverig.physics.simulate``, audit item 3)."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.fakes import MemorySink, SimRig
from valverig.physics import PositionerParameters, RunSpec, SimOptions, simulate
from valverig.physics.simulate import prepare


@pytest.fixture
def rig(request):
    channel = f"t-settle-{request.node.name}"
    sim = SimRig(channel)
    yield sim
    sim.close()


def test_the_worker_times_the_last_stroke_after_the_sequence_as_offline(rig):
    # a lagging actuator (the positioner valve without its volume booster, C_max = 6e-8):
    # its closing stroke ends after the sequence does, as in the physics test of the tail
    lagging = PositionerParameters(valve_conductance_m3_s_pa=6e-8)
    spec = RunSpec(positioner=lagging, options=SimOptions(seed=2))
    sink = MemorySink()
    out = rig.run(1, spec, sink)
    assert out.status == "finished", out.abort_reason
    offline = simulate(spec)
    assert offline.settle_s > 0.0
    n_seq = prepare(spec).n_seq
    tr = sink.writer.trace()
    assert len(tr["time_s"]) == out.samples == len(offline.trace["time_s"]) > n_seq
    np.testing.assert_array_equal(tr["torque_nm"], offline.trace["torque_nm"])
    np.testing.assert_array_equal(tr["angle_deg"], offline.trace["angle_deg"])
    times = out.metrics["stroke_times_s"]
    assert times == offline.metrics.stroke_times_s and None not in times
    assert [s["stroke_time_s"] for s in out.metrics["strokes"]] == [
        s["stroke_time_s"] for s in offline.test_metrics["strokes"]]
    assert out.metrics["torque_rms_error_pct"] == offline.metrics.torque_rms_error_pct
    assert out.metrics["final_position_error_deg"] == offline.metrics.final_position_error_deg
