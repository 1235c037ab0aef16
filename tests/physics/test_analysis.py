"""Rig sizing and the analysis report: eq. (1), eq. (4) with friction, the report's shape
and the figure (physics.md sec. 2.2, 2.3, 8.3, 10)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from helpers.reference import assert_printed
from valverig.physics import analysis as an
from valverig.physics.kinematics import cylinder_length_m, tau_m
from valverig.physics.parameters import RigParameters
from valverig.physics.profiles import make_profile

RIG = RigParameters()
DEG = math.pi / 180.0




@pytest.fixture(scope="module")
def report() -> dict:
    return an.analysis_report()


# --- eq. (1), sec. 2.2 ---------------------------------------------------------------------


def test_transmission_values():
    for a, t, l in ((-45, "0.2148", "0.1986"), (0, "0.2492", "0.3955"), (45, "0.1714", "0.5641")):
        assert_printed(tau_m(a * DEG), t, err_msg=f"tau at {a} deg")
        assert_printed(cylinder_length_m(a * DEG), l, err_msg=f"l at {a} deg")


def test_tau_max_is_r_at_minus_18_56_deg():
    a, t = an.tau_max(RIG)
    assert_printed(a / DEG, "-18.56")
    assert_allclose(t, RIG.crank_radius_m, rtol=1e-12)


def test_tau_is_dl_dalpha():
    assert an.tau_derivative_error(RIG) <= 2e-9


def test_rod_mid_stroke():
    assert_printed(an.rod_mid_stroke_alpha(RIG, 90.0) / DEG, "-3.2")


@pytest.mark.parametrize(("run", "closed", "mid", "open_"), [
    (80, "140.3", "131.4", "179.6"),
    (90, "152.5", "131.4", "191.0"),
    (100, "174.0", "131.4", "204.6"),
])
def test_pressure_for_5000_nm_on_the_annulus(run, closed, mid, open_):
    for a, printed in ((-run / 2, closed), (0.0, mid), (run / 2, open_)):
        assert_printed(an.pressure_for_torque_pa(5000.0, a * DEG, RIG) / 1e5, printed,
                       err_msg=f"{run}-deg run at {a} deg")


def test_bore_side_needs_about_half():
    p_ann = an.pressure_for_torque_pa(5000.0, -45 * DEG, RIG)
    p_cap = an.pressure_for_torque_pa(5000.0, -45 * DEG, RIG, "cap")
    assert_printed(p_cap / 1e5, "74.7")
    assert_printed(p_cap / p_ann, "0.49")


@pytest.mark.parametrize(("run", "kinetic", "static", "seal"), [
    (90, "148.8", "145.1", "147.1"),
    (100, "168.4", "162.9", "166.8"),
])
def test_closed_end_with_rig_friction(run, kinetic, static, seal):
    p = an.closed_end_pressures_bar(RIG, run, 5000.0)
    assert_printed(p["kinetic_joints"], kinetic)
    assert_printed(p["static_joints"], static)
    assert_printed(p["kinetic_joints_and_seal"], seal)
    assert p["static_joints"] < p["kinetic_joints_and_seal"] < p["kinetic_joints"] < p["ideal"]


def test_rig_joint_friction_torque_at_the_closed_end():
    # 121 Nm kinetic (2.4 %), 243 Nm static at 5000 Nm (sec. 2.3, 8.3)
    a = -45 * DEG
    p_ideal = an.pressure_for_torque_pa(5000.0, a, RIG)
    p_k = an.pressure_for_torque_pa(5000.0, a, RIG, mu=0.15)
    p_s = an.pressure_for_torque_pa(5000.0, a, RIG, mu=0.3)
    scale = tau_m(a) * RIG.annulus_area_m2
    assert_printed((p_ideal - p_k) * scale, "121")
    assert_printed((p_ideal - p_s) * scale, "243")


# --- the report ------------------------------------------------------------------------------


def test_report_is_plain_json(report):
    text = json.dumps(report, allow_nan=False)
    assert json.loads(text) == report


def test_report_transmission_covers_the_run_one_degree_apart(report):
    rows = report["transmission"]
    assert len(rows) == 91
    assert set(rows[0]) >= {"angle_deg", "alpha_rad", "cylinder_length_m", "tau_m"}
    assert [r["angle_deg"] for r in rows] == [float(i) for i in range(91)]
    assert_allclose(rows[0]["alpha_rad"], -45 * DEG, rtol=1e-12)
    assert_printed(rows[0]["tau_m"], "0.2148")
    assert_printed(rows[45]["cylinder_length_m"], "0.3955")
    assert_printed(rows[-1]["tau_m"], "0.1714")


def test_report_pressure_for_torque(report):
    rows = report["pressure_for_torque"]
    assert [r["angle_deg"] for r in rows] == [0.0, 45.0, 90.0]
    assert all(r["torque_nm"] == 5000.0 for r in rows)
    for r, printed in zip(rows, ("152.5", "131.4", "191.0"), strict=True):
        assert_printed(r["pressure_bar"], printed)


def test_report_relief_valve(report):
    rv = report["relief_valve"]
    assert rv["k_m3_s_pa"] == 2.5e-10
    assert_allclose(rv["omega_n_rad_s"], 2 * math.pi * 12, rtol=1e-12)
    assert rv["zeta"] == 0.7965
    assert_printed(rv["compliance_m3_pa"], "1.0542e-11", rtol=4e-4)
    poles = sorted(rv["closed_loop_poles_rad_s"])
    assert_printed(poles[0][0], "-64.3")
    assert_printed(poles[1][0], "-27.9")
    assert_printed(abs(poles[1][1]), "36.3")
    assert_printed(rv["critical_k_m3_s_pa"] / rv["k_m3_s_pa"], "5.07")
    assert_printed(rv["pump_offset_bar"], "8.0")
    assert_printed(rv["krig_damping_nm_s_rad"], "579")


def test_report_fig10_krig_and_flow_budget(report):
    f = report["fig10_fit"]
    assert_printed(f["zeta"], "0.7965")
    assert_printed(f["k_over_c"], "23.71")
    kr = report["krig_rot_nm_rad"]
    assert_printed(kr["strategy_b_150bar"], "13728", rtol=4e-4)
    assert_printed(kr["strategy_a_mid_run"], "1.55e6")
    assert_printed(kr["strategy_a_mid_run_with_port"], "3.65e4")
    b = report["flow_budget"]
    assert_printed(b["nominal"]["opening"]["worst_ratio"], "0.34")
    assert_printed(b["nominal"]["closing"]["worst_ratio"], "0.57")
    assert_printed(b["max_speed"]["closing"]["worst_ratio"], "0.60")
    assert_printed(b["max_relief_gain_m3_s_pa"], "3.07e-10")
    assert_printed(b["precharge"]["volume_l"], "1.30")
    assert_printed(b["depressurise_time_s"], "1.33")
    assert_printed(report["small_gain"]["max_ratio"], "0.43")
    loops = report["loop_margins"]
    assert_printed(loops["strategy_a"]["1000hz"]["phase_margin_deg"], "57.8")
    b150 = next(r for r in loops["strategy_b"] if r["pressure_bar"] == 150.0)
    assert_printed(b150["500hz"]["gain_margin"], "2.87")


def test_report_for_another_geometry_and_profile():
    rig = RigParameters(crank_radius_m=0.30, pivot_x_m=0.42, pivot_y_m=0.10)
    phi = np.linspace(0.0, 100.0, 11)
    torque = 3000.0 + 1500.0 * np.cos(np.linspace(0, 2 * np.pi, 11))
    prof = make_profile("wide", phi, torque, phi, 0.9 * torque)
    rep = an.analysis_report(rig, prof)
    assert len(rep["transmission"]) == 101
    assert rep["transmission"][-1]["angle_deg"] == 100.0
    a_c = -50 * DEG
    assert_allclose(rep["transmission"][0]["tau_m"], tau_m(a_c, 0.30, 0.42, 0.10), rtol=1e-12)
    expected = 5000.0 / (tau_m(a_c, 0.30, 0.42, 0.10) * rig.annulus_area_m2) / 1e5
    assert_allclose(rep["pressure_for_torque"][0]["pressure_bar"], expected, rtol=1e-12)
    # adjustable compliance (sec. 4.6 item 3): s_M = 4500/5000, k → k/s_M
    assert rep["inputs"]["s_m"] == pytest.approx(0.9)
    assert_allclose(rep["relief_valve"]["k_m3_s_pa"], 2.5e-10 / 0.9, rtol=1e-12)
    json.dumps(rep, allow_nan=False)


def test_plot_writes_a_png(report, tmp_path):
    out = tmp_path / "analysis.png"
    assert an.plot_analysis(report, out) == str(out)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 20_000


def test_plot_rejects_other_inputs(tmp_path):
    with pytest.raises(TypeError):
        an.plot_analysis(42, tmp_path / "x.png")
