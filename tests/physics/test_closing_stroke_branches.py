"""Issue 20 item 1: strategy B's tracking against the rig's joint friction, and why it is not
monotone (docs/physics-study.md, "The closing-stroke oscillation").

The closing stroke has two branches: the actuator stick-slips at about 3 Hz (its positioner's
PI against μs = 2 μk on a soft air spring, 1.8-2.1 % RMS), or it slides (0.5-0.7 %). Which one a
run takes is decided at the open-end reversal: the rig pushes the actuator onto its travel stop,
and a closing ramp that starts while the actuator is still coming off it slides, one that
starts from rest stick-slips. The rig's friction shifts that race; it does not cause the
oscillation. So the test is the physical reason, over five friction factors: the opening
stroke's error grows with friction, each closing stroke is one of the two branches with a
branch error that friction hardly moves, and a hold long enough for the actuator to come to
rest puts every closing stroke in the stick-slip branch.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from valverig.physics import RigParameters, RunSpec, simulate_batch
from valverig.physics.record import SimOptions, clock_phase
from valverig.physics.sequence import Stroke
from valverig.physics.simulate import initial_state, prepare
from valverig.physics.state import D_POS_CNT

FACTORS = (0.0, 0.5, 1.0, 1.5, 2.0)
SEEDS = (1, 2, 3, 4)
RAMP_S = math.pi / 2 / 0.143


def _rig(f: float) -> RigParameters:
    return RigParameters().model_copy(update={"joint_friction_static": 0.3 * f,
                                              "joint_friction_kinetic": 0.15 * f})


def _strokes(res, open_hold_s: float = 2.0) -> dict[str, float]:
    """Opening and closing e_rms [%] and the share of the closing stroke's first 2 s in which
    the actuator is at rest (|θ̇| < 0.5 deg/s): about 0.87 for stick-slip, 0 for sliding."""
    tr = res.trace
    t = tr["time_s"]
    e = (tr["torque_ref_nm"] - tr["torque_nm"]) / 5000.0
    t1 = 1.0 + RAMP_S
    t2 = t1 + open_hold_s
    op = (t > 1.0) & (t < t1)
    cl = (t > t2) & (t < t2 + RAMP_S)
    w = np.gradient(tr["actuator_angle_deg"], t)
    first = (t > t2) & (t < t2 + 2.0)
    return {"opening": 100 * float(np.sqrt(np.mean(e[op] ** 2))),
            "closing": 100 * float(np.sqrt(np.mean(e[cl] ** 2))),
            "at_rest": float(np.mean(np.abs(w[first]) < 0.5))}


@pytest.fixture(scope="module")
def sweep():
    specs = [RunSpec(rig=_rig(f), options=SimOptions(seed=s)) for f in FACTORS for s in SEEDS]
    res = simulate_batch(specs, record=True)
    return {(f, s): _strokes(r) for (f, s), r in zip(
        [(f, s) for f in FACTORS for s in SEEDS], res, strict=True)}


def test_the_opening_stroke_error_grows_with_the_rig_friction(sweep):
    means = [np.mean([sweep[f, s]["opening"] for s in SEEDS]) for f in FACTORS]
    assert all(b > a for a, b in itertools.pairwise(means)), means
    assert 0.7 < means[0] < means[-1] < 1.3


def test_each_closing_stroke_is_one_of_two_branches_that_friction_hardly_moves(sweep):
    stick_slip = [v["closing"] for v in sweep.values() if v["at_rest"] > 0.5]
    sliding = [v["closing"] for v in sweep.values() if v["at_rest"] < 0.1]
    assert len(stick_slip) + len(sliding) == len(sweep)  # nothing in between
    assert len(stick_slip) >= 12 and len(sliding) >= 1
    assert min(stick_slip) > 1.5 and max(stick_slip) < 1.25 * min(stick_slip)
    assert max(sliding) < 0.9
    # the mid-range factors all stick-slip, the race decides only at the extremes
    for f in (0.5, 1.0, 1.5):
        assert all(sweep[f, s]["at_rest"] > 0.5 for s in SEEDS), f


def test_a_hold_long_enough_for_the_actuator_to_rest_leaves_only_the_stick_slip_branch():
    specs = [RunSpec(rig=_rig(f), sequence=[Stroke(open_hold_s=3.0)],
                     options=SimOptions(seed=1)) for f in FACTORS]
    closing = [_strokes(r, open_hold_s=3.0) for r in simulate_batch(specs, record=True)]
    assert all(c["at_rest"] > 0.5 for c in closing), closing
    e = [c["closing"] for c in closing]
    assert min(e) > 1.5 and max(e) < 1.4 * min(e), e


def test_the_positioner_clock_phase_is_drawn_from_the_seed():
    # the positioner samples on its own 1 kHz clock: its phase against the rig's control
    # period differs from test to test, so noise seeds sample it (the race above is decided
    # by such details; before issue 20 every seed started both clocks together)
    phases = set()
    for seed in range(1, 11):
        prep = prepare(RunSpec(options=SimOptions(seed=seed)))
        x, d = np.zeros(16), np.zeros(24)
        initial_state(x, d, prep.rec, *prep.prof)
        pe = int(prep.rec["pos_every"])
        assert d[D_POS_CNT] == (pe - clock_phase(seed, pe)) % pe
        phases.add(int(d[D_POS_CNT]))
    assert len(phases) >= 4
    prep = prepare(RunSpec(options=SimOptions(seed=3, clock_phase=False)))
    x, d = np.zeros(16), np.zeros(24)
    initial_state(x, d, prep.rec, *prep.prof)
    assert d[D_POS_CNT] == 0.0
