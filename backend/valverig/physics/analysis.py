"""Rig sizing and linear-analysis report (``valverig analyze``) and its figure.

Collects eq. (1) (transmission l, τ and the pressure eq. (4) needs for a torque), the Fig. 10
fit of Gref (eqs. (7)-(8)), the node compliance of eq. (6), Krig of eq. (9), the small-gain
check of sec. 5, the flow budget of sec. 4.7 and the loop margins of sec. 3.2 / 4.1 into one
JSON-serialisable dict (plain floats and lists, SI unless the key names a unit).

Pressure for a torque at the closed end with the rig's own friction (sec. 2.3, 8.3): the rig
is a brake, so joint and seal friction add to the hydraulic torque,

    τ A P + μ r_j |F| w(α) + τ F_seal = M,   w = 1 + |ψ' - 1| + |ψ'|,   |F| = M/τ

with μ [-] the joint friction coefficient, r_j [m] the joint radius, F_seal [N] the seal
friction, ψ' [-] the cylinder-axis rate; the joints' normal load is taken at the ideal force
M/τ (first order in μ).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from . import flow_budget as fb
from . import linear as lin
from .kinematics import cylinder_length_m, opening_to_alpha_rad, psi_rate, tau_m
from .parameters import ControllerSettings, PositionerParameters, RigParameters
from .profiles import TorqueProfile, builtin_profile
from .units import BAR, DEG, L_MIN

# ---------------------------------------------------------------------------------------------
# sizing: eq. (1) and eq. (4)


def _run_grid(run_deg: float, step_deg: float) -> np.ndarray:
    """Opening angles 0, step, 2 step, ... and the run's end [deg]."""
    if not step_deg > 0:
        raise ValueError(f"step_deg must be positive, got {step_deg!r}")
    phi = np.arange(0.0, run_deg + 1e-9 * step_deg, step_deg)
    if run_deg - phi[-1] > 1e-9 * step_deg:
        phi = np.append(phi, run_deg)
    return np.minimum(phi, run_deg)


def transmission_table(rig: RigParameters, run_deg: float, step_deg: float = 1.0) -> list[dict]:
    """l(α) (1a) and τ(α) (1b) over the whole run, ``step_deg`` apart; angle_deg is the valve
    opening angle (0 = closed), α = opening - run/2 [rad]."""
    phi = _run_grid(run_deg, step_deg)
    alpha = opening_to_alpha_rad(phi, run_deg)
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    l = cylinder_length_m(alpha, R, xp, yc)
    tau = tau_m(alpha, R, xp, yc)
    return [{"angle_deg": float(p), "alpha_rad": float(a), "cylinder_length_m": float(x),
             "tau_m": float(t)} for p, a, x, t in zip(phi, alpha, l, tau, strict=True)]


def pressure_for_torque_pa(torque_nm, alpha_rad, rig: RigParameters, area: str = "annulus",
                           mu: float = 0.0, seal_force_n: float = 0.0):
    """Pressure [Pa] on ``area`` ("annulus" or "cap") that resists ``torque_nm`` at α (eq. (4)),
    less the rig's friction (a brake, see the module docstring): μ r_j (M/τ) w(α) + τ F_seal.
    With mu = seal_force_n = 0 this is Pstat = M/(τ A)."""
    A = rig.annulus_area_m2 if area == "annulus" else rig.cap_area_m2
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    tau = tau_m(alpha_rad, R, xp, yc)
    ps = psi_rate(alpha_rad, R, xp, yc)
    w = 1.0 + np.abs(ps - 1.0) + np.abs(ps)
    M = np.asarray(torque_nm, dtype=float)
    friction = mu * rig.joint_radius_m * np.abs(M / tau) * w + tau * seal_force_n
    return (M - friction) / (tau * A)


def closed_end_pressures_bar(rig: RigParameters, run_deg: float,
                             torque_nm: float | None = None) -> dict[str, float]:
    """Annulus pressure [bar] for ``torque_nm`` at the closed end α_c = -run/2: ideal, with
    kinetic joint friction, static joint friction, and kinetic joints + kinetic seal."""
    M = rig.nominal_torque_nm if torque_nm is None else torque_nm
    a = -0.5 * run_deg * DEG
    mk, ms, seal = rig.joint_friction_kinetic, rig.joint_friction_static, \
        rig.seal_friction_kinetic_n
    return {
        "ideal": float(pressure_for_torque_pa(M, a, rig) / BAR),
        "kinetic_joints": float(pressure_for_torque_pa(M, a, rig, mu=mk) / BAR),
        "static_joints": float(pressure_for_torque_pa(M, a, rig, mu=ms) / BAR),
        "kinetic_joints_and_seal": float(
            pressure_for_torque_pa(M, a, rig, mu=mk, seal_force_n=seal) / BAR),
    }


def tau_max(rig: RigParameters) -> tuple[float, float]:
    """(α [rad], τ [m]) of the largest transmission ratio over |α| < 90 deg (τmax = R where
    the cylinder is tangent to the crank circle)."""
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    r = minimize_scalar(lambda a: -float(tau_m(a, R, xp, yc)), bounds=(-0.5 * math.pi,
                        0.5 * math.pi), method="bounded", options={"xatol": 1e-12})
    return float(r.x), float(-r.fun)


def rod_mid_stroke_alpha(rig: RigParameters, run_deg: float) -> float:
    """α [rad] where the rod is at the middle of the stroke the run uses:
    l(α) = (l(α_c) + l(α_o))/2 (-3.2 deg for the 90-deg run)."""
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    h = 0.5 * run_deg * DEG
    l_mid = 0.5 * (float(cylinder_length_m(-h, R, xp, yc)) + float(cylinder_length_m(h, R, xp,
                                                                                     yc)))
    return float(brentq(lambda a: float(cylinder_length_m(a, R, xp, yc)) - l_mid, -h, h,
                        xtol=1e-14))


def tau_derivative_error(rig: RigParameters, half_range_rad: float = 60.0 * DEG,
                         n: int = 1201, h: float = 1e-5) -> float:
    """max |τ(α) - dl/dα| [m] over ±``half_range_rad`` with a central difference of (1a):
    the virtual-work identity τ = dl/dα (sec. 2.1)."""
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    a = np.linspace(-half_range_rad, half_range_rad, n)
    dl = (cylinder_length_m(a + h, R, xp, yc) - cylinder_length_m(a - h, R, xp, yc)) / (2 * h)
    return float(np.max(np.abs(tau_m(a, R, xp, yc) - dl)))


def fig5_curves(rig: RigParameters, profile: TorqueProfile, step_deg: float = 1.0) -> dict:
    """Paper Fig. 5 (sec. 2.4): τ/τ(α_c) against the ideal τopt/τopt(α_c) = T(α)/T(α_c) of
    each run (a constant pressure would reproduce the profile with τ = τopt)."""
    run = profile.run_deg
    phi = _run_grid(run, step_deg)
    alpha = opening_to_alpha_rad(phi, run)
    tau = tau_m(alpha, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)
    t_open = profile.torque_nm(phi, +1)
    t_close = profile.torque_nm(phi, -1)
    return {"angle_deg": phi.tolist(), "alpha_deg": (alpha / DEG).tolist(),
            "tau_normalised": (tau / tau[0]).tolist(),
            "tau_opt_opening_normalised": (t_open / t_open[0]).tolist(),
            "tau_opt_closing_normalised": (t_close / t_close[0]).tolist()}


# ---------------------------------------------------------------------------------------------
# the report


def _jsonable(x: Any) -> Any:
    """Plain floats/lists/dicts; complex → [re, im]; non-finite floats → None."""
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, complex | np.complexfloating):
        return [_jsonable(float(x.real)), _jsonable(float(x.imag))]
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    return x


def _k_pos(alpha: float, torque_nm: float, direction: int, positioner: PositionerParameters,
           run_deg: float) -> float:
    """The actuator's stiffness K_pos [N·m/rad] at α holding ``torque_nm`` on a run of
    ``direction`` (frictionless quasi-static air pressure, sec. 4.7 (d))."""
    p = lin.quasi_static_air_pressure(alpha, torque_nm, direction, positioner, run_deg)
    return float(lin.positioner_stiffness(alpha, p, positioner, run_deg))


def analysis_report(rig: RigParameters | None = None, profile: TorqueProfile | None = None,
                    positioner: PositionerParameters | None = None,
                    settings: ControllerSettings | None = None) -> dict:
    """Rig sizing and linear analysis for ``rig`` and ``profile`` (defaults: sec. 9 rig,
    paper-nominal profile, sec. 9 positioner and controller settings). JSON-serialisable."""
    rig = rig or RigParameters()
    profile = profile or builtin_profile("paper-nominal")
    positioner = positioner or PositionerParameters()
    settings = settings or ControllerSettings()
    run = profile.run_deg
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    a_c, a_o = -0.5 * run * DEG, 0.5 * run * DEG
    s_m = lin.profile_scale(profile, rig)

    # eq. (1), eq. (4)
    M_nom = rig.nominal_torque_nm
    ptt = []
    for name, a in (("closed", a_c), ("mid", 0.0), ("open", a_o)):
        ptt.append({"position": name, "torque_nm": M_nom, "angle_deg": float(a / DEG + 0.5 * run),
                    "alpha_deg": float(a / DEG),
                    "pressure_bar": float(pressure_for_torque_pa(M_nom, a, rig) / BAR),
                    "pressure_cap_bar": float(pressure_for_torque_pa(M_nom, a, rig, "cap")
                                              / BAR)})
    a_tmax, t_max = tau_max(rig)

    # relief valve and node (sec. 4.4-4.6)
    k, _ = lin.node_scaling(rig, s_m)
    wn, zeta = lin.relief_omega_n(rig), rig.relief_damping
    p_design = lin.DESIGN_PRESSURE_PA * s_m
    c_design = float(lin.node_compliance(p_design, rig, s_m=s_m))
    tau0 = float(tau_m(0.0, R, xp, yc))
    fit = lin.fit_fig10()
    k_crit = lin.critical_k(c_design, wn, zeta)
    k_locus = np.concatenate([np.geomspace(k_crit * 1e-3, k_crit * 2.0, 160), [k]])
    k_locus.sort()
    locus = lin.root_locus(k_locus, c_design, wn, zeta)

    # Krig (eq. (9)) and strategy A
    krig_b = lin.krig_rot_high_freq(c_design, tau0, rig.annulus_area_m2)
    alphas3 = np.array([a_c, 0.0, a_o])
    k_rot_oil = lin.strategy_a_oil_stiffness(alphas3, rig)
    k_rot_port = lin.strategy_a_oil_stiffness(alphas3, rig, rig.port_compliance_m3_pa)
    alpha_run = opening_to_alpha_rad(np.linspace(0.0, run, 181), run)
    k_rot_port_run = lin.strategy_a_oil_stiffness(alpha_run, rig, rig.port_compliance_m3_pa)
    k_rot_oil_run = lin.strategy_a_oil_stiffness(alpha_run, rig)
    a_runs = {name: lin.strategy_a_run(profile, rig, d) for name, d in (("opening", 1),
                                                                          ("closing", -1))}
    strategy_a = {
        "k_rot_oil_nm_rad": k_rot_oil.tolist(),
        "k_rot_port_nm_rad": k_rot_port.tolist(),
        "alpha_deg": (alphas3 / DEG).tolist(),
        "k_rot_oil_run_range_nm_rad": [float(k_rot_oil_run.min()), float(k_rot_oil_run.max())],
        "k_rot_port_run_range_nm_rad": [float(k_rot_port_run.min()),
                                        float(k_rot_port_run.max())],
        "K_I_range_n_s": [float(min(r["K_I"].min() for r in a_runs.values())),
                          float(max(r["K_I"].max() for r in a_runs.values()))],
        "Kv_range_s_m": [float(min(r["Kv"].min() for r in a_runs.values())),
                         float(max(r["Kv"].max() for r in a_runs.values()))],
        "edge_drop_range_bar": [
            float(min(min(r["drop_cap_pa"].min(), r["drop_ann_pa"].min())
                      for r in a_runs.values()) / BAR),
            float(max(max(r["drop_cap_pa"].max(), r["drop_ann_pa"].max())
                      for r in a_runs.values()) / BAR)],
        "chamber_pressures_bar": {
            name: {"P_cap": (r["P_cap_pa"][[0, 90, 180]] / BAR).tolist(),
                   "P_ann": (r["P_ann_pa"][[0, 90, 180]] / BAR).tolist()}
            for name, r in a_runs.items()},
    }

    # |Krig_rot(jω)| curves, each with the actuator's K_pos at its own operating point (the
    # small-gain condition of sec. 5 compares the two at the same angle and run)
    f = np.geomspace(0.01, 1000.0, 300)
    curves = []
    points = (("opening, closed end", a_c, 1), ("opening, mid-angle", 0.0, 1),
              ("opening, open end", a_o, 1), ("closing, closed end", a_c, -1))
    for label, a, d in points:
        M = profile.torque_nm(0.5 * run + a / DEG, d)
        P = float(pressure_for_torque_pa(M, a, rig, "annulus" if d > 0 else "cap"))
        c = float(lin.node_compliance(P, rig, lin.node_oil_volume_m3(rig, a, d), s_m))
        t = float(tau_m(a, R, xp, yc))
        A = lin.active_area_m2(d, rig)
        mag = lin.krig_rot_high_freq(c, t, A) * lin.krig_shape(2 * math.pi * f, k / c, wn, zeta)
        curves.append({"label": f"{label} ({P / BAR:.0f} bar)", "magnitude_nm_rad":
                       mag.tolist(), "alpha_deg": a / DEG, "direction": d,
                       "k_pos_nm_rad": _k_pos(a, M, d, positioner, run)})
    small_gain = lin.small_gain_check(rig, profile, positioner)
    sg_curves = lin.small_gain_curves(rig, profile, positioner)
    small_gain_stroke = {
        name: {"opening_deg": cv["opening_deg"].tolist(),
               "peak_krig_rot_nm_rad": cv["peak_krig_rot"].tolist(),
               "k_pos_nm_rad": cv["k_pos"].tolist(),
               "k_pos_supply_nm_rad": cv["k_pos_supply"].tolist(),
               "ratio": cv["ratio"].tolist()}
        for name, cv in sg_curves.items()}

    # Krig_A(s) (sec. 3.2, 5): the same comparison for strategy A
    a_curves = []
    for label, i, d in (("opening, closed end", 0, 1), ("opening, mid-angle", 90, 1),
                        ("opening, open end", 180, 1), ("closing, closed end", 0, -1)):
        r = a_runs["opening" if d > 0 else "closing"]
        a = float(r["alpha_rad"][i])
        t = float(tau_m(a, R, xp, yc))
        kx = float(r["K_x"][i])
        mag = np.abs(lin.krig_a_rot(2 * math.pi * f, k_x=kx, tau=t, rig=rig, settings=settings))
        a_curves.append({"label": label, "magnitude_nm_rad": mag.tolist(), "alpha_deg": a / DEG,
                         "direction": d, "high_freq_nm_rad": t * t * kx,
                         "k_pos_nm_rad": _k_pos(a, profile.torque_nm(float(r["opening_deg"][i]),
                                                                     d), d, positioner, run)})
    a_stroke = {}
    for name, d in (("opening", 1), ("closing", -1)):
        r = a_runs[name]
        tau_run = tau_m(r["alpha_rad"], R, xp, yc)
        peak = np.array([np.abs(lin.krig_a_rot(2 * math.pi * f, k_x=float(kx), tau=float(t),
                                               rig=rig, settings=settings)).max()
                         for kx, t in zip(r["K_x"], tau_run, strict=True)])
        k_pos = np.array([_k_pos(float(a), float(m), d, positioner, run) for a, m in zip(
            r["alpha_rad"], profile.torque_nm(r["opening_deg"], d), strict=True)])
        a_stroke[name] = {"opening_deg": r["opening_deg"].tolist(),
                          "peak_krig_rot_nm_rad": peak.tolist(),
                          "k_rot_nm_rad": r["k_rot"].tolist(), "k_pos_nm_rad": k_pos.tolist(),
                          "max_ratio": float((peak / k_pos).max())}

    # flow budget (sec. 4.7)
    budget = fb.flow_budget(rig, profile, fb.NOMINAL_RAMP_RAD_S)
    budget_max = fb.flow_budget(rig, profile, 0.157)
    try:
        k_max = fb.max_relief_gain(rig, profile)
    except ValueError:
        k_max = math.nan
    pre = fb.precharge(rig, profile=profile)
    t_vent = fb.depressurise_time(rig, pre.target_bar * BAR, run_deg=run, s_m=s_m)

    # loops (sec. 3.2, 4.1)
    loops_b = lin.strategy_b_margin_table(rig, settings)
    loops_a = {f"{int(r)}hz": lin.strategy_a_margins(rig, settings, r).as_dict()
               for r in (1000.0, 500.0)}

    report = {
        "inputs": {"profile": profile.name, "run_deg": run, "s_m": s_m,
                   "nominal_torque_nm": M_nom},
        "transmission": transmission_table(rig, run),
        "tau_max": {"alpha_deg": a_tmax / DEG, "tau_m": t_max},
        "rod_mid_stroke_alpha_deg": rod_mid_stroke_alpha(rig, run) / DEG,
        "tau_derivative_error_m": tau_derivative_error(rig),
        "pressure_for_torque": ptt,
        "closed_end_with_friction_bar": closed_end_pressures_bar(rig, run, M_nom),
        "fig5": fig5_curves(rig, profile),
        "relief_valve": {
            "k_m3_s_pa": k, "omega_n_rad_s": wn, "zeta": zeta,
            "design_pressure_bar": p_design / BAR,
            "compliance_m3_pa": c_design, "k_over_c": k / c_design,
            "routh_limit_k_over_c": lin.routh_limit_k_over_c(wn, zeta),
            "closed_loop_poles_rad_s": lin.gref_poles(k / c_design, wn, zeta).tolist(),
            "critical_k_m3_s_pa": k_crit,
            "gain_margin": k_crit / k,
            "bandwidth_hz": lin.gref_bandwidth(k / c_design, wn, zeta) / (2 * math.pi),
            "pump_offset_bar": rig.pump_flow_l_min * L_MIN / k / BAR,
            "krig_damping_nm_s_rad": tau0**2 * rig.annulus_area_m2**2 / k,
        },
        "fig10_fit": fit.as_dict(),
        "compliance_table": [r.as_dict() for r in lin.compliance_table(rig)],
        "root_locus": {"k_m3_s_pa": k_locus.tolist(), "poles_rad_s": locus.tolist(),
                       "compliance_m3_pa": c_design, "marked_pole_rad_s": fit.s_star,
                       "design_k_m3_s_pa": k},
        "krig_rot_nm_rad": {
            "strategy_b_150bar": krig_b,
            "strategy_a_mid_run": float(k_rot_oil[1]),
            "strategy_a_mid_run_with_port": float(k_rot_port[1]),
        },
        "krig_rot_response": {"freq_hz": f.tolist(), "curves": curves,
                              "k_pos_supply_min_nm_rad": min(
                                  small_gain["opening"]["k_pos_supply_min_nm_rad"],
                                  small_gain["closing"]["k_pos_supply_min_nm_rad"])},
        "krig_a_rot_response": {"freq_hz": f.tolist(), "curves": a_curves},
        "strategy_a": {**strategy_a, "along_stroke": a_stroke},
        "small_gain": small_gain,
        "small_gain_along_stroke": small_gain_stroke,
        "flow_budget": {
            "nominal": budget.as_dict(),
            "max_speed": budget_max.as_dict(),
            "max_relief_gain_m3_s_pa": k_max,
            "precharge": pre.as_dict(),
            "depressurise_time_s": t_vent,
        },
        "loop_margins": {"strategy_b": loops_b, "strategy_a": loops_a},
    }
    return _jsonable(report)


# ---------------------------------------------------------------------------------------------
# the figure

KPOS_LABEL = "K_pos (actuator, same angle)"


def _report(report_or_inputs: Any) -> Mapping:
    if isinstance(report_or_inputs, Mapping) and "transmission" in report_or_inputs:
        return report_or_inputs
    if report_or_inputs is None:
        return analysis_report()
    if isinstance(report_or_inputs, RigParameters):
        return analysis_report(report_or_inputs)
    if isinstance(report_or_inputs, Mapping):
        return analysis_report(**report_or_inputs)
    raise TypeError("report_or_inputs must be an analysis report, RigParameters, a mapping "
                    "of analysis_report arguments or None")


def analysis_figure(report_or_inputs: Any):
    """The figure of :func:`plot_analysis` (matplotlib's object API, Agg canvas), for a test
    to read what is drawn:

    - τ/τ(α_c) against τopt/τopt(α_c) (Fig. 5); the Gref root locus over k (Fig. 10);
    - |Krig_rot(jω)| of strategy B (eq. (9)) and |Krig_A,rot(jω)| of strategy A (sec. 3.2) at
      a few operating points, each with the actuator's K_pos at that same operating point as
      a dashed line of its colour: the small-gain condition of sec. 5 compares the two there;
    - both sides of the condition along the stroke for each strategy: peak over ω of |Krig|
      against K_pos at each angle (B: the JSON's small_gain, max ratio 0.43 at the defaults;
      A: the ratio that exceeds 1, yet A tracks: small gain is only sufficient).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rep = _report(report_or_inputs)
    fig = Figure(figsize=(17, 9.5), dpi=100)
    FigureCanvasAgg(fig)
    (ax1, ax2, ax3), (ax4, ax5, ax6) = fig.subplots(2, 3)

    f5 = rep["fig5"]
    ax1.plot(f5["alpha_deg"], f5["tau_normalised"], "k-", label="τ/τ(α_c)")
    ax1.plot(f5["alpha_deg"], f5["tau_opt_opening_normalised"], "b--",
             label="τopt/τopt(α_c), opening")
    ax1.plot(f5["alpha_deg"], f5["tau_opt_closing_normalised"], "r:",
             label="τopt/τopt(α_c), closing")
    ax1.set_xlabel("rig angle α [deg] (closed at left)")
    ax1.set_ylabel("normalised transmission ratio [-]")
    ax1.set_title("Transmission vs ideal ratio (Fig. 5)")
    ax1.grid(True, alpha=0.3)
    ax1.legend(fontsize=8)

    rl = rep["root_locus"]
    poles = np.array(rl["poles_rad_s"], dtype=float)  # (n, 3, 2)
    for j in range(poles.shape[1]):
        ax2.plot(poles[:, j, 0], poles[:, j, 1], ".", ms=2, color="tab:blue")
    rv = rep["relief_valve"]
    cl = np.array(rv["closed_loop_poles_rad_s"], dtype=float)
    ax2.plot(cl[:, 0], cl[:, 1], "s", mfc="none", color="tab:green",
             label=f"k = {rv['k_m3_s_pa']:.3g} m³/(s·Pa)")
    ms = rl["marked_pole_rad_s"]
    ax2.plot([ms[0]], [ms[1]], "rx", ms=10, mew=2, label=f"Fig. 10 point {ms[0]:g}{ms[1]:+g}i")
    wn, z = rv["omega_n_rad_s"], rv["zeta"]
    ax2.plot([-z * wn] * 2, [wn * math.sqrt(max(1 - z * z, 0)), -wn * math.sqrt(max(1 - z * z,
                                                                                    0))],
             "k+", ms=8, label="open-loop poles")
    ax2.axvline(0.0, color="k", lw=0.8)
    ax2.set_xlabel("Re s [rad/s]")
    ax2.set_ylabel("Im s [rad/s]")
    ax2.set_title("Root locus of Gref over k (Fig. 10)")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize=8)

    for ax, key, title in ((ax3, "krig_rot_response",
                            "Strategy B: |Krig_rot(jω)| (eq. (9)) and K_pos"),
                           (ax5, "krig_a_rot_response",
                            "Strategy A: |Krig_A,rot(jω)| (sec. 3.2) and K_pos")):
        kr = rep[key]
        for i, cur in enumerate(kr["curves"]):
            color = f"C{i}"
            ax.loglog(kr["freq_hz"], cur["magnitude_nm_rad"], color=color, label=cur["label"])
            ax.axhline(cur["k_pos_nm_rad"], color=color, ls="--", lw=1,
                       label=KPOS_LABEL if i == 0 else None)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("[N·m/rad]")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)

    sg = rep["small_gain"]
    for ax, stroke, title in (
            (ax4, rep["small_gain_along_stroke"],
             f"B along the stroke: small gain {'met' if sg['satisfied'] else 'NOT met'}, "
             f"max ratio {sg['max_ratio']:.2f}"),
            (ax6, rep["strategy_a"]["along_stroke"],
             "A along the stroke: max ratio "
             + ", ".join(f"{n} {rep['strategy_a']['along_stroke'][n]['max_ratio']:.1f}"
                         for n in ("opening", "closing")))):
        for name, color in (("opening", "tab:blue"), ("closing", "tab:red")):
            cv = stroke[name]
            ax.semilogy(cv["opening_deg"], cv["peak_krig_rot_nm_rad"], color=color,
                        label=f"peak |Krig|, {name}")
            ax.semilogy(cv["opening_deg"], cv["k_pos_nm_rad"], color=color, ls="--",
                        label=f"{KPOS_LABEL}, {name}")
        ax.set_xlabel("valve opening angle [deg]")
        ax.set_ylabel("[N·m/rad]")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)

    fig.tight_layout()
    return fig


def plot_analysis(report_or_inputs: Any, path) -> str:
    """Write :func:`analysis_figure` as a PNG.

    ``report_or_inputs``: a dict from :func:`analysis_report`, ``None`` (defaults), a
    :class:`RigParameters`, or a mapping of ``analysis_report`` keyword arguments.
    Returns the path written.
    """
    analysis_figure(report_or_inputs).savefig(str(path), format="png")
    return str(path)
