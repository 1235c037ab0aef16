"""Linear analysis: eqs. (7)-(9), Fig. 10 fit, eq. (6) node, small gain, loop margins.

Reference numbers: physics.md sec. 4.1, 4.5, 4.6, 4.7 (d), 3.2, 5 and 10. Tolerances follow
the digits printed there (rtol 2e-3 for 4 digits, 5e-3 for 3, half a unit of the last digit
otherwise).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from helpers.reference import assert_printed
from valverig.physics import linear as lin
from valverig.physics.parameters import ControllerSettings, RigParameters
from valverig.physics.profiles import builtin_profile

RIG = RigParameters()
WN = 2 * math.pi * 12.0




P0_RTOL = 4e-4
"""p0 = 9.87 bar abs is printed to 3 digits; c_gas ∝ p0^(1/κ) carries ±3.6e-4 of it."""


@pytest.fixture(scope="module")
def fit() -> lin.Fig10Fit:
    return lin.fit_fig10(complex(-27.9, 36.3), WN)


# --- eqs. (7)-(9) ------------------------------------------------------------------------------


def test_transfer_functions_dc_and_high_frequency_limits():
    k, c, zeta, tau, A = 2.5e-10, 1.0542e-11, 0.7965, 0.2492, RIG.annulus_area_m2
    gref = lin.gref_tf(k, c, WN, zeta, tau, A)
    gpump = lin.gpump_tf(k, c, WN, zeta, tau, A)
    krig = lin.krig_tf(k, c, WN, zeta, tau, A)
    krot = lin.krig_rot_tf(k, c, WN, zeta, tau, A)
    assert isinstance(gref, signal.TransferFunction)
    _, h = signal.freqresp(gref, [1e-6])
    assert_allclose(abs(h[0]), tau * A, rtol=1e-9)  # Gref(0) = τA
    _, h = signal.freqresp(gpump, [1e-6])
    assert_allclose(abs(h[0]), tau * A / k, rtol=1e-9)  # Gpump(0) = τA/k
    _, h = signal.freqresp(krig, [1e-4, 1e5])
    assert_allclose(abs(h[0]), tau * A**2 * 1e-4 / k, rtol=1e-6)  # damper τA²s/k
    assert_allclose(abs(h[1]), tau * A**2 / c, rtol=1e-4)  # eq. (9)
    _, h = signal.freqresp(krot, [1e5])
    assert_allclose(abs(h[0]), lin.krig_rot_high_freq(c, tau, A), rtol=1e-4)
    # the poles of all three are the roots of Δ(s) = c s D(s) + k ωn^2
    assert_allclose(np.sort_complex(gref.poles), np.sort_complex(krig.poles), rtol=1e-9)


def test_routh_limit_matches_the_locus_crossing():
    c = 1e-11
    k_crit = lin.critical_k(c, WN, 0.7965)
    assert_allclose(k_crit / c, 2 * 0.7965 * WN, rtol=1e-12)
    below = lin.root_locus([0.999 * k_crit], c, WN, 0.7965)[0]
    above = lin.root_locus([1.001 * k_crit], c, WN, 0.7965)[0]
    assert below.real.max() < 0 < above.real.max()
    at = lin.root_locus([k_crit], c, WN, 0.7965)[0]
    assert_allclose(at[0].real, 0.0, atol=1e-6)
    assert_allclose(abs(at[0].imag), WN, rtol=1e-9)  # crossing at jωn


def test_transfer_function_rejects_non_positive_compliance():
    with pytest.raises(ValueError, match="c must be"):
        lin.gref_tf(2.5e-10, 0.0, WN, 0.8, 0.25, 1e-3)


# --- Fig. 10, sec. 4.5 ---------------------------------------------------------------------


def test_fig10_fit_recovers_zeta_and_k_over_c_from_the_pole(fit):
    assert_printed(fit.zeta, "0.7965")
    assert_printed(fit.k_over_c, "23.71")
    poles = sorted(fit.poles, key=lambda p: (p.real, p.imag))
    assert_printed(poles[0].real, "-64.32")
    assert_allclose(poles[0].imag, 0.0, atol=1e-9)
    assert_printed(poles[1].real, "-27.90")
    assert_printed(abs(poles[1].imag), "36.30")
    assert_printed(fit.routh_limit_k_over_c, "120.1")
    assert_printed(fit.gain_margin, "5.07")
    assert_printed(fit.bandwidth_hz, "6.97")
    assert_printed(fit.bandwidth_rad_s, "43.8")
    # the paper's own labels of the marked point
    assert_printed(fit.marked_damping, "0.609")
    assert_printed(fit.marked_frequency_rad_s, "45.8")


def test_angle_residuals_at_other_dampings():
    s = complex(-27.9, 36.3)
    for zeta, printed in ((0.7, "-13.1"), (0.75, "-6.2"), (0.8, "0.45")):
        assert_printed(math.degrees(lin.angle_residual(zeta, s, WN)), printed)


def test_fig10_fit_fails_for_an_unreachable_point():
    with pytest.raises(ValueError, match="passes through"):
        lin.fit_fig10(complex(-27.9, 36.3), WN, zeta_bounds=(0.05, 0.7))


# --- eq. (6), sec. 4.6 ---------------------------------------------------------------------


def test_node_compliance_at_design_pressure():
    oil = lin.node_oil_volume_m3(RIG)
    assert_printed(oil * 1e3, "0.65")  # annulus at mid-angle + V_node [L]
    c = lin.node_compliance(150e5, RIG)
    assert_printed(c, "1.0542e-11", rtol=P0_RTOL)
    assert_printed(RIG.relief_gain_m3_s_pa / c, "23.71")


def test_fitted_precharge():
    oil = lin.node_oil_volume_m3(RIG)
    p0 = lin.fit_precharge_pa(2.5e-10, 23.71, 150e5, 1.5e-3, oil, 1.5e9, 1.4)
    assert_printed(p0 / 1e5, "9.87")
    with pytest.raises(ValueError, match="oil alone"):
        lin.fit_precharge_pa(2.5e-10, 1e4, 150e5, 1.5e-3, oil, 1.5e9, 1.4)


SEC_4_6 = {  # P [bar]: c, k/c, (k/c)/(2ξωn), τ0²A_ann²/c, τ0²A_cap²/c, dominant pole
    5.0: ("4.323e-13", "578", "4.8", "3.3e5", "1.4e6", ("32.6", "129.2")),
    12.0: ("6.773e-10", "0.37", "0.003", "214", "891", ("-0.4", None)),
    20.0: ("2.979e-10", "0.84", "0.007", "486", "2025", ("-0.9", None)),
    40.0: ("9.492e-11", "2.63", "0.022", "1525", "6356", ("-2.8", None)),
    75.0: ("3.323e-11", "7.52", "0.063", "4355", "18152", ("-9.2", None)),
    150.0: ("1.054e-11", "23.71", "0.197", "13728", "57222", ("-27.9", "36.3")),
    191.0: ("7.130e-12", "35.06", "0.292", "20298", "84611", ("-19.9", "45.7")),
    305.0: ("3.445e-12", "72.58", "0.604", "42013", "175128", ("-8.2", "62.5")),
}


def test_compliance_table_of_sec_4_6():
    rows = {r.pressure_bar: r for r in lin.compliance_table(RIG)}
    for p, (c, kc, fr, ka, kcap, pole) in SEC_4_6.items():
        r, msg = rows[p], f"{p} bar"
        assert_printed(r.compliance_m3_pa, c, rtol=P0_RTOL, err_msg=msg)
        assert_printed(r.k_over_c, kc, rtol=P0_RTOL, err_msg=msg)
        assert_printed(r.routh_fraction, fr, rtol=P0_RTOL, err_msg=msg)
        assert_printed(r.krig_rot_annulus_nm_rad, ka, rtol=P0_RTOL, err_msg=msg)
        assert_printed(r.krig_rot_cap_nm_rad, kcap, rtol=P0_RTOL, err_msg=msg)
        assert_printed(r.dominant_pole.real, pole[0], rtol=P0_RTOL, err_msg=msg)
        if pole[1] is None:
            assert r.dominant_pole.imag == 0.0
        else:
            assert_printed(r.dominant_pole.imag, pole[1], rtol=P0_RTOL, err_msg=msg)
    # 1. oil alone is unstable for any useful k: k < 5.2e-11 needed
    c_oil = rows[5.0].compliance_m3_pa
    assert_printed(lin.critical_k(c_oil, WN, RIG.relief_damping), "5.2e-11")


def test_krig_rot_at_150_bar_and_strategy_a_mid_angle():
    c = lin.node_compliance(150e5, RIG)
    tau0 = 0.2491611346
    assert_printed(lin.krig_rot_high_freq(c, tau0, RIG.annulus_area_m2), "13728", rtol=P0_RTOL)
    assert_printed(lin.strategy_a_oil_stiffness(0.0, RIG), "1.55e6")


# --- strategy A, sec. 3.1 / 3.2 ------------------------------------------------------------


def test_strategy_a_chamber_pressures_and_gains():
    prof = builtin_profile("paper-nominal")
    op = lin.strategy_a_run(prof, RIG, +1)
    cl = lin.strategy_a_run(prof, RIG, -1)
    ends = [0, 90, 180]  # α = -45 / 0 / +45 deg
    for run, key, printed in ((op, "P_cap_pa", ("16", "53", "16")),
                              (op, "P_ann_pa", ("186", "151", "186")),
                              (cl, "P_cap_pa", ("121", "84", "111")),
                              (cl, "P_ann_pa", ("94", "129", "104"))):
        for i, txt in zip(ends, printed, strict=True):
            assert_printed(run[key][i] / 1e5, txt, err_msg=key)
    k_i = np.concatenate([op["K_I"], cl["K_I"]])
    kv = np.concatenate([op["Kv"], cl["Kv"]])
    drops = np.concatenate([op["drop_cap_pa"], op["drop_ann_pa"], cl["drop_cap_pa"],
                            cl["drop_ann_pa"]]) / 1e5
    assert_printed(k_i.min(), "1.17e5")
    assert_printed(k_i.max(), "1.80e5")
    assert_printed(kv.min(), "3.31")
    assert_printed(kv.max(), "5.03")
    assert_printed(drops.min(), "81")
    assert_printed(drops.max(), "194")


def test_equal_edges_cavitate_above_50_bar_annulus():
    # equal edges: Δp_cap = (A_cap/A_ann)^2 Δp_ann, so P_cap = P_s - 4.17 P_ann
    r = (RIG.cap_area_m2 / RIG.annulus_area_m2) ** 2
    assert_printed(r, "4.17")
    pc, pa = lin.strategy_a_chamber_pressures(-20000.0, +1, RIG, cap_edge_ratio=1.0)
    assert_allclose(pc, 210e5 - r * pa, rtol=1e-12)
    assert_printed(210e5 / r / 1e5, "50")
    # the 2:1 spool: Δp_cap = 1.04 Δp_ann
    assert_printed((RIG.cap_area_m2 / (2 * RIG.annulus_area_m2)) ** 2, "1.04")


def test_strategy_a_stiffness_with_and_without_port_compliance():
    a = np.radians([-45.0, 0.0, 45.0])
    port = lin.strategy_a_oil_stiffness(a, RIG, RIG.port_compliance_m3_pa)
    oil = lin.strategy_a_oil_stiffness(np.radians(np.linspace(-45, 45, 91)), RIG)
    assert_printed(port.min(), "1.71e4")  # sec. 10: α = -45 / 0 / +45 deg
    assert_printed(port.max(), "3.65e4")
    assert_printed(oil.min(), "0.85e6")
    assert_printed(oil.max(), "3.1e6")


# --- small gain, sec. 5 / 4.7 (d) ----------------------------------------------------------


def test_small_gain_check_along_the_nominal_runs():
    sg = lin.small_gain_check(RIG)
    op, cl = sg["opening"], sg["closing"]
    assert_printed(op["peak_krig_rot_min_nm_rad"], "1.75e3")
    assert_printed(cl["peak_krig_rot_min_nm_rad"], "2.16e3")
    assert_printed(op["peak_krig_rot_max_nm_rad"], "1.54e4")
    assert_printed(cl["peak_krig_rot_max_nm_rad"], "1.54e4")
    assert_printed(op["max_ratio"], "0.42")
    assert_printed(op["max_ratio_alpha_deg"], "45")
    assert_printed(cl["max_ratio"], "0.43")
    assert abs(cl["max_ratio_alpha_deg"] - 37.0) <= 0.5 + 1e-9  # on the 0.5-deg grid
    assert_printed(op["max_ratio_at_supply"], "0.38")
    assert_printed(cl["max_ratio_at_supply"], "0.25")
    assert_printed(op["k_pos_supply_min_nm_rad"], "1.1e4")
    assert_printed(op["k_pos_supply_max_nm_rad"], "3.9e5")  # 3.85e5: sec. 5 prints 3.8e5
    assert_printed(op["k_over_c_min"], "2.84")
    assert_printed(op["k_over_c_max"], "24.86")
    assert_printed(cl["k_over_c_min"], "0.87")
    assert_printed(cl["k_over_c_max"], "7.50")
    assert sg["satisfied"]
    assert_printed(sg["max_ratio"], "0.43")


def test_krig_peak_factor_at_the_fig10_point():
    assert_printed(lin.krig_peak_factor(23.71, WN, 0.7965), "1.49")
    small = lin.krig_peak_factor(np.array([1e-3, 23.71]), WN, 0.7965)
    assert_allclose(small[0], 1.0, atol=1e-3)


# --- loops, sec. 4.1 / 3.2 / 10 ------------------------------------------------------------

B_TABLE = {  # P [bar]: crossover [Hz], PM 1 kHz / 500 Hz [deg], GM 1 kHz / 500 Hz
    12: ("1.18", "74", "73", "6.57", "6.24"),
    20: ("1.52", "70", "70", "5.09", "4.84"),
    40: ("1.58", "70", "69", "4.86", "4.62"),
    75: ("1.68", "72", "71", "4.27", "4.06"),
    100: ("1.70", "75", "75", "3.79", "3.62"),
    150: ("1.63", "80", "79", "2.97", "2.87"),
    191: ("1.59", "81", "80", "2.52", "2.47"),
    305: ("1.54", "82", "81", "1.70", "1.76"),
}


def test_strategy_b_margin_table_of_sec_4_1():
    rows = {int(r["pressure_bar"]): r for r in lin.strategy_b_margin_table(RIG)}
    assert set(rows) == set(B_TABLE)
    for p, (fc, pm1, pm5, gm1, gm5) in B_TABLE.items():
        r1, r5, msg = rows[p]["1000hz"], rows[p]["500hz"], f"{p} bar"
        assert_printed(r1["crossover_hz"], fc, err_msg=msg)
        assert_printed(r5["crossover_hz"], fc, err_msg=msg)
        assert_printed(r1["phase_margin_deg"], pm1, err_msg=msg)
        assert_printed(r5["phase_margin_deg"], pm5, err_msg=msg)
        assert_printed(r1["gain_margin"], gm1, err_msg=msg)
        assert_printed(r5["gain_margin"], gm5, err_msg=msg)


def test_strategy_a_margins():
    m1 = lin.strategy_a_margins(RIG, ControllerSettings(), 1000.0)
    m5 = lin.strategy_a_margins(RIG, ControllerSettings(), 500.0)
    assert_printed(m1.crossover_hz, "3.09")
    assert_printed(m5.crossover_hz, "3.09")
    assert_printed(m1.phase_margin_deg, "57.8")
    assert_printed(m5.phase_margin_deg, "56.1")
    assert_printed(m1.gain_margin, "5.14")
    assert_printed(m5.gain_margin, "4.59")


def test_strategy_b_perturbed_valve_and_filter_at_500_hz():
    ps = np.linspace(12.0, 191.0, 19) * 1e5
    wn = [lin.strategy_b_margins(p, RIG, rate_hz=500.0, omega_n_scale=0.8) for p in ps]
    ff = [lin.strategy_b_margins(p, RIG, rate_hz=500.0, filter_scale=0.8) for p in ps]
    assert_printed(min(m.gain_margin for m in wn), "1.84")
    assert_printed(min(m.phase_margin_deg for m in wn), "66")
    assert_printed(min(m.gain_margin for m in ff), "2.40")
    assert_printed(min(m.phase_margin_deg for m in ff), "68")
    # Routh margin with ωn x0.8 against the highest k/c of the nominal runs (24.86)
    assert_printed(lin.routh_limit_k_over_c(0.8 * WN, 0.7965) / 24.86, "3.9")


def test_loop_margins_of_a_known_loop():
    # L = 10/(s (s + 1)): |L| = 1 at ω = 3.084, PM = 17.96 deg, no phase crossover
    m = lin.loop_margins(lambda w: 10.0 / (1j * w * (1j * w + 1.0)), 1e-2, 1e3)
    assert_allclose(m.crossover_hz * 2 * math.pi, 3.0842, atol=1e-4)
    assert_allclose(m.phase_margin_deg, 17.964, atol=1e-3)
    assert math.isinf(m.gain_margin)
