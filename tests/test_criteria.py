"""Criteria: validation, __str__, evaluation and verdicts."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ValidationError

from valverig.criteria import (
    Criteria,
    FinalPositionTolerance,
    StrokeTimeWindow,
    TorqueRmsErrorLimit,
    evaluate,
    verdict,
)

DEMO = {
    "torque_rms_error_pct": {"max": 5, "marginal_above": 4},
    "torque_peak_error_pct": {"max": 15},
    "stroke_time_s": {"min": 8, "max": 14},
    "final_position_error_deg": {"max": 1},
}
GOOD = {"torque_rms_error_nm": 50.0, "torque_rms_error_pct": 1.2, "torque_peak_error_pct": 6.0,
        "stroke_times_s": [11.0, 11.2], "final_position_error_deg": 0.1, "overshoot_deg": 0.2,
        "peak_pressure_bar": 180.0, "stable": True}


def test_str_is_readable():
    assert str(TorqueRmsErrorLimit(max=5)) == "torque RMS error ≤ 5 % of max"
    assert str(TorqueRmsErrorLimit(max=5, marginal_above=4)) == (
        "torque RMS error ≤ 5 % of max (marginal above 4 %)")
    assert str(StrokeTimeWindow(min=8, max=14)) == "each stroke 8–14 s"
    assert str(FinalPositionTolerance(max=1)) == "final position within ±1 deg"
    assert str(Criteria.model_validate({"peak_pressure_bar": {"max": 240}})) == (
        "peak pressure ≤ 240 bar")


def test_good_run_passes_demo_criteria():
    results = evaluate(DEMO, GOOD)
    assert [r["name"] for r in results] == [
        "torque_rms_error_pct", "torque_peak_error_pct", "stroke_times_s[0]", "stroke_times_s[1]",
        "final_position_error_deg"]
    assert verdict(results) == "pass"


@pytest.mark.parametrize("value, outcome", [(3.9, "pass"), (4.0, "pass"), (4.5, "marginal"),
                                            (5.0, "marginal"), (5.01, "fail")])
def test_marginal_band(value, outcome):
    (r,) = evaluate({"torque_rms_error_pct": {"max": 5, "marginal_above": 4}},
                    {"torque_rms_error_pct": value})
    assert r["outcome"] == outcome and r["value"] == value
    assert r["limit"] == {"max": 5.0, "marginal_above": 4.0}


def test_stroke_window_applies_to_each_stroke():
    res = evaluate({"stroke_time_s": {"min": 8, "max": 14, "marginal_above": 13}},
                   {"stroke_times_s": [7.9, 10, 13.5, 14.2]})
    assert [r["outcome"] for r in res] == ["fail", "pass", "marginal", "fail"]
    assert verdict(res) == "fail"


def test_final_position_is_absolute():
    assert evaluate({"final_position_error_deg": {"max": 1}},
                    {"final_position_error_deg": -1.5})[0]["outcome"] == "fail"
    assert evaluate({"final_position_error_deg": {"max": 1}},
                    {"final_position_error_deg": -0.5})[0]["outcome"] == "pass"


@pytest.mark.parametrize("metrics", [{}, {"torque_rms_error_pct": None},
                                     {"torque_rms_error_pct": math.nan},
                                     {"torque_rms_error_pct": "1"},
                                     {"torque_rms_error_pct": True}])
def test_missing_or_non_finite_metric_fails(metrics):
    (r,) = evaluate({"torque_rms_error_pct": {"max": 5}}, metrics)
    assert r["outcome"] == "fail" and r["value"] is None


def test_no_strokes_fails_the_window():
    (r,) = evaluate({"stroke_time_s": {"max": 14}}, {"stroke_times_s": []})
    assert r["outcome"] == "fail"


def test_no_criteria_no_verdict():
    assert evaluate(None, GOOD) == [] and verdict([]) is None
    assert verdict(evaluate({}, GOOD)) is None
    assert not Criteria()


@pytest.mark.parametrize("bad", [
    {"stroke_time_s": {"min": 14, "max": 8}},
    {"stroke_time_s": {}},
    {"stroke_time_s": {"max": 14, "marginal_below": 9}},
    {"torque_rms_error_pct": {"max": 4, "marginal_above": 5}},
    {"torque_rms_error_pct": {"max": -1}},
    {"torque_rms_error_pct": {"max": math.inf}},
    {"torque_rms_error_pct": {"max": math.nan}},
    {"torque_rms_error_pct": {"max": 5, "extra": 1}},
    {"unknown": {"max": 1}},
])
def test_invalid_criteria_are_refused(bad):
    with pytest.raises(ValidationError):
        Criteria.model_validate(bad)


finite = st.floats(min_value=0, max_value=1e6, allow_nan=False, allow_infinity=False)


@given(lo=finite, hi=st.floats(min_value=1e-3, max_value=1e6))
def test_window_valid_iff_min_not_above_max(lo, hi):
    if lo > hi:
        with pytest.raises(ValidationError, match="above max"):
            StrokeTimeWindow(min=lo, max=hi)
    else:
        w = StrokeTimeWindow(min=lo, max=hi)
        assert w.judge(lo).value == "pass" and w.judge(hi).value == "pass"


@given(mx=finite, band=finite, value=st.floats(-1e7, 1e7, allow_nan=False))
def test_upper_limit_outcomes_are_monotonic(mx, band, value):
    if band > mx:
        with pytest.raises(ValidationError):
            TorqueRmsErrorLimit(max=mx, marginal_above=band)
        return
    c = TorqueRmsErrorLimit(max=mx, marginal_above=band)
    o = c.judge(value).value
    expected = "fail" if value > mx else "marginal" if value > band else "pass"
    assert o == expected


@given(outcomes=st.lists(st.sampled_from(["pass", "marginal", "fail"]), max_size=8))
def test_verdict_is_the_worst_outcome(outcomes):
    v = verdict([{"outcome": o} for o in outcomes])
    if not outcomes:
        assert v is None
    else:
        assert v == max(outcomes, key=["pass", "marginal", "fail"].index)
