"""Stability check of rig and positioner coupled (physics.md sec. 5, Fig. 9), before a run.

At operating points along both runs of the profile (the profile's pressure range), the shaft
angle perturbation δθ (rigid coupling, θ ≡ α) sees two dynamic stiffnesses [N m/rad]:

positioner (sec. 6, linearised about the quasi-static air pressure p, y, dy/dθ = a/cos^2 θ,
V = V_d + A_pn y):

    Kpos(s) = J s^2 + b s + K_s + K_air s/(s + a_p)
              + K_u (Kp s + Ki) / (s (s + a_p) (T_v s + 1))
    K_air = n p_abs A_pn^2 (dy/dθ)^2 / V           (air spring, sec. 4.7 (d))
    K_s   = k_s (dy/dθ)^2 - F_pin · 2 a tanθ / cos^2 θ   (spring and yoke geometry)
    K_u   = A_pn (dy/dθ) n R T0 G_u / V            (valve opening → torque rate, sec. 6.3)
    G_u   = C_max ρ0 (p_sup φ(p/p_sup) + p φ(p_atm/p)) / 2   (mean of fill and vent, ISO 6358)
    a_p   = n R T0 u_op C_max |∂(p_up φ)/∂p| / V   (the valve's flow-pressure coefficient at
            the opening u_op that moves the piston at the stroke speed: the chamber's pole)

rig, torque loop closed (its controller sees M through the filter F(s), ZOH and one period
of delay Hd(s)):

    B:  Krig(s) = [τ^2 A^2 s D(s) + τ A k ωn^2 Hd(s) dPstat/dα] / Δ(s) / (1 + L_B(s))
        (eq. (8): Krig_rot plus the feed-forward of eq. (4) along the profile; L_B of sec. 4.1)
    A:  Krig(s) = [τ^2 K_x (1 - V(s) H_v(s)) + L_A(s) dMref/dα] / (1 + L_A(s))
        (sec. 3.1-3.2: the Kv feed-forward cancels -K_x ẋ only as far as the valve V(s) and
        the velocity estimate H_v(s) (50 Hz low-pass, ZOH, delay) follow; K_x from
        :func:`valverig.physics.linear.strategy_a_gains` at the steady chamber pressures)

The closed loop is 1 + Krig/Kpos = 0. With P the right-half-plane zeros of Kpos (the
positioner unstable on its own, from the roots of its polynomial) and N the counter-clockwise
encirclements of -1 by L_int(jω) = Krig/Kpos (ω from -∞ to ∞), the Nyquist criterion gives
the closed loop's unstable poles Z = P - N.
The shaft damping b is the seals' viscous term plus the describing-function damping of the
kinetic seal friction for an oscillation whose velocity amplitude is the stroke speed,
c_eq = 4 T_k/(π ω) (sec. 8.3): the linear model has no other way to see that Coulomb friction
stops small oscillations, and without it every stick/slip actuator would look unstable.
What the rig is judged on is the unstable poles the coupling *adds*, Z - P: a positioner
that is unstable on its own in the linear model (P > 0, e.g. a frictionless one, or gains
x10) hunts in a small limit cycle that its dead band, valve saturation and friction bound,
whatever the rig does (the full simulation shows it as extra tracking error, not as a
divergence): that is reported as ``positioner_hunts`` and makes the verdict at most
``marginal``.
``stable``: Z = P = 0 at every point and the vector margin min_ω |1 + L_int| ≥ 0.3;
``marginal``: a smaller vector margin, the positioner hunting, or Z > P at isolated points
(at most a quarter of them: the operating point sits on the boundary, e.g. strategy A at
mid-travel); ``unstable``: Z > P over more than a quarter of the stroke. The margin
reported is the smallest vector margin (at the worst point) and the frequency where it is
tightest. The small-gain ratio of sec. 5 (max |Krig_rot|/|K_pos|, only sufficient) is
reported beside it. Limits: rigid coupling and joints, one operating point at a time
(frozen coefficients), the positioner's 1 kHz sampling and dead band ignored.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .kinematics import tau_m
from .linear import (
    active_area_m2,
    lp2,
    node_compliance,
    node_oil_volume_m3,
    node_scaling,
    profile_scale,
    quasi_static_air_pressure,
    relief_omega_n,
    small_gain_check,
    strategy_a_chamber_pressures,
    strategy_a_gains,
    strategy_a_open_loop,
    strategy_b_open_loop,
    zoh_and_delay,
)
from .parameters import ControllerSettings, PositionerParameters, RigParameters
from .positioner import R_AIR, RHO0, iso6358_phi
from .profiles import TorqueProfile
from .units import BAR, P_ATM_PA

MARGINAL_VECTOR_MARGIN = 0.3
UNSTABLE_FRACTION = 0.25
W_GRID = np.logspace(-2, math.log10(2 * math.pi * 400.0), 6000)


@dataclass(frozen=True)
class PointResult:
    direction: str
    opening_deg: float
    pressure_bar: float
    unstable_poles: int  # Z: closed loop, rig and positioner coupled
    positioner_unstable_poles: int  # P: the positioner alone on a free shaft (it hunts)
    vector_margin: float
    tightest_hz: float


@dataclass(frozen=True)
class StabilityResult:
    verdict: str  # stable | marginal | unstable
    vector_margin: float
    tightest_hz: float
    where: dict
    small_gain_ratio: float
    small_gain_satisfied: bool
    positioner_hunts: bool  # the positioner alone is unstable somewhere (a limit cycle)
    points: list[PointResult]

    def to_dict(self) -> dict:
        return asdict(self)


def _positioner_terms(alpha: float, torque_nm: float, direction: int,
                      pp: PositionerParameters, run_deg: float, omega: float) -> dict:
    a = pp.yoke_arm_m
    th_c = -0.5 * run_deg * math.pi / 180.0
    c2 = math.cos(alpha) ** 2
    y = a * (math.tan(alpha) - math.tan(th_c))
    dy = a / c2
    A = math.pi / 4.0 * pp.piston_bore_m**2
    V = pp.dead_volume_l * 1e-3 + A * y
    p = float(quasi_static_air_pressure(alpha, torque_nm, direction, pp, run_deg))
    p_abs = p + P_ATM_PA
    p_sup = pp.supply_pressure_bar * BAR + P_ATM_PA
    f_spr = pp.spring_preload_n + pp.spring_rate_n_m * y
    f_pin = p * A - f_spr
    k_air = pp.polytropic_n * p_abs * A**2 * dy**2 / V
    k_s = pp.spring_rate_n_m * dy**2 - f_pin * 2.0 * a * math.tan(alpha) / c2
    b = pp.critical_pressure_ratio
    g_fill = pp.valve_conductance_m3_s_pa * RHO0 * p_sup * iso6358_phi(p_abs / p_sup, b)
    g_vent = pp.valve_conductance_m3_s_pa * RHO0 * p_abs * iso6358_phi(P_ATM_PA / p_abs, b)
    g_u = 0.5 * (g_fill + g_vent)
    rt = R_AIR * pp.supply_temperature_k
    k_u = A * dy * pp.polytropic_n * rt * g_u / V
    # flow-pressure coefficient at the stroke's operating opening u_op (fill when opening,
    # vent when closing): the mass flow that moves the piston at ω, ṁ = p_abs A dy ω/(R T0)
    mdot = p_abs * A * dy * omega / rt
    dp = 100.0
    if direction > 0:
        def flow(pa):
            return RHO0 * p_sup * iso6358_phi(pa / p_sup, b)
    else:
        def flow(pa):
            return RHO0 * pa * iso6358_phi(P_ATM_PA / pa, b)
    cap = flow(p_abs)
    u_op = min(mdot / (pp.valve_conductance_m3_s_pa * cap), 1.0) if cap > 0 else 0.0
    k_p = abs(u_op * pp.valve_conductance_m3_s_pa * (flow(p_abs + dp) - flow(p_abs - dp))
              / (2 * dp))
    a_p = pp.polytropic_n * rt * k_p / V  # pole of the air chamber [1/s]
    return {"k_air": k_air, "k_s": k_s, "k_u": k_u, "dy": dy, "p_pa": p, "a_p": a_p,
            "u_op": u_op}


def _kpos(s: np.ndarray, J: float, b: float, t: dict, pp: PositionerParameters) -> np.ndarray:
    a = t["a_p"]
    return (J * s * s + b * s + t["k_s"] + t["k_air"] * s / (s + a)
            + t["k_u"] * (pp.kp_per_rad * s + pp.ki_per_rad_s)
            / (s * (s + a) * (pp.valve_time_constant_s * s + 1.0)))


def _kpos_zeros_rhp(J: float, b: float, t: dict, pp: PositionerParameters) -> int:
    """RHP zeros of Kpos (the positioner alone on a free shaft): roots of
    s (s + a)(T_v s + 1)(J s^2 + b s + K_s) + K_air s^2 (T_v s + 1) + K_u (Kp s + Ki)."""
    tv, a = pp.valve_time_constant_s, t["a_p"]
    base = np.polymul([1.0, a, 0.0], [tv, 1.0])
    poly = np.polymul(base, [J, b, t["k_s"]])
    poly = np.polyadd(poly, np.polymul([t["k_air"], 0.0, 0.0], [tv, 1.0]))
    poly = np.polyadd(poly, [t["k_u"] * pp.kp_per_rad, t["k_u"] * pp.ki_per_rad_s])
    return int(np.sum(np.roots(poly).real > 1e-9))


def _winding(f: np.ndarray) -> int:
    """Encirclements of the origin by f(jω), ω from -∞ to ∞, from f on ω > 0 (conjugate
    symmetry doubles the phase change)."""
    ph = np.unwrap(np.angle(f))
    return round(float(2.0 * (ph[-1] - ph[0]) / (2.0 * math.pi)))


def _inertia(alpha: float, rig: RigParameters, pp: PositionerParameters, dy: float) -> float:
    tau = float(tau_m(alpha, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m))
    return (rig.shaft_inertia_kg_m2 + rig.cylinder_inertia_kg_m2 * 0.1 + rig.piston_mass_kg * tau**2
            + pp.shaft_inertia_kg_m2 + pp.piston_mass_kg * dy**2)


def stability_check(*, strategy: str, profile: TorqueProfile, rig: RigParameters,
                    positioner: PositionerParameters,
                    controller: ControllerSettings | None = None,
                    speed_deg_s: float = 0.143 * 180.0 / math.pi,
                    n_points: int = 13) -> StabilityResult:
    """The coupled linear check over both runs of ``profile`` (module docstring)."""
    controller = controller or ControllerSettings()
    speed_rad_s = max(speed_deg_s, 0.1) * math.pi / 180.0
    s = 1j * W_GRID
    run = profile.run_deg
    phis = np.linspace(0.08 * run, 0.92 * run, n_points)
    points: list[PointResult] = []
    s_m = profile_scale(profile, rig)
    k_b, _ = node_scaling(rig, s_m)
    wn, zeta = relief_omega_n(rig), rig.relief_damping
    rate = controller.rate_hz
    hd = zoh_and_delay(s, rate)
    for d, name in ((1, "opening"), (-1, "closing")):
        for phi in phis:
            alpha = (phi - 0.5 * run) * math.pi / 180.0
            M = float(profile.torque_nm(np.array([phi]), d)[0])
            dphi = 0.5
            dM = float((profile.torque_nm(np.array([phi + dphi]), d)[0]
                        - profile.torque_nm(np.array([phi - dphi]), d)[0])
                       / (2 * dphi * math.pi / 180.0))
            tau = float(tau_m(alpha, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m))
            t = _positioner_terms(alpha, M, d, positioner, run, speed_rad_s)
            J = _inertia(alpha, rig, positioner, t["dy"])
            # viscous seal damping plus the describing-function damping of the kinetic
            # (Coulomb) seal friction for an oscillation whose velocity amplitude is the
            # stroke speed: c_eq = 4 T_k/(π ω), T_k = F_f,pn dy/dθ + F_f,seal τ (sec. 8.3)
            t_k = positioner.seal_friction_kinetic_n * t["dy"] + rig.seal_friction_kinetic_n * tau
            b = rig.seal_viscous_n_s_m * tau**2 + 4.0 * t_k / (math.pi * speed_rad_s)
            kpos = _kpos(s, J, b, t, positioner)
            P = _kpos_zeros_rhp(J, b, t, positioner)
            if strategy == "pressure_limitation":
                A = active_area_m2(d, rig)
                p_stat = M / (tau * A)
                c = float(node_compliance(p_stat, rig, node_oil_volume_m3(rig, alpha, d), s_m))
                D = s * s + 2 * zeta * wn * s + wn * wn
                delta = c * s * D + k_b * wn * wn
                krig_open = tau**2 * A**2 * s * D / delta
                ff = tau * A * k_b * wn * wn / delta * hd * (d * dM / (tau * A))
                L = strategy_b_open_loop(
                    W_GRID, k=k_b, c=c, omega_n=wn, zeta=zeta,
                    omega_b=2 * math.pi * controller.pressure_bandwidth_hz,
                    kp_max=controller.pressure_kp_max, filter_hz=rig.torque_filter_hz,
                    rate_hz=rate)
                krig = (krig_open + ff) / (1.0 + L)
                pressure = p_stat
            else:
                F = -d * M / tau
                Pc, Pa = strategy_a_chamber_pressures(np.array([F]), d, rig)
                g = strategy_a_gains(Pc, Pa, np.array([alpha]), d, rig,
                                     min_edge_drop_pa=controller.flow_min_edge_drop_bar * BAR)
                kx = float(g.K_x[0])
                V = lp2(s, rig.valve_natural_freq_hz, rig.valve_damping)
                wv = 2 * math.pi * controller.velocity_filter_hz
                Hv = wv / (s + wv) * hd
                L = strategy_a_open_loop(
                    W_GRID, crossover_hz=controller.flow_crossover_hz,
                    valve_hz=rig.valve_natural_freq_hz, valve_zeta=rig.valve_damping,
                    filter_hz=rig.torque_filter_hz, rate_hz=rate)
                krig = (tau**2 * kx * (1.0 - V * Hv) + L * d * dM) / (1.0 + L)
                pressure = float(max(Pc[0], Pa[0]))
            Lint = krig / kpos
            f = 1.0 + Lint
            N = _winding(f)  # counter-clockwise encirclements of -1 by L_int
            Z = max(P - N, 0)
            k = int(np.argmin(np.abs(f)))
            points.append(PointResult(name, float(phi), pressure / BAR, int(Z), int(P),
                                      float(np.abs(f[k])), float(W_GRID[k] / (2 * math.pi))))
    def added(p: PointResult) -> int:  # unstable poles the coupling with the rig adds
        return p.unstable_poles - p.positioner_unstable_poles

    worst = min(points, key=lambda p: (-added(p), p.vector_margin))
    n_unstable = sum(1 for p in points if added(p) > 0)
    hunts = any(p.positioner_unstable_poles > 0 for p in points)
    if n_unstable > UNSTABLE_FRACTION * len(points):
        verdict = "unstable"
    elif n_unstable or hunts or worst.vector_margin < MARGINAL_VECTOR_MARGIN:
        verdict = "marginal"
    else:
        verdict = "stable"
    sg = small_gain_ratio(strategy=strategy, profile=profile, rig=rig, positioner=positioner)
    return StabilityResult(
        verdict, worst.vector_margin, worst.tightest_hz,
        {"direction": worst.direction, "opening_deg": worst.opening_deg,
         "pressure_bar": worst.pressure_bar},
        sg, sg < 1.0, hunts, points)


def small_gain_ratio(*, strategy: str, profile: TorqueProfile, rig: RigParameters,
                     positioner: PositionerParameters) -> float:
    """max |Krig_rot| / K_pos of sec. 5 (B: :func:`small_gain_check`; A: τ^2 K_x above the
    torque loop's bandwidth over K_pos at the quasi-static air pressure)."""
    if strategy == "pressure_limitation":
        return float(small_gain_check(rig, profile, positioner)["max_ratio"])
    from .linear import positioner_stiffness, strategy_a_run

    worst = 0.0
    for d in (1, -1):
        r = strategy_a_run(profile, rig, d, 61)
        p_air = quasi_static_air_pressure(r["alpha_rad"], profile.torque_nm(r["opening_deg"], d),
                                          d, positioner, profile.run_deg)
        kpos = positioner_stiffness(r["alpha_rad"], p_air, positioner, profile.run_deg)
        worst = max(worst, float(np.max(r["k_rot"] / kpos)))
    return worst
