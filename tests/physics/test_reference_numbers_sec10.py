"""The reference numbers of physics.md sec. 10 that no other test reproduced (issue 2, Tests):
safe state (8.7), node heat and the closed-end reversal (4.7, 8.2 step 7), the fast modes of
8.5, the positioner's valve sizing (6.3), the SI reading of Fig. 10 (4.5), and a tight check
of the open-end reversal and of the float residual.

Each number is computed from the project's code and default parameters and asserted to half
a unit of the last digit physics.md prints (:func:`reference.assert_printed`). Where the
project's model gives another number, the test asserts the model's own figure, and the
comment says by how much and why it differs from physics.md's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers.reference import assert_printed
from valverig.physics import RunSpec, simulate
from valverig.physics import flow_budget as fb
from valverig.physics import hydraulic_modes as hm
from valverig.physics import linear as lin
from valverig.physics import positioner as pos
from valverig.physics import safe_state as ss
from valverig.physics.kinematics import tau_m
from valverig.physics.parameters import PositionerParameters, RigParameters
from valverig.physics.plant import plant_advance
from valverig.physics.sequence import MIN_DWELL_S, Cycles
from valverig.physics.state import (
    D_MC,
    U_SAFE,
    U_THREF,
    X_ALPHA,
    X_PN,
)
from valverig.physics.units import BAR, L_MIN

RIG = RigParameters()
POSITIONER = PositionerParameters()
RUN_DEG = 90.0
OMEGA = 0.143  # Table I nominal ramp speed [rad/s]
RAMP_S = math.radians(RUN_DEG) / OMEGA  # 10.98459 s
THREE_ANGLES = np.radians([-45.0, 0.0, 45.0])  # α_c / mid-angle / α_o, as sec. 10 prints them
H = 1e-4  # plant step [s] (sec. 8.5)


# --- safe state, sec. 8.7 --------------------------------------------------------------------


def test_closed_centre_would_trap_296_bar_in_the_annulus_and_222_in_the_cap():
    cc = ss.closed_centre_pressures(RIG, POSITIONER, RUN_DEG)
    assert_printed(cc.opening_torque_nm / 1e3, "9.7")  # the actuator at supply, at α_c
    assert_printed(cc.annulus_pa / BAR, "296")
    assert_printed(cc.cap_pa / BAR, "222")  # the spring alone, at α_o
    # "(370 bound)" is not asserted: physics.md does not say how it is derived and nothing in
    # the project's model gives it (370 is 1.25 x 296, and also 296 + 74.7, ETC's cap
    # pressure, but the spec gives neither reading).
    # the trapped annulus is beyond P_max: the port reliefs would blow; the float centre
    # traps nothing
    assert cc.annulus_pa > RIG.pressure_limit_bar * BAR


def test_float_residual_at_nominal_speed_from_the_plant_laws():
    # physics.md: <= 71 N·m at 0.143 rad/s, <= 337 N·m at 1 rad/s, breakaway 106 N·m. The
    # project's rig friction (friction.rig_friction, the table of sec. 8.3) gives 84 / 407 /
    # 112 N·m, all at τmax (α = -18.6 deg), and those are asserted. The difference is two
    # terms of that table: the seals' viscous 1000 N s/m (1000 τ^2 ω: 9.7 N·m at 0.143 rad/s,
    # 68 at 1 rad/s) and the rod guide μ m_p g τ (3.8 kinetic, 7.7 static). Without them the
    # same functions give 70.5 / 335.8 / 104.0 N·m; adding the joints' friction of the seal
    # force through the pins (μ r_j w F_seal: +0.8 / +0.8 / +2.4) gives exactly the printed
    # 71 / 337 / 106, so that is presumably how the reference script counted them.
    assert_printed(ss.max_float_residual_torque_nm(OMEGA, RIG, RUN_DEG), "84")
    assert_printed(ss.max_float_residual_torque_nm(1.0, RIG, RUN_DEG), "407")
    alpha = np.radians(np.linspace(-45.0, 45.0, 721))
    assert_printed(ss.float_breakaway_torque_nm(alpha, RIG).max(), "112")


def _vented_b_plant():
    """The B plant at the shared initial state (sec. 8.6), then 2 s in the safe state: the
    node is vented and the distributor floats."""
    from test_safe_state import _start

    _, p, x, d, u, scratch = _start("pressure_limitation")
    u[U_SAFE] = 1.0
    plant_advance(x, d, p, u, 20000, scratch)
    return p, x, d, u, scratch


def test_float_residual_in_the_full_plant_follows_the_plant_laws():
    # The positioner ramps the floated rig at 0.143 rad/s for 5 s. The actuator itself
    # stick/slips (sec. 8.3), so M_c swings between the static band and the kinetic value;
    # over whole slip cycles the inertia averages out and the mean torque into the rig is its
    # residual: 88 N·m here against 82 N·m for the quasi-static law averaged over the same
    # angles (the stuck phases hold up to the 112 N·m breakaway, hence +7 %).
    p, x, d, u, scratch = _vented_b_plant()
    assert abs(x[X_PN]) < 0.5 * BAR
    period_s = 0.002
    n_steps = round(period_s / p["h"])
    mc, alpha = [], []
    for k in range(round(5.0 / period_s)):
        u[U_THREF] = p["alpha_c"] + OMEGA * k * period_s
        plant_advance(x, d, p, u, n_steps, scratch)
        mc.append(d[D_MC])
        alpha.append(x[X_ALPHA])
    mc, alpha = np.array(mc[500:]), np.array(alpha[500:])  # after the first 1 s (break-away)
    # the actuator catches up on the setpoint after its break-away: 0.146 rad/s on average
    assert (alpha[-1] - alpha[0]) / (period_s * (len(alpha) - 1)) == pytest.approx(OMEGA,
                                                                                   rel=0.05)
    quasi_static = ss.float_residual_torque_nm(alpha, OMEGA, RIG).mean()
    assert mc.mean() == pytest.approx(quasi_static, rel=0.10)
    # each slip after a stick accelerates the rig shaft: peaks of 250 N·m, still a twentieth
    # of the 5000 N·m the rig held before the safe state
    assert np.abs(mc).max() < 0.1 * 5000.0


# --- node heat and the closed-end reversal, sec. 4.7 / 8.2 step 7 ----------------------------


def test_relief_heat_of_the_nominal_sequence():
    heat = fb.stroke_heat(RIG, None, OMEGA)
    assert_printed(heat.duration_s, "24.96918")
    assert_printed(heat.mean_w / 1e3, "1.5")
    # the peak at the open end: 3.1 kW from the pump at 152.8 bar plus 0.6 kW of braking
    p_open = fb.flow_budget(RIG, None, OMEGA).opening.pressure_max_bar * BAR
    tau_o = tau_m(np.radians(45.0))
    assert_printed(fb.relief_heat_w(p_open, RIG) / 1e3, "3.1")
    rod = RIG.annulus_area_m2 * tau_o * OMEGA
    assert_printed((fb.relief_heat_w(p_open, RIG, rod) - fb.relief_heat_w(p_open, RIG)) / 1e3,
                   "0.6")
    assert_printed(fb.relief_heat_w(RIG.pressure_limit_bar * BAR, RIG) / 1e3, "5.0")
    assert_printed(fb.relief_heat_w(RIG.supply_set_bar * BAR, RIG) / 1e3, "4.2")  # A's supply


def test_relief_heat_of_the_full_model(nominal_b):
    # the simulated relief flow times the node pressure, over the whole nominal run: 1.47 kW,
    # 2 % below the quasi-static 1.51 kW (P_n lags P* in R1, Psl trims the pressure)
    tr = nominal_b.trace
    seq = tr["time_s"] <= nominal_b.sequence.duration_s  # a settle tail, if any, is not heat
    heat_w = (tr["pressure_bar"] * BAR * tr["relief_flow_l_min"] * L_MIN)[seq]
    assert_printed(heat_w.mean() / 1e3, "1.5")


def test_closed_end_reversal_needs_1_09_s():
    rev = fb.closed_end_reversal(RIG)
    assert_printed(rev.switch_pressure_bar, "74.7")
    assert_printed(rev.joined_pressure_bar, "73.6")
    assert_printed(rev.joined_torque_nm, "-2413")
    assert_printed(rev.target_pressure_bar, "152.5")
    assert_printed(rev.charge_time_s, "0.74")
    assert_printed(rev.hold_time_s, "1.09")
    assert rev.hold_time_s < MIN_DWELL_S  # the default and shortest dwell, 1.5 s (sec. 8.6)


def _settled_s(t_s, p_n, p_star, t_from, t_to, tol_pa):
    """First time in [t_from, t_to) after which |P_n - P*| < tol for the rest of the window."""
    m = (t_s >= t_from) & (t_s < t_to)
    out = np.flatnonzero(np.abs(p_n[m] - p_star[m]) >= tol_pa)
    return float(t_s[m][out[-1] + 1]) if len(out) else float(t_s[m][0])


def test_closed_end_reversal_in_the_full_model():
    # second stroke of a two-cycle run: the dwell after the first closing run. The model's
    # actuator rests 0.7 deg past α_c on its way to the stop, so it switches at 73.0 bar (not
    # 74.7) and charges to 154.6 bar (not 152.5); the pump also charges the isolated node
    # during the 50 ms transit, which the derivation leaves out; both within 0.02 s.
    r = simulate(RunSpec(sequence=[Cycles(count=2)]), record=True)
    tr = r.trace
    t = tr["time_s"]
    t_dwell = 1.0 + 2.0 * RAMP_S + 2.0
    settle = _settled_s(t, tr["pressure_bar"] * BAR, tr["pressure_ref_bar"] * BAR,
                        t_dwell + 0.4, t_dwell + 1.45, 1.0 * BAR) - t_dwell
    assert settle == pytest.approx(fb.closed_end_reversal(RIG).hold_time_s, abs=0.02)


def test_open_end_reversal_switches_then_settles_in_the_full_model(nominal_b):
    # physics.md: within 1 bar at 1.22 s, switch 1.30-1.35 s (-0.5 bar), settled at 1.37 s.
    # This model: within 1 bar at 1.16 s, float 1.167-1.215 s, -1.2 bar as the cap joins (the
    # plant's join law, V_cap P_n/(Eb c_node) at α_o), and P_n back within the 1-bar reversal
    # tolerance of P* for good at 1.385 s (seeds 1-6: 1.383-1.387 s). It switches 0.13 s
    # earlier but dips 0.7 bar deeper, so it settles 15 ms after the printed 1.37 s. The
    # tolerance below is that seed spread plus one 2 ms trace sample, with margin.
    tr = nominal_b.trace
    t = tr["time_s"]
    t_hold = 1.0 + RAMP_S
    m = (t >= t_hold) & (t < t_hold + 2.0)
    tt = t[m] - t_hold
    dist = tr["valve_command"][m]
    float_s = tt[np.flatnonzero(dist != 1.0)[0]]
    cap_s = tt[np.flatnonzero(dist == -1.0)[0]]
    assert float_s == pytest.approx(1.167, abs=0.01)
    assert cap_s - float_s == pytest.approx(RIG.distributor_transit_s, abs=0.003)
    settled = _settled_s(tt, tr["pressure_bar"][m] * BAR, tr["pressure_ref_bar"][m] * BAR,
                         cap_s, 1.9, 1.0 * BAR)
    assert settled == pytest.approx(1.385, abs=0.01)


# --- fast modes and step size, sec. 8.5 ------------------------------------------------------


def test_piston_modes_on_the_joint_springs():
    # sec. 10 prints them with Strategy A's figures, at α = -45 / 0 / +45 deg
    k_port = hm.strategy_a_piston_stiffness_n_m(THREE_ANGLES, RIG)
    k_oil = hm.strategy_a_piston_stiffness_n_m(THREE_ANGLES, RIG, port_compliance_m3_pa=0.0)
    f_port = hm.piston_mode_hz(THREE_ANGLES, RIG, k_port)
    f_oil = hm.piston_mode_hz(THREE_ANGLES, RIG, k_oil)
    assert_printed(f_port.min(), "615")
    assert_printed(f_port.max(), "784")
    assert_printed(f_oil.min(), "668")
    assert_printed(f_oil.max(), "801")
    assert_printed(2 * math.pi * max(f_port.max(), f_oil.max()) * H, "0.50")
    # λ = 0.1 (k_j/λ, the compliance row of sec. 8.6): 1942-2484 Hz is the envelope of both
    # variants; c_port alone tops out at 2479 Hz, the 2484 is the oil-only chambers'
    k_lam = RIG.joint_stiffness_n_m / 0.1
    f_lam = np.concatenate([hm.piston_mode_hz(THREE_ANGLES, RIG, k, joint_stiffness_n_m=k_lam)
                            for k in (k_port, k_oil)])
    assert_printed(f_lam.min(), "1942")
    assert_printed(f_lam.max(), "2484")
    assert_printed(2 * math.pi * f_lam.min() * H, "1.22")
    assert_printed(2 * math.pi * f_lam.max() * H, "1.56")


def test_piston_mode_without_oil_is_the_free_two_mass_spring():
    # K_h = 0 at mid-angle: ω^2 = k_j (1/m_p + τ^2/J_r), the textbook 2-DOF result
    tau, J_r = tau_m(0.0), hm.rig_shaft_inertia_kg_m2(0.0, RIG)
    w = math.sqrt(RIG.joint_stiffness_n_m * (1 / RIG.piston_mass_kg + tau**2 / J_r))
    assert hm.piston_mode_hz(0.0, RIG) == pytest.approx(w / (2 * math.pi), rel=1e-12)
    with pytest.raises(ValueError, match="joint stiffness"):
        hm.piston_mode_hz(0.0, RigParameters(joint_stiffness_n_m=None))


def test_float_centre_chamber_would_be_too_fast_for_rk4():
    lam = hm.float_centre_chamber_eigenvalue(RIG, RUN_DEG)
    assert_printed(lam, "3.70e4")
    assert_printed(lam * H, "3.70")
    assert_printed(hm.rk4_real_axis_limit(), "2.79")
    assert lam * H > hm.rk4_real_axis_limit()  # hence algebraic (sec. 8.2 step 7)
    # the same law on A's open cap edge (2 K_v) at the smallest cap volume: oil only 6.76e3,
    # 33.6 1/s with c_port (sec. 8.5)
    k_cap = 2 * lin.valve_edge_coefficient(RIG)
    v_dead = RIG.dead_volume_l * 1e-3
    assert_printed(hm.orifice_chamber_eigenvalue(k_cap, v_dead, RIG), "6.76e3")
    assert_printed(hm.orifice_chamber_eigenvalue(k_cap, v_dead, RIG,
                                                 RIG.port_compliance_m3_pa), "33.6")


# --- positioner sizing, sec. 6.3 -------------------------------------------------------------

THETA_O = math.radians(45.0)


@pytest.fixture(scope="module")
def opening_pressure_pa() -> float:
    # ETO (4000 N·m) resists the opening at α_o, plus the actuator's own kinetic yoke friction
    return pos.opening_air_pressure_pa(THETA_O, 4000.0, POSITIONER, RUN_DEG, OMEGA)


def test_opening_at_the_open_end_needs_5_55_bar(opening_pressure_pa):
    assert_printed(opening_pressure_pa / BAR, "5.55")
    assert opening_pressure_pa < POSITIONER.supply_pressure_bar * BAR


def test_valve_flows_against_the_flow_the_stroke_needs(opening_pressure_pa):
    need = pos.stroke_mass_flow_kg_s(THETA_O, opening_pressure_pa, POSITIONER, RUN_DEG, OMEGA)
    small = pos.fill_mass_flow_kg_s(opening_pressure_pa, POSITIONER, 6e-8)
    booster = pos.fill_mass_flow_kg_s(opening_pressure_pa, POSITIONER)  # C_max = 1.8e-7
    assert_printed(need, "0.0336")
    assert_printed(small, "0.0208")
    assert_printed(booster, "0.0623")
    assert_printed(booster / need, "1.85")
    assert small < need < booster  # 6e-8 lags the ramp


def test_open_end_reversal_vents_2_39_bar_of_32_2_litres(opening_pressure_pa):
    # -4000 -> +3200 N·m (ETO -> BTC) at α_o, vented at full opening from the opening pressure
    vents = {C: pos.reversal_vent(THETA_O, 4000.0, 3200.0, opening_pressure_pa, POSITIONER,
                                  RUN_DEG, C) for C in (6e-8, 1.8e-7)}
    v = vents[1.8e-7]
    assert_printed(v.pressure_drop_pa / BAR, "2.39")
    assert_printed(v.chamber_volume_m3 * 1e3, "32.2")
    assert_printed(v.vented_mass_kg * 1e3, "76")
    # physics.md's 2.00 / 0.67 s are Δm over the flow at the mean pressure, which is what the
    # printed digits reproduce; integrating the chamber law of sec. 6.3 (choked: ṗ ∝ -p, an
    # exponential) takes 1.7 % longer, 2.03 / 0.68 s: ln(p1/p2) against its arithmetic-mean
    # estimate 2 (p1 - p2)/(p1 + p2)
    assert_printed(vents[6e-8].mean_flow_vent_time_s, "2.00")
    assert_printed(v.mean_flow_vent_time_s, "0.67")
    p1 = v.start_pressure_pa + 1e5
    p2 = p1 - v.pressure_drop_pa
    ratio = math.log(p1 / p2) / (2 * (p1 - p2) / (p1 + p2))
    for vent in vents.values():
        assert vent.vent_time_s == pytest.approx(ratio * vent.mean_flow_vent_time_s, rel=1e-6)
    assert_printed(vents[6e-8].vent_time_s, "2.03")
    assert_printed(v.vent_time_s, "0.68")
    assert vents[6e-8].vent_time_s > 2.0 > v.vent_time_s  # 6e-8 needs the whole 2 s hold


# --- Fig. 10 read in SI, sec. 4.5 ------------------------------------------------------------


def test_si_reading_of_the_fig10_gain():
    fit = lin.fit_fig10()
    assert_printed(lin.FIG10_GAIN / fit.k_over_c, "1.594e-10")
    assert_printed(lin.FIG10_GAIN * BAR / L_MIN, "22.7")  # L/min per bar
    # the default relief gain is 15x below that reading (sec. 4.7)
    assert_printed(lin.FIG10_GAIN / RIG.relief_gain_m3_s_pa, "15")
