"""Profiles (six points, CSV, validation, reach) and the sequence vocabulary."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from valverig.physics import RigParameters, builtin_profile, expand, parse_sequence
from valverig.physics.errors import ProfileError, ReachError, SequenceError
from valverig.physics.kinematics import alpha_to_opening_deg, opening_to_alpha_rad
from valverig.physics.profiles import check_reach, make_profile, parse_profile_csv
from valverig.physics.sequence import Cycles, Stroke


def test_six_points_of_the_built_in_profiles():
    assert builtin_profile("paper-nominal").six_points() == pytest.approx(
        {"BTO": 5000, "RTO": 1600, "ETO": 4000, "BTC": 3200, "RTC": 1600, "ETC": 5000})
    for name, s in (("table1-min", 0.2), ("table1-max", 2.0), ("table1-nominal", 1.0)):
        pts = builtin_profile(name).six_points()
        assert pts["BTO"] == pytest.approx(5000 * s)
        assert pts["RTC"] == pytest.approx(1600 * s)


def test_angle_mapping_is_closed_at_zero_and_centred_on_the_rig():
    assert float(opening_to_alpha_rad(0.0, 90.0)) == pytest.approx(-math.pi / 4)
    assert float(opening_to_alpha_rad(90.0, 90.0)) == pytest.approx(math.pi / 4)
    assert float(alpha_to_opening_deg(0.0, 90.0)) == pytest.approx(45.0)


def test_table1_max_needs_a_400_bar_rig_and_the_error_names_point_and_pressure():
    with pytest.raises(ReachError) as ei:
        check_reach(builtin_profile("table1-max"), RigParameters())
    msg = str(ei.value)
    assert "305.6 bar" in msg and "90 deg" in msg and "opening" in msg and "250 bar" in msg
    assert check_reach(builtin_profile("table1-max"),
                       RigParameters(pressure_limit_bar=400)) == pytest.approx(305.6, abs=0.1)


@pytest.mark.parametrize(
    ("angles", "torques", "needle"),
    [
        ([0, 90], [100, float("nan")], "finite"),
        ([0, 90], [100, -1], ">= 0"),
        ([0, 50, 40, 90], [1, 1, 1, 1], "increase strictly"),
        ([0], [1], "at least 2 points"),
        ([5, 90], [1, 1], "start at 0"),
        ([0, 50], [1, 1], "between 60 and 100"),
        ([0, 120], [1, 1], "between 60 and 100"),
    ],
)
def test_bad_profiles_are_refused_with_field_and_reason(angles, torques, needle):
    with pytest.raises(ProfileError) as ei:
        make_profile("x", angles, torques, [0, 90], [1, 1])
    assert needle in str(ei.value)
    assert ei.value.issues[0].loc[0] == "opening"


def test_csv_errors_name_line_and_column():
    text = "angle_deg,opening_torque_nm,closing_torque_nm\n0,100,100\n\n45,abc,90\n90,10,10\n"
    with pytest.raises(ProfileError) as ei:
        parse_profile_csv(text, "v")
    issue = ei.value.issues[0]
    assert (issue.line, issue.column) == (4, "opening_torque_nm")
    assert "not a number" in issue.reason


def test_csv_bom_blank_lines_and_explicit_semicolon_option():
    text = "\ufeffangle_deg;opening_torque_nm;closing_torque_nm\n0;1,5;2\n\n90;3;4,25\n"
    with pytest.raises(ProfileError, match="';' as separator"):
        parse_profile_csv(text, "v")
    p = parse_profile_csv(text, "v", delimiter=";", decimal=",")
    assert p.opening.torque_nm.tolist() == [1.5, 3.0]
    assert p.closing.torque_nm.tolist() == [2.0, 4.25]


def test_csv_missing_header_is_named():
    with pytest.raises(ProfileError, match="header row is missing") as ei:
        parse_profile_csv("0,1,1\n90,2,2\n", "v")
    assert ei.value.issues[0].line == 1


def test_csv_round_trip_of_a_built_in():
    p = builtin_profile("paper-nominal")
    q = parse_profile_csv(p.to_csv(), "copy")
    np.testing.assert_allclose(q.opening.torque_nm, p.opening.torque_nm, rtol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(min_value=0, max_value=2e4), min_size=2, max_size=40),
       st.floats(min_value=60, max_value=100))
def test_any_valid_profile_is_accepted_and_keeps_its_points(torques, run):
    angles = np.linspace(0, run, len(torques))
    p = make_profile("h", angles, torques, angles, torques[::-1])
    assert p.run_deg == pytest.approx(run)
    assert p.max_torque_nm == pytest.approx(max(torques))
    pts = p.six_points()
    assert pts["BTO"] == pytest.approx(torques[0]) and pts["ETC"] == pytest.approx(torques[-1])


def test_sequence_durations_match_physics_md():
    assert expand([Stroke()], 90).duration_s == pytest.approx(24.96918, abs=1e-5)
    assert expand([Stroke(speed_deg_s=0.157 * 180 / math.pi)], 90).duration_s == pytest.approx(
        23.01014, abs=1e-5)
    assert expand([Cycles(count=10, dwell_s=1.5)], 90).duration_s == pytest.approx(
        254.192, abs=1e-3)
    e = expand([Stroke()], 90)
    assert e.kind.tolist() == [0, 1, 0, 1]
    assert e.next_dir.tolist() == [1, 1, -1, -1]  # the open-end hold is a reversal


def test_sequence_validation_names_the_field():
    with pytest.raises(SequenceError, match="dwell_s"):
        parse_sequence([{"type": "cycles", "count": 2, "dwell_s": 1.0}])
    with pytest.raises(SequenceError, match="Extra inputs"):
        parse_sequence([{"type": "hold", "duration_s": 1, "speed": 3}])
    with pytest.raises(SequenceError, match="target_deg"):
        expand(parse_sequence([{"type": "ramp", "target_deg": 95}]), 90)
    steps = parse_sequence([{"type": "hold", "duration_s": 1},
                            {"type": "ramp", "target_deg": 45, "speed_deg_s": 5}])
    assert expand(steps, 90).duration_s == pytest.approx(10.0)


def test_csv_with_old_mac_line_ends_parses():
    # regression: a lone CR made the csv module raise instead of a ProfileError
    text = "angle_deg,opening_torque_nm,closing_torque_nm\r0,1,2\r90,3,4\r"
    assert parse_profile_csv(text, "mac").opening.torque_nm.tolist() == [1.0, 3.0]
    with pytest.raises(ProfileError):
        parse_profile_csv('angle_deg,opening_torque_nm,closing_torque_nm\n"0,1\n', "q")
