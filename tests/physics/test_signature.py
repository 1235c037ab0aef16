"""Signature deviation against a golden run (issue 17, item 5): known answers on synthetic
strokes, partial overlap, an angle that goes back and forth, NaNs, and no overlap at all."""

from __future__ import annotations

import numpy as np
import pytest

from valverig.physics.signature import (
    GoldenRun,
    deviation_metrics,
    golden_signature,
    signature_deviation,
    stroke_direction,
)

M_MAX = 5000.0


def _strokes(n: int = 2001, lo: float = 0.0, hi: float = 90.0, offset_open: float = 0.0,
             offset_close: float = 0.0, hold: int = 200):
    """A hold, an opening ramp lo -> hi, a hold, a closing ramp hi -> lo: (angle, torque,
    setpoint); the torque depends on angle and direction (as a valve's does)."""
    up = np.linspace(lo, hi, n)
    dn = up[::-1]
    sp = np.concatenate([np.full(hold, lo), up, np.full(hold, hi), dn])
    a = sp.copy()
    m = np.concatenate([np.full(hold, 3000.0), 3000 + 1000 * np.cos(np.radians(up)) + offset_open,
                        np.full(hold, 2000.0), 2500 + 800 * np.cos(np.radians(dn)) + offset_close])
    return a, m, sp


def test_stroke_direction_follows_the_setpoint():
    d = stroke_direction(np.array([0.0, 0.0, 1.0, 2.0, 2.0, 1.0, np.nan, 0.0]))
    assert d.tolist() == [0, 0, 1, 1, 0, -1, 0, 0]


def test_the_same_signature_deviates_by_zero():
    a, m, sp = _strokes()
    g = golden_signature(a, m, sp)
    res = signature_deviation(g, a, m, sp, max_torque_nm=M_MAX)
    assert res.reason is None
    assert res.deviation_pct == 0.0
    # 0.5 deg bins over 90 deg: 181 opening (90.0 is a bin of its own), 180 closing (its
    # first sample, at 90.0, is where the setpoint still held)
    assert res.bins == 181 + 180


def test_a_constant_offset_of_two_percent_of_max_gives_two():
    a, m, sp = _strokes()
    g = golden_signature(a, m, sp)
    off = 0.02 * M_MAX
    _, m2, _ = _strokes(offset_open=off, offset_close=off)
    res = signature_deviation(g, a, m2, sp, max_torque_nm=M_MAX)
    np.testing.assert_allclose(res.deviation_pct, 2.0, rtol=1e-9)
    np.testing.assert_allclose([res.opening_pct, res.closing_pct], [2.0, 2.0], rtol=1e-9)


def test_the_strokes_combine_as_one_rms():
    a, _, sp = _strokes()
    lin = 1000.0 + 10.0 * a
    g = golden_signature(a, lin, sp)
    d = stroke_direction(sp)
    run = lin + np.where(d > 0, 0.03 * M_MAX, np.where(d < 0, 0.04 * M_MAX, 0.0))
    res = signature_deviation(g, a, run, sp, max_torque_nm=M_MAX)
    n_up, n_dn = 181, 180  # angle bins, as above: each angle counts once
    expected = np.sqrt((n_up * 3.0**2 + n_dn * 4.0**2) / (n_up + n_dn))
    np.testing.assert_allclose(res.deviation_pct, expected, rtol=1e-9)
    np.testing.assert_allclose([res.opening_pct, res.closing_pct], [3.0, 4.0], rtol=1e-9)


def test_only_the_angles_the_golden_run_covers_count():
    ga, _, gsp = _strokes(lo=0.0, hi=45.0)
    lin_g = 1000.0 + 10.0 * ga
    g = golden_signature(ga, lin_g, gsp)
    a, _, sp = _strokes(lo=0.0, hi=90.0)
    # within 0..46 deg the run matches, beyond it is far off: ignored (the golden run's
    # last bin is 45.0-45.5 deg)
    run = np.where(a < 46.0, 1000.0 + 10.0 * a, 9000.0)
    res = signature_deviation(g, a, run, sp, max_torque_nm=M_MAX)
    assert res.deviation_pct == pytest.approx(0.0, abs=1e-9)
    assert res.bins == 91 + 90  # the golden run's bins from 0 to 45 deg (as above)


def test_an_angle_that_goes_back_and_forth_within_a_stroke_is_averaged_per_bin():
    t = np.linspace(0.0, 1.0, 20001)
    sp = 90.0 * t  # one opening stroke
    a = sp + 0.8 * np.sin(2 * np.pi * 40 * t)  # the valve jitters by ±0.8 deg: not monotonic
    assert np.any(np.diff(a) < 0)
    m = 1000.0 + 10.0 * a
    g = golden_signature(a, m, sp)
    assert np.all(np.diff(g.opening.angle_deg) > 0)
    res = signature_deviation(g, a, m + 100.0, sp, max_torque_nm=M_MAX)
    np.testing.assert_allclose(res.deviation_pct, 2.0, atol=1e-6)
    assert res.closing_pct is None


def test_nans_are_left_out():
    a, _, sp = _strokes()
    lin = 1000.0 + 10.0 * a
    g_m = lin.copy()
    g_m[::7] = np.nan
    g = golden_signature(a, g_m, sp)
    run = lin + 0.01 * M_MAX
    run[::5] = np.nan
    a2 = a.copy()
    a2[3::11] = np.nan
    res = signature_deviation(g, a2, run, sp, max_torque_nm=M_MAX)
    np.testing.assert_allclose(res.deviation_pct, 1.0, rtol=1e-9)


def test_no_overlap_gives_no_number_but_a_reason():
    ga, _, gsp = _strokes(lo=0.0, hi=30.0)
    g = golden_signature(ga, 1000.0 + ga, gsp)
    a, _, sp = _strokes(lo=50.0, hi=90.0)
    res = signature_deviation(g, a, 1000.0 + a, sp, max_torque_nm=M_MAX)
    assert res.deviation_pct is None and res.bins == 0
    assert "overlaps" in res.reason
    # a golden run that never moved has no stroke to compare with
    still = golden_signature(np.zeros(50), np.ones(50), np.zeros(50))
    res = signature_deviation(still, a, 1000.0 + a, sp, max_torque_nm=M_MAX)
    assert res.deviation_pct is None and "no stroke" in res.reason


def test_the_metrics_name_the_golden_run_and_say_why_when_it_is_unavailable():
    a, m, sp = _strokes()
    trace = {"angle_deg": a, "torque_nm": m, "setpoint_deg": sp}
    got = deviation_metrics(GoldenRun(7, golden_signature(a, m, sp)), trace,
                            max_torque_nm=M_MAX)
    assert got["signature_deviation_pct"] == pytest.approx(0.0, abs=0.01)
    assert got["signature_deviation"]["golden_run_id"] == 7
    assert got["signature_deviation"]["reason"] is None
    missing = deviation_metrics(GoldenRun(7, None, "run 7 has no trace"), trace,
                                max_torque_nm=M_MAX)
    assert missing["signature_deviation_pct"] is None
    assert missing["signature_deviation"]["reason"] == "run 7 has no trace"


def test_bad_arguments_are_refused_with_their_names():
    with pytest.raises(ValueError, match="bin_deg"):
        golden_signature([0.0], [0.0], [0.0], bin_deg=0.0)
    with pytest.raises(ValueError, match="one length"):
        golden_signature([0.0, 1.0], [0.0], [0.0, 1.0])
