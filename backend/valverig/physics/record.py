"""The flat SI parameter record handed to the compiled simulator, built from the typed
parameter objects, a profile, a strategy and simulation options.

One numpy structured scalar per run (a batch is an array of them); numba reads the fields by
name. Derived quantities (areas, valve coefficients, discrete filter matrices, the adjustable
compliance of sec. 4.6) are computed here once, never in the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .friction import STRIBECK_SPEED_M_S, STRIBECK_SPEED_RAD_S
from .parameters import ControllerSettings, PositionerParameters, RigParameters
from .profiles import TorqueProfile
from .units import BAR, DEG, L_MIN, LITRE, P_ATM_PA

FIELDS = (
    # strategy and options
    "strategy", "smooth_friction", "seed", "rigid_j", "rigid_c", "io_q",
    # geometry and cylinder
    "R", "xp", "yc", "l0", "S", "A_cap", "A_ann", "V_dead", "Eb", "C_i", "P_max", "run",
    "alpha_c", "alpha_o", "tan_alpha_c",
    # strategy B node
    "V_node", "Q_pump", "k_rv", "wn_rv", "xi_rv", "Q_rv_max", "acc_V0", "acc_p0", "acc_kappa",
    "K_d", "dist_transit", "P_floor",
    # strategy A supply and valve
    "P_set", "V_s", "sacc_V0", "sacc_p0", "c_port", "K_v", "wv", "ev", "C_L",
    # rig mechanics
    "J_r0", "m_p", "J_cyl", "k_j", "c_j", "mu_s_r", "mu_k_r", "r_j_r", "seal_k", "seal_s",
    "seal_visc", "v_st", "w_st",
    # sensors
    "noise", "enc_q",
    # positioner under test
    "a_y", "A_pn", "V_dpn", "n_pn", "T0", "p_sup_abs", "F_s0", "k_s", "C_max", "b_crit", "T_v",
    "Kp_pos", "Ki_pos", "db_pos", "T_pos_ref", "pos_every", "pos_phase", "J_p0", "m_pn", "k_c",
    "c_c", "mu_s_y", "mu_k_y", "r_j_y", "r_roll", "sealpn_k", "sealpn_s", "th_lo", "th_hi",
    "k_stop", "c_stop",
    # controllers
    "h", "n_sub", "Tc", "n_fine_max", "n_fine_min", "fine_adaptive", "wc_A", "revA_delay",
    "revA_ramp", "dp_min_A", "w_B", "kp_max_B", "Psl_max", "revB_hold", "revB_ramp", "revB_tol",
    "a_vel",
    "fAd00", "fAd01", "fAd10", "fAd11", "fBd0", "fBd1",
)
RECORD_DTYPE = np.dtype([(f, np.float64) for f in FIELDS])

FLOW_CONTROL = 1.0
PRESSURE_LIMITATION = 0.0


@dataclass(frozen=True)
class SimOptions:
    """How to simulate: step size, rigid options of sec. 7, friction variant, noise seed."""

    dt_s: float = 1e-4
    seed: int = 1
    rigid_coupling: bool = False
    rigid_joints: bool = False
    smooth_friction: bool = False  # the validation variant of sec. 8.5
    noise: bool = True
    # the positioner's 1 kHz clock runs free of the rig's: its phase against the rig's control
    # period is drawn from the seed (sec. 6.4); False starts both clocks together
    clock_phase: bool = True
    quantisation: bool = True
    io_resolution: bool = True  # round measurements and commands as the rig's I/O does
    # the plant's fine RK4 steps through a Stribeck break-away (physics.md sec. 8.3, 8.5):
    # at most ``fine_steps`` per step of ``dt_s``, as many as keep λ h_f <= 0.25 on the
    # break-away mode (adaptive) or all of them below 10 v_St (False: the earlier scheme)
    fine_steps: int = 32
    adaptive_fine_steps: bool = True
    fine_steps_min: int = 4  # adaptive: at least this many below 10 v_St


@njit(cache=True)
def _tan(x: float) -> float:
    """tan computed by the compiled code (the loop's own libm call, so the constant it reads
    is bit for bit what it would compute itself)."""
    return math.tan(x)


def clock_phase(seed: int, pos_every: int) -> int:
    """The positioner clock's phase [plant steps, 0 .. pos_every-1] for a noise seed: a real
    positioner samples on its own clock, so its phase against the rig's control period is
    one more thing that differs from test to test (splitmix64 of the seed)."""
    z = (int(seed) * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    return int((z ^ (z >> 31)) % pos_every)


def torque_class(profile: TorqueProfile, rig: RigParameters) -> float:
    """s_M: the profile's maximum torque over the rig's nominal torque class (sec. 4.6)."""
    return profile.max_torque_nm / rig.nominal_torque_nm


def _filter_matrices(f_hz: float, zeta: float, Tc: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of x'' = ω^2 (u - x) - 2ζω x' (the torque filter), in closed
    form for ζ < 1 (no matrix exponential: nothing here may wait on a BLAS thread pool):

        Ad = e^{-ζωT} [[c + (ζω/ωd) s, s/ωd], [-(ω^2/ωd) s, c - (ζω/ωd) s]],
        Bd = [1 - Ad00, -Ad10]     (the step response),   c, s = cos ωdT, sin ωdT
    """
    if not 0.0 < zeta < 1.0:
        raise ValueError("the torque filter needs 0 < zeta < 1")
    w = 2 * math.pi * f_hz
    wd = w * math.sqrt(1.0 - zeta * zeta)
    e = math.exp(-zeta * w * Tc)
    c, sn = math.cos(wd * Tc), math.sin(wd * Tc)
    Ad = e * np.array([[c + zeta * w / wd * sn, sn / wd], [-(w * w / wd) * sn,
                                                            c - zeta * w / wd * sn]])
    Bd = np.array([1.0 - Ad[0, 0], -Ad[1, 0]])
    return Ad, Bd


def build_record(
    *,
    strategy: str,
    rig: RigParameters,
    positioner: PositionerParameters,
    controller: ControllerSettings,
    profile: TorqueProfile,
    options: SimOptions,
) -> np.void:
    r = np.zeros((), dtype=RECORD_DTYPE)
    if strategy not in ("pressure_limitation", "flow_control"):
        raise ValueError(f"strategy must be pressure_limitation or flow_control, got {strategy!r}")
    r["strategy"] = FLOW_CONTROL if strategy == "flow_control" else PRESSURE_LIMITATION
    r["smooth_friction"] = float(options.smooth_friction)
    r["io_q"] = float(options.io_resolution)
    r["seed"] = float(options.seed)
    rigid_j = options.rigid_joints or rig.joint_stiffness_n_m is None
    rigid_c = options.rigid_coupling or positioner.coupling_stiffness_nm_rad is None
    r["rigid_j"] = float(rigid_j)
    r["rigid_c"] = float(rigid_c)
    # geometry
    r["R"], r["xp"], r["yc"] = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    r["l0"], r["S"] = rig.l0_m, rig.stroke_m
    r["A_cap"], r["A_ann"] = rig.cap_area_m2, rig.annulus_area_m2
    r["V_dead"] = rig.dead_volume_l * LITRE
    r["Eb"] = rig.bulk_modulus_pa
    r["C_i"] = rig.cylinder_leakage_m3_s_pa
    r["P_max"] = rig.pressure_limit_bar * BAR
    run = profile.run_deg * DEG
    r["run"] = run
    r["alpha_c"], r["alpha_o"] = -0.5 * run, 0.5 * run
    r["tan_alpha_c"] = _tan(-0.5 * run)  # the yoke's y(θ) = a (tan θ - tan θ_c), sec. 6.1
    # B node; adjustable compliance (sec. 4.6 item 3): p0 -> s_M p0, k -> k / s_M
    s_m = torque_class(profile, rig) if rig.adjustable_compliance else 1.0
    r["V_node"] = rig.node_volume_l * LITRE
    r["Q_pump"] = rig.pump_flow_l_min * L_MIN
    r["k_rv"] = rig.relief_gain_m3_s_pa / s_m
    r["wn_rv"] = 2 * math.pi * rig.relief_natural_freq_hz
    r["xi_rv"] = rig.relief_damping
    r["Q_rv_max"] = rig.relief_max_flow_l_min * L_MIN
    r["acc_V0"] = rig.accumulator_volume_l * LITRE
    p0 = rig.accumulator_precharge_bar_abs * BAR * s_m
    r["acc_p0"] = p0
    r["acc_kappa"] = rig.accumulator_kappa
    r["K_d"] = rig.distributor_flow_l_min * L_MIN / math.sqrt(2.0 * BAR)
    r["dist_transit"] = rig.distributor_transit_s
    r["P_floor"] = 1.25 * p0 - P_ATM_PA  # keeps the gas in play (sec. 4.1)
    # A supply and valve
    r["P_set"] = rig.supply_set_bar * BAR
    r["V_s"] = rig.supply_volume_l * LITRE
    r["sacc_V0"] = rig.supply_accumulator_volume_l * LITRE
    r["sacc_p0"] = rig.supply_accumulator_precharge_bar_abs * BAR
    r["c_port"] = rig.port_compliance_m3_pa
    r["K_v"] = rig.valve_nominal_flow_l_min * L_MIN / math.sqrt(rig.valve_nominal_drop_bar * BAR)
    r["wv"] = 2 * math.pi * rig.valve_natural_freq_hz
    r["ev"] = rig.valve_damping
    r["C_L"] = rig.valve_null_leakage_m3_s_pa
    # mechanics
    r["J_r0"], r["m_p"], r["J_cyl"] = (rig.shaft_inertia_kg_m2, rig.piston_mass_kg,
                                       rig.cylinder_inertia_kg_m2)
    r["k_j"] = rig.joint_stiffness_n_m or 0.0
    r["c_j"] = rig.joint_damping_n_s_m
    r["mu_s_r"], r["mu_k_r"] = rig.joint_friction_static, rig.joint_friction_kinetic
    r["r_j_r"] = rig.joint_radius_m
    r["seal_k"], r["seal_s"] = rig.seal_friction_kinetic_n, rig.seal_friction_static_n
    r["seal_visc"] = rig.seal_viscous_n_s_m
    r["v_st"], r["w_st"] = STRIBECK_SPEED_M_S, STRIBECK_SPEED_RAD_S
    r["noise"] = rig.torque_noise_nm if options.noise else 0.0
    r["enc_q"] = 2 * math.pi / rig.encoder_counts if options.quantisation else 0.0
    # positioner under test
    pp = positioner
    r["a_y"] = pp.yoke_arm_m
    r["A_pn"] = math.pi / 4 * pp.piston_bore_m**2
    r["V_dpn"] = pp.dead_volume_l * LITRE
    r["n_pn"], r["T0"] = pp.polytropic_n, pp.supply_temperature_k
    r["p_sup_abs"] = pp.supply_pressure_bar * BAR + P_ATM_PA
    r["F_s0"], r["k_s"] = pp.spring_preload_n, pp.spring_rate_n_m
    r["C_max"], r["b_crit"] = pp.valve_conductance_m3_s_pa, pp.critical_pressure_ratio
    r["T_v"] = pp.valve_time_constant_s
    r["Kp_pos"], r["Ki_pos"] = pp.kp_per_rad, pp.ki_per_rad_s
    r["db_pos"] = 0.5 * pp.dead_band_pct / 100.0 * run  # half of the total band
    r["T_pos_ref"] = pp.setpoint_lag_s
    r["J_p0"], r["m_pn"] = pp.shaft_inertia_kg_m2, pp.piston_mass_kg
    r["k_c"] = pp.coupling_stiffness_nm_rad or 0.0
    r["c_c"] = pp.coupling_damping_nm_s_rad
    r["mu_s_y"], r["mu_k_y"] = pp.joint_friction_static, pp.joint_friction_kinetic
    r["r_j_y"], r["r_roll"] = pp.joint_radius_m, pp.roller_radius_m
    r["sealpn_k"], r["sealpn_s"] = pp.seal_friction_kinetic_n, pp.seal_friction_static_n
    r["th_lo"] = -0.5 * run - pp.travel_stop_margin_deg * DEG
    r["th_hi"] = 0.5 * run + pp.travel_stop_margin_deg * DEG
    r["k_stop"], r["c_stop"] = 1e6, 2e3
    # rates: plant step h, controller period Tc = n_sub h, positioner every pos_every steps
    h = options.dt_s
    n_sub = round(1.0 / (controller.rate_hz * h))
    if n_sub < 1 or abs(n_sub * h * controller.rate_hz - 1.0) > 1e-9:
        raise ValueError("the control period must be a whole number of plant steps")
    pos_every = max(1, round(1.0 / (pp.rate_hz * h)))
    r["h"], r["n_sub"], r["Tc"] = h, n_sub, n_sub * h
    if options.fine_steps < 1:
        raise ValueError("fine_steps must be at least 1")
    r["n_fine_max"] = options.fine_steps
    r["n_fine_min"] = min(max(options.fine_steps_min, 1), options.fine_steps)
    r["fine_adaptive"] = float(options.adaptive_fine_steps)
    r["pos_every"] = pos_every
    r["pos_phase"] = float(clock_phase(options.seed, pos_every)) if options.clock_phase else 0.0
    Tc = n_sub * h
    r["wc_A"] = 2 * math.pi * controller.flow_crossover_hz
    r["revA_delay"], r["revA_ramp"] = (controller.flow_reversal_delay_s,
                                       controller.flow_reversal_ramp_s)
    r["dp_min_A"] = controller.flow_min_edge_drop_bar * BAR
    r["w_B"] = 2 * math.pi * controller.pressure_bandwidth_hz
    r["kp_max_B"] = controller.pressure_kp_max
    r["Psl_max"] = controller.pressure_correction_max_bar * BAR
    r["revB_hold"], r["revB_ramp"] = controller.reversal_hold_s, controller.reversal_ramp_s
    r["revB_tol"] = controller.reversal_tolerance_bar * BAR
    r["a_vel"] = math.exp(-2 * math.pi * controller.velocity_filter_hz * Tc)
    Ad, Bd = _filter_matrices(rig.torque_filter_hz, 0.707, Tc)
    r["fAd00"], r["fAd01"], r["fAd10"], r["fAd11"] = Ad[0, 0], Ad[0, 1], Ad[1, 0], Ad[1, 1]
    r["fBd0"], r["fBd1"] = Bd[0], Bd[1]
    return r[()]


def profile_arrays(profile: TorqueProfile) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both curves on the union of their angle grids (exact for linear interpolation), in rad
    of rig angle α and N·m."""
    ang = np.union1d(profile.opening.angle_deg, profile.closing.angle_deg)
    alpha = (ang - 0.5 * profile.run_deg) * DEG
    return alpha, profile.opening(ang).astype(float), profile.closing(ang).astype(float)
