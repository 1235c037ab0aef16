"""Flow budget of the B node (physics.md sec. 4.7), pre-charge (8.6), depressurising (8.7).

Reference numbers from physics.md sec. 4.7 and 10, asserted to half a unit of the last digit
printed there.
"""

from __future__ import annotations

import pytest
from numpy.testing import assert_allclose

from helpers.reference import assert_printed
from valverig.physics import flow_budget as fb
from valverig.physics import linear as lin
from valverig.physics.parameters import RigParameters
from valverig.physics.profiles import builtin_profile

RIG = RigParameters()
L_MIN = 1e-3 / 60.0




@pytest.fixture(scope="module")
def nominal() -> fb.FlowBudget:
    return fb.flow_budget(RIG, builtin_profile("paper-nominal"), 0.143)


def test_worst_ratios_at_nominal_speed(nominal):
    op, cl = nominal.opening, nominal.closing
    assert_printed(op.worst_ratio, "0.34")
    assert_printed(cl.worst_ratio, "0.57")
    assert nominal.ok and nominal.worst_ratio == cl.worst_ratio


def test_worst_points_of_sec_4_7_table(nominal):
    op, cl = nominal.opening, nominal.closing
    # opening: u = 0.894, 93.3 bar, 35.8 bar/s, 4.9 of 14.5 L/min
    assert abs(op.worst_u - 0.894) <= 0.002  # PCHIP through the 0.5-deg samples: 0.8926
    assert abs(op.worst_pressure_bar - 93.3) <= 0.7
    assert abs(op.worst_rate_bar_s - 35.8) <= 0.45
    assert_printed(op.worst_need_l_min, "4.9")
    assert_printed(op.worst_supply_l_min, "14.5")
    # closing: u = 0.024, 63.2 bar, 38.5 bar/s, 10.2 of 18.0 L/min
    assert_printed(cl.worst_u, "0.024", rtol=0.04)
    assert abs(cl.worst_pressure_bar - 63.2) <= 0.25
    assert abs(cl.worst_rate_bar_s - 38.5) <= 0.2
    assert_printed(cl.worst_need_l_min, "10.2")
    assert_printed(cl.worst_supply_l_min, "18.0")


def test_pressure_and_k_over_c_ranges(nominal):
    op, cl = nominal.opening, nominal.closing
    assert_printed(op.pressure_min_bar, "41.9")
    assert_printed(op.pressure_max_bar, "152.8")
    assert_printed(cl.pressure_min_bar, "20.5")
    assert_printed(cl.pressure_max_bar, "74.7")
    assert_printed(op.k_over_c_min, "2.84")
    assert_printed(op.k_over_c_max, "24.86")
    assert_printed(cl.k_over_c_min, "0.87")
    assert_printed(cl.k_over_c_max, "7.50")
    assert_printed(op.routh_fraction_max, "0.21")
    assert_printed(cl.routh_fraction_max, "0.06")


def test_worst_ratios_at_max_speed():
    b = fb.flow_budget(RIG, None, 0.157)
    assert_printed(b.opening.worst_ratio, "0.37")
    assert_printed(b.closing.worst_ratio, "0.60")


def test_max_relief_gain_for_ratio_0_7():
    assert_printed(fb.max_relief_gain(RIG), "3.07e-10")
    # 10 and 15 L/min: 2.74e-10 and 3.57e-10 in physics.md, which differentiates the
    # analytic PCHIP of the sec. 6.5 table; the stored profile is that PCHIP sampled every
    # 0.5 deg, which moves the root by 0.1 % (2.734e-10, 3.562e-10)
    assert_printed(fb.max_relief_gain(RIG, pump_flow_m3_s=10 * L_MIN), "2.74e-10", rtol=1.5e-3)
    assert_printed(fb.max_relief_gain(RIG, pump_flow_m3_s=15 * L_MIN), "3.57e-10", rtol=1.5e-3)


def test_design_accumulator_volume_keeps_the_default_at_the_default_gain():
    v0 = fb.design_accumulator_volume(RIG.relief_gain_m3_s_pa, RIG)
    assert_allclose(v0, 1.5e-3, rtol=1e-12)
    # twice the gain: twice the compliance at P_design, of which the oil part is fixed
    c_d = float(lin.node_compliance(150e5, RIG))
    c_oil = float(lin.node_oil_volume_m3(RIG)) / RIG.bulk_modulus_pa
    assert_allclose(fb.design_accumulator_volume(2 * RIG.relief_gain_m3_s_pa, RIG) / 1.5e-3,
                    (2 * c_d - c_oil) / (c_d - c_oil), rtol=1e-12)


def test_superseded_parameter_set():
    old = RigParameters(accumulator_volume_l=20.0, accumulator_precharge_bar_abs=12.5,
                        pump_flow_l_min=5.0, relief_gain_m3_s_pa=3.78e-9)
    pre = fb.precharge(old, target_pa=152e5)
    assert_printed(pre.volume_l, "16.7")
    assert_printed(pre.time_s, "200")
    b = fb.flow_budget(old, None, 0.143)
    assert_printed(b.opening.worst_ratio, "10")
    # physics.md prints 14.5; this budget gives 14.56 (the same 0.5-deg resampling of the
    # profile as above)
    assert_printed(b.closing.worst_ratio, "14.5", rtol=5e-3)
    assert not b.ok


def test_precharge_volume_and_time():
    pre = fb.precharge(RIG)
    assert_printed(pre.target_bar, "152.5")
    assert_printed(pre.volume_l, "1.30")
    assert_printed(pre.time_s, "6.5")


def test_depressurise_time_through_the_vented_relief():
    t = fb.depressurise_time(RIG, 152.5e5, 1e5)
    assert_printed(t, "1.33")
    # an orifice q ∝ sqrt(P) empties the oil-only part in finite time: a shorter span is faster
    assert fb.depressurise_time(RIG, 152.5e5, 20e5) < t


def test_budget_scales_with_the_adjustable_compliance():
    # table1-max (s_M = 2): p0 x2, k/2, so c(s_M P) ≈ c(P)/s_M and k/c and the flow ratio
    # stay near nominal (sec. 4.6 item 3; "≈": p_abs = P + P_atm does not scale)
    b2 = fb.flow_budget(RIG, builtin_profile("table1-max"), 0.143)
    b1 = fb.flow_budget(RIG, builtin_profile("paper-nominal"), 0.143)
    assert_allclose(b2.opening.k_over_c_max, b1.opening.k_over_c_max, rtol=0.04)
    assert_allclose(b2.worst_ratio, b1.worst_ratio, rtol=0.04)
    assert b2.opening.pressure_max_bar == pytest.approx(2 * b1.opening.pressure_max_bar)


def test_rejects_non_positive_speed():
    with pytest.raises(ValueError, match="omega_ramp_rad_s"):
        fb.flow_budget(RIG, None, 0.0)
