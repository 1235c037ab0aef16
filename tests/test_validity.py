"""valverig.validity: a verdict's measurement judged valid, degraded or invalid, with its
reasons, by the rig's limits; the verdict said with it."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from valverig.validity import ValidityLimits, judge, verdict_label

RT = {"pacing": "realtime", "period_s": 0.002, "periods": 60_000, "samples": 60_000,
      "max_ms": 2.4, "error_p99_ms": 0.08, "overruns": 0,
      "link": {"resends": 0, "late_samples": 0, "skipped_samples": 0, "jumped_samples": 0}}
CAL_OK = {"state": "valid", "expired": False, "missing_sensors": [], "expired_sensors": []}


def test_a_clean_real_time_run_on_calibrated_sensors_is_valid():
    assert judge(RT, CAL_OK) == ("valid", [])


def test_the_issues_run_653_overruns_and_a_165_ms_period_is_not_a_clean_pass():
    state, reasons = judge({**RT, "overruns": 653, "max_ms": 165.0}, CAL_OK)
    # 1.1 % overruns: degraded; a 165 ms period: beyond the 150 ms invalid limit
    assert state == "invalid"
    assert reasons[0] == "worst control period 165.0 ms"
    assert "653 control-loop overruns (1.1 % of 60000 periods)" in reasons
    assert verdict_label("pass", state, reasons).startswith("PASS — invalid: worst control")


@pytest.mark.parametrize(("overruns", "state"), [(0, "valid"), (60, "valid"),
                                                 (61, "degraded"), (3001, "invalid")])
def test_overruns_by_the_limits(overruns, state):
    assert judge({**RT, "overruns": overruns}, CAL_OK)[0] == state


def test_a_lockstep_run_is_not_judged_by_wall_clock_timing():
    assert judge({**RT, "pacing": "lockstep", "overruns": 50_000, "max_ms": 900.0},
                 CAL_OK) == ("valid", [])


def test_lost_and_late_samples():
    st = {**RT, "link": {**RT["link"], "late_samples": 100, "jumped_samples": 20}}
    assert judge(st, CAL_OK) == ("degraded", ["120 samples lost or late (0.2 %)"])
    st = {**RT, "link": {**RT["link"], "late_samples": 1300}}
    assert judge(st, CAL_OK)[0] == "invalid"


def test_any_saturated_sample_degrades_and_many_invalidate():
    state, reasons = judge({**RT, "saturated": {"torque_nm": 3}}, CAL_OK)
    assert state == "degraded"
    assert reasons == ["torque_nm saturated in 3 samples (0.005 %): at the end of its CAN "
                       "signal's range"]
    assert judge({**RT, "saturated": {"pressure_cap_bar": 1000}}, CAL_OK)[0] == "invalid"


@pytest.mark.parametrize(("cal", "policy", "state", "reason"), [
    ({"state": "none"}, {}, "degraded", "no sensor calibration records"),
    ({"state": "none"}, {"calibration_missing": "invalid"}, "invalid",
     "no sensor calibration records"),
    ({"state": "incomplete", "missing_sensors": ["angle_encoder"]}, {}, "degraded",
     "no calibration record for angle_encoder"),
    ({"state": "expired", "expired": True, "expired_sensors": ["torque_transducer"]},
     {"calibration_expired": "invalid"}, "invalid",
     "calibration expired for torque_transducer"),
])
def test_calibration_by_the_labs_policy(cal, policy, state, reason):
    assert judge(RT, cal, ValidityLimits(**policy)) == (state, [reason])


def test_a_simulated_rig_needs_no_calibration():
    assert judge(RT, {"state": "none"}, simulated_rig=True) == ("valid", [])


def test_the_worst_reason_comes_first():
    state, reasons = judge({**RT, "overruns": 100}, {"state": "none"},
                           ValidityLimits(calibration_missing="invalid"))
    assert state == "invalid" and reasons[0] == "no sensor calibration records"


def test_limits_are_refused_out_of_order_naming_both():
    with pytest.raises(ValidationError, match=r"worst_period_degraded_ms .* is above "
                       "worst_period_invalid_ms"):
        ValidityLimits(worst_period_degraded_ms=200.0)


@pytest.mark.parametrize(("verdict", "validity", "label"), [
    ("pass", "valid", "PASS"), ("pass", None, "PASS"), (None, "degraded", None),
    ("fail", "degraded", "FAIL — degraded: x; y")])
def test_the_label_is_never_a_bare_pass_for_a_run_not_valid(verdict, validity, label):
    assert verdict_label(verdict, validity, ["x", "y"]) == label
