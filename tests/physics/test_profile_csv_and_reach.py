"""Regressions of the torque-profile audit: the reach check on any finite input and any rig
geometry, the lossless CSV (different angle grids, empty cells), strict CSV numbers, -0.0,
the torque bound and messages that print numbers readably."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from valverig.physics import RigParameters, builtin_profile
from valverig.physics.errors import ProfileError, ReachError
from valverig.physics.kinematics import opening_to_alpha_rad, tau_m
from valverig.physics.profiles import (
    MAX_TORQUE_NM,
    Curve,
    RigReachError,
    TorqueProfile,
    check_reach,
    dead_centre_deg,
    fmt_exact,
    fmt_number,
    make_profile,
    parse_profile_csv,
    pressure_needs,
    read_profile_csv,
)

HEADER = "angle_deg,opening_torque_nm,closing_torque_nm\n"
NEG_RIG = RigParameters(pivot_y_m=-0.379)  # sim-1 with the pivot mirrored below the axis
LONG_NUMBER = re.compile(r"\d{20}")


def _raw(torques: list[float], angles: list[float] | None = None) -> TorqueProfile:
    """A profile built without validation: what an old database row may hold."""
    a = np.asarray(angles if angles is not None else np.linspace(0, 90, len(torques)), float)
    c = Curve(a, np.asarray(torques, float))
    return TorqueProfile("raw", c, c)


# ---- reach: any finite torque -----------------------------------------------------------

def test_reach_of_a_torque_beyond_floating_point_pressure_is_refused_readably():
    # audit 1: 1.7e308 N·m needs inf bar; the check must refuse it, not return inf
    with pytest.raises(RigReachError) as ei:
        check_reach(_raw([1, 1, 1, 1.7e308]), RigParameters())
    assert ei.value.pressure_needed_bar is None
    msg = str(ei.value)
    assert "1.7e+308 N·m at 90 deg" in msg and "more than 1.798e+308 bar" in msg
    assert not LONG_NUMBER.search(msg) and "inf" not in msg


def test_reach_message_prints_a_huge_pressure_with_a_few_digits():
    with pytest.raises(RigReachError) as ei:
        check_reach(_raw([1, 1, 1, 1e300]), RigParameters())
    need = ei.value.pressure_needed_bar
    assert need is not None and math.isfinite(need) and need == pytest.approx(3.8202e298, rel=1e-4)
    msg = str(ei.value)
    assert "1e+300 N·m" in msg and "3.82e+298 bar on the annulus" in msg
    assert not LONG_NUMBER.search(msg)


@settings(max_examples=200, deadline=None)
@given(torques=st.lists(st.floats(0, 1.7976931348623157e308), min_size=2, max_size=8),
       limit=st.floats(10.5, 700.0))
def test_reach_check_is_robust_to_any_finite_torque(torques, limit):
    rig = RigParameters(pressure_limit_bar=limit)
    try:
        need = check_reach(_raw(torques), rig)
    except RigReachError as err:
        p = err.pressure_needed_bar
        assert p is None or (math.isfinite(p) and p > limit)
        assert len(str(err)) < 600 and not LONG_NUMBER.search(str(err))
    else:
        assert math.isfinite(need) and 0.0 <= need <= limit


def test_fmt_number_keeps_ordinary_numbers_and_shortens_huge_ones():
    assert fmt_number(305.64, 1) == "305.6" and fmt_number(5000) == "5000"
    assert fmt_number(1e300) == "1e+300" and fmt_number(1.7e308) == "1.7e+308"
    assert fmt_number(math.inf) == "inf"


# ---- reach: any geometry the rig validation accepts ---------------------------------------

def test_reach_refuses_a_run_through_the_rigs_dead_centre():
    # audit 2: τ < 0 at 100 deg on this rig; the old check took max() of a negative pressure
    # and queued the run with pressure_needed_bar 0.0
    p = make_profile("end-only", [0, 50, 100], [0, 0, 5000], [0, 50, 100], [0, 0, 5000])
    assert float(tau_m(opening_to_alpha_rad(100.0, 100.0), 0.26, 0.379, -0.379)) < 0
    with pytest.raises(RigReachError) as ei:
        check_reach(p, NEG_RIG)
    err = ei.value
    assert err.pressure_needed_bar is None
    assert err.issues[0].loc == ("rig", "pivot_y_m")
    msg = str(err)
    assert "dead centre at 95 deg" in msg and "-0.0153 m at 100 deg" in msg
    assert "|pivot_y_m| < pivot_x_m / tan(50 deg) = 0.318 m" in msg
    # even where the profile needs no torque at all past it, the rig cannot move through it
    zero = make_profile("zero", [0, 100], [0, 0], [0, 100], [0, 0])
    with pytest.raises(RigReachError, match="dead centre"):
        check_reach(zero, NEG_RIG)


def test_reach_on_that_rig_is_exact_for_a_run_short_of_the_dead_centre():
    p = make_profile("80", [0, 40, 80], [0, 0, 5000], [0, 40, 80], [0, 0, 5000])
    tau = float(tau_m(opening_to_alpha_rad(80.0, 80.0), 0.26, 0.379, -0.379))
    expected = 5000 / (tau * NEG_RIG.annulus_area_m2) / 1e5
    with pytest.raises(RigReachError) as ei:
        check_reach(p, NEG_RIG)
    assert ei.value.pressure_needed_bar == pytest.approx(expected)
    assert f"{expected:.1f} bar on the annulus" in str(ei.value)
    assert check_reach(p.scaled(0.05), NEG_RIG) == pytest.approx(0.05 * expected)


def test_a_dead_centre_at_the_runs_end_counts():
    # rig-neg's dead centre is at α = +45 deg, exactly the open end of a 90-deg run
    assert dead_centre_deg(NEG_RIG, 90.0) == pytest.approx(90.0)
    assert dead_centre_deg(NEG_RIG, 80.0) is None
    assert dead_centre_deg(RigParameters(), 100.0) is None  # sim-1: τ > 0 over any run


geometry = st.builds(
    lambda r, xp, yc: RigParameters(crank_radius_m=r, pivot_x_m=xp, pivot_y_m=yc),
    st.floats(0.051, 2.0), st.floats(0.001, 5.0), st.floats(-5.0, 5.0))


@settings(max_examples=300, deadline=None)
@given(rig=geometry, run=st.floats(60.0, 100.0))
def test_dead_centre_matches_the_sign_of_tau_over_the_run(rig, run):
    phi = np.linspace(0.0, run, 2001)
    tau = tau_m(opening_to_alpha_rad(phi, run), rig.crank_radius_m, rig.pivot_x_m,
                rig.pivot_y_m)
    dead = dead_centre_deg(rig, run)
    if dead is None:
        assert (tau > 0).all()
    elif 0.5 < dead < run - 0.5:  # away from the ends, the sampled τ changes sign there
        flips = phi[np.flatnonzero(np.diff(tau > 0))]
        assert len(flips) == 1 and abs(flips[0] - dead) <= run / 2000 + 1e-9


@settings(max_examples=300, deadline=None)
@given(rig=geometry, run=st.floats(60.0, 100.0),
       torques=st.lists(st.floats(0.0, MAX_TORQUE_NM), min_size=2, max_size=12))
def test_a_reached_profile_is_reached_at_every_point_with_a_positive_ratio(rig, run, torques):
    angles = np.linspace(0.0, run, len(torques))
    p = make_profile("g", angles, torques, angles, torques[::-1])
    try:
        need = check_reach(p, rig)
    except ReachError as err:
        assert len(str(err)) < 800 and not LONG_NUMBER.search(str(err))
        return
    phi = np.linspace(0.0, run, 1001)
    assert (tau_m(opening_to_alpha_rad(phi, run), rig.crank_radius_m, rig.pivot_x_m,
                  rig.pivot_y_m) > 0).all()
    for curve, area in ((p.opening, rig.annulus_area_m2), (p.closing, rig.cap_area_m2)):
        tau = tau_m(opening_to_alpha_rad(curve.angle_deg, run), rig.crank_radius_m,
                    rig.pivot_x_m, rig.pivot_y_m)
        assert (curve.torque_nm / (tau * area) / 1e5 <= need * (1 + 1e-12) + 1e-300).all()
    assert need == max(n.pressure_bar for n in pressure_needs(p, rig)) <= rig.pressure_limit_bar


# ---- the torque bound ----------------------------------------------------------------------

def test_torques_above_ten_mega_newton_metres_are_refused_naming_the_point():
    ok = make_profile("max", [0, 90], [0, MAX_TORQUE_NM], [0, 90], [1, 1])
    assert ok.max_torque_nm == 1e7
    with pytest.raises(ProfileError) as ei:
        make_profile("huge", [0, 30, 60, 90], [1, 1, 1, 1.7e308], [0, 90], [1, 1])
    (issue,) = ei.value.issues
    assert issue.loc == ("opening", "torque_nm", 3)
    assert issue.reason.startswith("must be at most 1e+07 N·m") and "got 1.7e+308" in issue.reason
    with pytest.raises(ProfileError) as ei:
        parse_profile_csv(HEADER + "0,1,1\n90,1,10000001\n", "csv")
    assert (ei.value.issues[0].line, ei.value.issues[0].column) == (3, "closing_torque_nm")


# ---- -0.0 and messages -------------------------------------------------------------------

def test_negative_zero_is_stored_as_zero():
    # audit 4: a "-0" torque showed as ETO -0.0
    p = parse_profile_csv(HEADER + "-0,5,1\n90,-0,-0.0\n", "nz")
    for c in (p.opening, p.closing):
        assert all(math.copysign(1.0, x) == 1.0 for x in [*c.angle_deg, *c.torque_nm])
    assert all(math.copysign(1.0, v) == 1.0 for v in p.six_points().values())
    q = make_profile("nz", [0, 90], [-0.0, 1], [0, 90], [1, -0.0])
    assert math.copysign(1.0, q.six_points()["BTO"]) == 1.0
    assert math.copysign(1.0, q.six_points()["BTC"]) == 1.0


def test_end_angle_message_shows_the_difference():
    # audit 7: "(90 vs 90 deg)" for 90 and 90.0000001
    with pytest.raises(ProfileError) as ei:
        make_profile("e", [0, 90], [1, 1], [0, 90.0000001], [1, 1])
    assert "(90 vs 90.0000001 deg)" in str(ei.value)
    with pytest.raises(ProfileError, match=r"got 100.00000000000001"):
        make_profile("e", [0, 100.00000000000001], [1, 1], [0, 90], [1, 1])
    with pytest.raises(ProfileError, match=r"\(45.0000001 then 45\)"):
        make_profile("e", [0, 45.0000001, 45, 90], [1] * 4, [0, 90], [1, 1])
    assert fmt_exact(90.0) == "90" and fmt_exact(1 / 3) == "0.3333333333333333"


# ---- strict numbers ------------------------------------------------------------------------

@pytest.mark.parametrize("cell", ["1_000", "1__0", "١٠", "１０", "0x10", "1e", ".", "+-1",
                                  "1.0.0", "1 000"])
def test_csv_refuses_what_float_would_stretch_to_read(cell):
    # audit 4: float("1_000") == 1000.0; float("١٠") == 10.0
    with pytest.raises(ProfileError) as ei:
        parse_profile_csv(HEADER + f"0,{cell},1\n90,1,1\n", "n")
    issue = ei.value.issues[0]
    assert (issue.line, issue.column) == (2, "opening_torque_nm")
    assert "is not a number" in issue.reason
    if "_" in cell:
        assert "no digit separators" in issue.reason


@pytest.mark.parametrize("cell, value", [("12", 12.0), ("+3", 3.0), ("1.5e3", 1500.0),
                                         ("1E-3", 0.001), (".5", 0.5), ("5.", 5.0),
                                         ("  7  ", 7.0), ('"8"', 8.0)])
def test_csv_reads_plain_decimals(cell, value):
    assert parse_profile_csv(HEADER + f"0,1,1\n90,{cell},1\n", "n").opening.torque_nm[1] == value
    # a sign is a number too: refused as a negative torque, not as text
    with pytest.raises(ProfileError, match="must be >= 0"):
        parse_profile_csv(HEADER + f"0,1,1\n90,-{value!r},1\n", "n")


@pytest.mark.parametrize("cell", ["nan", "NaN", "inf", "-Infinity", "1e400"])
def test_csv_non_finite_values_say_so(cell):
    with pytest.raises(ProfileError, match="must be a finite number"):
        parse_profile_csv(HEADER + f"0,1,{cell}\n90,1,1\n", "n")


# ---- empty cells and the round trip --------------------------------------------------------

def test_an_empty_torque_cell_means_no_point_of_that_run():
    text = HEADER + "0,10,20\n30,,21\n45,11,\n90,12,22\n"
    p = parse_profile_csv(text, "gaps")
    assert p.opening.angle_deg.tolist() == [0, 45, 90]
    assert p.opening.torque_nm.tolist() == [10, 11, 12]
    assert p.closing.angle_deg.tolist() == [0, 30, 90]
    assert p.closing.torque_nm.tolist() == [20, 21, 22]
    runs = read_profile_csv(text)
    assert (runs.opening_lines, runs.closing_lines, runs.rows) == ([2, 4, 5], [2, 3, 5], 4)


@pytest.mark.parametrize("text, where, words", [
    (HEADER + "0,1,1\n30,,\n90,1,1\n", (3, "opening_torque_nm"), "both torque cells"),
    (HEADER + "0,1,1\n30, , \n90,1,1\n", (3, "opening_torque_nm"), "both torque cells"),
    (HEADER + "0,1,1\n,5,5\n90,1,1\n", (3, "angle_deg"), "the angle is empty"),
    (HEADER + "0,1,1\n30,5\n90,1,1\n", (3, None), "expected 3 cells, got 2"),
])
def test_rows_that_still_are_errors(text, where, words):
    with pytest.raises(ProfileError) as ei:
        parse_profile_csv(text, "bad")
    issue = ei.value.issues[0]
    assert (issue.line, issue.column) == where and words in issue.reason


def test_a_run_left_with_one_point_is_refused_as_before():
    with pytest.raises(ProfileError) as ei:
        parse_profile_csv(HEADER + "0,1,1\n45,,1\n90,,1\n", "one")
    assert ei.value.issues[0].loc == ("opening", "angle_deg")
    assert "needs at least 2 points, got 1" in ei.value.issues[0].reason
    # an issue of a point names its own line even when the runs' grids differ
    with pytest.raises(ProfileError) as ei:
        parse_profile_csv(HEADER + "0,1,1\n20,,1\n30,-4,\n90,1,1\n", "neg")
    assert (ei.value.issues[0].line, ei.value.issues[0].column) == (4, "opening_torque_nm")


def _awkward_profile(n: int = 6000) -> TorqueProfile:
    """Two runs of ``n`` points on offset grids, with floats whose %.10g is lossy."""
    run = 90.0 + 1 / 3
    a_open = np.linspace(0.0, run, n)
    a_close = np.concatenate([[0.0], np.sort(np.random.default_rng(7).uniform(
        1e-9, run, n - 2)), [run]])
    t_open = 123456789.123456789 / 1e3 * (1 + np.sin(a_open) / 3) + 1 / 3
    t_close = np.full(n, 1 / 3) * np.arange(1, n + 1) + 1e-7 / 3
    t_close[5] = 0.0
    return make_profile("awkward", a_open, t_open, a_close, t_close)


def test_csv_round_trip_is_lossless_for_different_grids():
    # audit 3: %.10g on the union grid, interpolated, changed every curve
    p = _awkward_profile()
    text = p.to_csv()
    rows = text.splitlines()[1:]
    assert len(rows) == len(np.union1d(p.opening.angle_deg, p.closing.angle_deg)) > 11_000
    assert any(r.endswith(",") for r in rows) and any(",," in r for r in rows)
    q = parse_profile_csv(text, "copy")
    for a, b in ((p.opening, q.opening), (p.closing, q.closing)):
        assert a.angle_deg.tobytes() == b.angle_deg.tobytes()
        assert a.torque_nm.tobytes() == b.torque_nm.tobytes()
    assert q.six_points() == p.six_points()
    assert q.to_csv() == text


def test_csv_of_a_built_in_is_exact_and_has_no_empty_cells():
    p = builtin_profile("paper-nominal")
    text = p.to_csv()
    assert ",," not in text and not any(r.endswith(",") for r in text.splitlines())
    q = parse_profile_csv(text, "copy")
    assert q.opening.torque_nm.tolist() == p.opening.torque_nm.tolist()
    assert q.closing.torque_nm.tolist() == p.closing.torque_nm.tolist()
