"""Issue 7: the sizing and stability checks flag exactly the right cases, and the stability
check agrees with the full nonlinear simulation."""

from __future__ import annotations

import pytest

from valverig.physics import RunSpec, simulate
from valverig.physics.parameters import PositionerParameters, RigParameters
from valverig.physics.profiles import builtin_profile
from valverig.physics.sizing import sizing_check
from valverig.physics.stability import stability_check

NOMINAL = builtin_profile("paper-nominal")
OIL_ONLY = RigParameters(port_compliance_m3_pa=0.0)  # strategy A without port compliance


def _check(strategy, rig=None, positioner=None):
    return stability_check(strategy=strategy, profile=NOMINAL, rig=rig or RigParameters(),
                           positioner=positioner or PositionerParameters())


@pytest.mark.parametrize("strategy", ["pressure_limitation", "flow_control"])
def test_demo_strategies_at_nominal_gains_are_not_flagged_and_simulate_stably(strategy):
    res = _check(strategy)
    assert res.verdict in ("stable", "marginal")
    assert res.tightest_hz > 0
    assert simulate(RunSpec(strategy=strategy), record=False).metrics.stable


def test_strategy_a_without_port_compliance_is_flagged_and_goes_unstable_in_simulation():
    res = _check("flow_control", rig=OIL_ONLY)
    assert res.verdict == "unstable"
    assert res.small_gain_satisfied is False
    sim = simulate(RunSpec(strategy="flow_control", rig=OIL_ONLY), record=False)
    assert not sim.metrics.stable  # diverges: peak torque error beyond 100 % of max
    assert sim.metrics.torque_peak_error_pct > 100.0


def test_strategy_b_nominal_is_stable_with_margin_and_small_gain_beside_it():
    res = _check("pressure_limitation")
    assert res.verdict == "stable"
    assert res.vector_margin >= 0.3
    assert res.small_gain_ratio == pytest.approx(0.43, abs=0.02)  # physics.md sec. 10


def test_sizing_refuses_an_undersized_device_and_passes_a_sized_one():
    six = NOMINAL.six_points()
    ok = sizing_check(six, rated_torque_nm=7000.0, max_allowable_torque_nm=7500.0)
    assert ok.ok and not ok.reasons
    small = sizing_check(six, rated_torque_nm=5000.0, max_allowable_torque_nm=7500.0)
    assert not small.ok
    assert {p.name for p in small.points if not p.within_rated} == {"BTO", "ETC"}
    assert any("BTO 5000" in r for r in small.reasons)
    weak = sizing_check(six, rated_torque_nm=9000.0, max_allowable_torque_nm=4500.0)
    assert not weak.ok and any("maximum allowable" in r for r in weak.reasons)
    assert sizing_check(six, rated_torque_nm=5000.0, max_allowable_torque_nm=7500.0,
                        safety_factor=1.0).ok


def test_positioner_gains_x10_hunt_but_are_not_flagged_unstable_as_in_simulation():
    # physics.md sec. 10: x10 positioner gains make the actuator hunt (+172 % RMS for B), the
    # full model does not diverge; the linear check sees the positioner unstable on its own,
    # not made unstable by the rig
    x10 = PositionerParameters(kp_per_rad=200.0, ki_per_rad_s=100.0)
    res = _check("pressure_limitation", positioner=x10)
    assert res.verdict == "marginal" and res.positioner_hunts
    sim = simulate(RunSpec(strategy="pressure_limitation", positioner=x10), record=False)
    nominal = simulate(RunSpec(strategy="pressure_limitation"), record=False)
    assert sim.metrics.stable
    assert sim.metrics.torque_rms_error_pct > 2 * nominal.metrics.torque_rms_error_pct
