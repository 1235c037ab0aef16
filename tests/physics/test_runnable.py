"""What the model cannot run although each input passes its own validation (issue 14, item 2):
the emulation floor, the control rate, subnormal parameters, a set-up that fails; each names
the input to blame, and what it refuses is exactly what crashed the set-up before."""

from __future__ import annotations

import pytest

from valverig.physics import RunSpec, simulate
from valverig.physics.default_actuator import rig_friction_floor_nm
from valverig.physics.emulation_range import MIN_TORQUE_STEPS, min_emulated_torque_nm
from valverig.physics.parameters import ControllerSettings, PositionerParameters, RigParameters
from valverig.physics.profiles import builtin_profile, make_profile
from valverig.physics.runnable import run_issues
from valverig.physics.sensors import IO_TORQUE
from valverig.physics.sequence import Hold, Ramp

SHORT = [Hold(duration_s=0.1), Ramp(target_deg=5.0, speed_deg_s=12.0)]


def _flat(torque_nm: float, run_deg: float = 90.0):
    a = [0.0, run_deg / 2, run_deg]
    return make_profile("flat", a, [torque_nm] * 3, a, [torque_nm] * 3)


def _issues(**kw):
    args = {"strategy": "pressure_limitation", "profile": builtin_profile("paper-nominal"),
            "rig": RigParameters(), "positioner": PositionerParameters(),
            "controller": ControllerSettings()}
    args.update(kw)
    return run_issues(**args)


def _crashes(**kw) -> bool:
    """Whether the offline simulator (whose set-up the simulated rig node shares) raises."""
    # (zero torque, a denormal dead volume, 300 Hz raised ZeroDivisionError or ValueError
    # here and killed the worker, issue 14)
    spec = {"profile": builtin_profile("paper-nominal"), "sequence": SHORT, **kw}
    try:
        simulate(RunSpec(**spec), record=False)
    except (ArithmeticError, ValueError):
        return True
    return False


def test_the_emulation_floor_is_the_torque_resolution_or_the_rigs_friction_floor():
    rig = RigParameters()
    assert IO_TORQUE[0] == 0.01  # the DBC's ShaftTorque resolution (tests/bus checks the DBC)
    assert min_emulated_torque_nm(rig, 90.0) == pytest.approx(rig_friction_floor_nm(rig, 90.0))
    assert 40.0 < min_emulated_torque_nm(rig, 90.0) < 45.0  # 250 N on a lever of ~0.17 m
    frictionless = RigParameters(seal_friction_kinetic_n=0.0, seal_friction_static_n=0.0)
    assert min_emulated_torque_nm(frictionless, 90.0) == MIN_TORQUE_STEPS * 0.01 == 1.0


@pytest.mark.parametrize("torque_nm", [0.0, 5e-324, 1e-300, 0.5, 42.0])
@pytest.mark.parametrize("strategy", ["pressure_limitation", "flow_control"])
def test_a_profile_below_the_floor_is_refused_naming_its_torque(torque_nm, strategy):
    issues = _issues(profile=_flat(torque_nm), strategy=strategy)
    assert [i.loc for i in issues] == [("profile", "torque_nm")]
    assert "below the 42.86 N·m this rig can emulate" in issues[0].reason
    assert "0.01 N·m torque resolution" in issues[0].reason


def test_a_profile_at_the_floor_runs():
    floor = min_emulated_torque_nm(RigParameters(), 90.0)
    assert _issues(profile=_flat(floor * 1.001)) == []
    assert not _crashes(profile=_flat(floor * 1.001))


@pytest.mark.parametrize("rate_hz", [300.0, 333.3, 999.9, 100.5])
def test_a_control_rate_of_no_whole_number_of_plant_steps_is_refused(rate_hz):
    # build_record raises ValueError for these: the worker died of it
    issues = _issues(controller=ControllerSettings(rate_hz=rate_hz))
    assert [i.loc for i in issues] == [("controller", "rate_hz")]
    assert "whole number of the plant's 0.1 ms steps" in issues[0].reason


@pytest.mark.parametrize("rate_hz", [100.0, 250.0, 500.0, 1000.0])
def test_control_rates_of_whole_plant_steps_pass(rate_hz):
    assert _issues(controller=ControllerSettings(rate_hz=rate_hz)) == []


@pytest.mark.parametrize("group, name", [
    ("positioner", "dead_volume_l"), ("positioner", "coupling_stiffness_nm_rad"),
    ("rig", "distributor_flow_l_min"), ("rig", "nominal_torque_nm"),
    ("controller", "reversal_ramp_s"),
])
def test_a_subnormal_parameter_is_refused_naming_it(group, name):
    model = {"positioner": PositionerParameters, "rig": RigParameters,
             "controller": ControllerSettings}[group](**{name: 5e-324})
    issues = _issues(**{group: model})
    assert [i.loc for i in issues] == [(group, name)]
    assert "subnormal" in issues[0].reason


@pytest.mark.parametrize("group, name, value, why", [
    ("rig", "nominal_torque_nm", 1e-300, "non-finite model parameters"),
    ("positioner", "coupling_stiffness_nm_rad", 1e-300, "initial rig angle"),
])
def test_a_failing_set_up_is_blamed_on_the_parameter_whose_default_fixes_it(group, name,
                                                                           value, why):
    model = {"positioner": PositionerParameters, "rig": RigParameters}[group](**{name: value})
    issues = _issues(**{group: model})
    assert [i.loc for i in issues] == [(group, name)]
    assert why in issues[0].reason and "with the default" in issues[0].reason


def test_the_default_actuator_is_nobodys_input_the_profile_is_blamed():
    soft = PositionerParameters(coupling_stiffness_nm_rad=1e-300)
    issues = _issues(positioner=soft, own_positioner=False)
    assert [i.loc for i in issues] == [("profile",)]


def test_every_builtin_profile_runs_with_both_strategies():
    for name in ("paper-nominal", "table1-min", "table1-nominal"):
        for strategy in ("pressure_limitation", "flow_control"):
            assert _issues(profile=builtin_profile(name), strategy=strategy) == [], name

