"""Linear analysis of the rig: eqs. (7)-(9), the Fig. 10 root locus, the node compliance of
eq. (6), the small-gain check of sec. 5 and the open-loop margins of both torque loops.

Strategy B node (physics.md sec. 4.4), with D(s) = s^2 + 2ξωn s + ωn^2 and
Δ(s) = c s D(s) + k ωn^2:

    Gpump(s) = τ A D(s)/Δ(s)          torque per pump flow           [N m/(m^3/s)]   (8)
    Gref(s)  = τ A k ωn^2/Δ(s)        torque per pressure reference  [N m/Pa]        (8)
    Krig(s)  = τ A^2 s D(s)/Δ(s)      torque per rod displacement    [N m/m]         (8)
    Krig(jω) → τ A^2/c for ω >> ωn;   K_rot = τ Krig → τ^2 A^2/c     [N m/rad]       (9)

Symbols (SI): k relief-valve gain [m^3/(s Pa)], c node compliance [m^3/Pa] (eq. (6)),
ωn [rad/s] and ξ [-] the relief valve's eigenfrequency and damping, τ transmission ratio [m]
(eq. (1)), A active piston area [m^2]. The root locus over k has the characteristic equation
1 + (k/c) ωn^2/(s D(s)) = 0, so it fixes k/c only; Routh: stable iff k/c < 2 ξ ωn.

Strategy A (sec. 3.1-3.2, eqs. (2)-(3)): per chamber c_e = V_e/Eb + c_port, edge gains
hy_e = K_e sqrt(Δp_e), and the force plant Ḟ = K_I y - K_x ẋ with
K_I = Σ A_e hy_e/c_e [N/s], K_x = Σ A_e^2/c_e [N/m], Kv = K_x/K_I [s/m], k_rot = τ^2 K_x.

Everything here is pure numerics (numpy/scipy), SI inside.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
from scipy import signal
from scipy.optimize import brentq

from .kinematics import cylinder_length_m, tau_m
from .parameters import ControllerSettings, PositionerParameters, RigParameters
from .profiles import TorqueProfile, builtin_profile
from .units import BAR, L_MIN, LITRE, P_ATM_PA

FIG10_POLE = complex(-27.9, 36.3)
"""The point marked on the paper's Fig. 10 root locus [rad/s] (physics.md sec. 1.4)."""
FIG10_OMEGA_N = 2.0 * math.pi * 12.0
"""ωn of the servo-relief valve assumed by the Fig. 10 fit: 12 Hz [rad/s]."""
FIG10_GAIN = 3.78e-9
"""The gain printed at Fig. 10's marked point; the paper gives no unit (physics.md 1.4, 4.5)."""
DESIGN_PRESSURE_PA = 150.0 * BAR
"""P_design: the operating pressure assigned to Fig. 10 (physics.md sec. 4.5) [Pa]."""
FILTER_ZETA = 0.707
"""Damping of the 2nd-order torque-feedback filter LP2 (physics.md sec. 7, 9)."""
PI_ZERO_RATIO_A = 4.0
"""Strategy A: Ki_A = Kp_A ωc / 4 (physics.md sec. 3.2)."""
CAVITATION_PA = -0.9 * BAR
"""P_cav [Pa, gauge] (physics.md sec. 8.2 step 7)."""


# ---------------------------------------------------------------------------------------------
# eqs. (7)-(9): transfer functions of the strategy-B node


def _den(k: float, c: float, omega_n: float, zeta: float) -> list[float]:
    """Δ(s) = c s^3 + 2ξωn c s^2 + ωn^2 c s + k ωn^2 (eq. (7))."""
    _check_node(k, c, omega_n, zeta)
    return [c, 2.0 * zeta * omega_n * c, omega_n**2 * c, k * omega_n**2]


def _check_node(k: float, c: float, omega_n: float, zeta: float) -> None:
    for name, v in (("k", k), ("c", c), ("omega_n", omega_n), ("zeta", zeta)):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{name} must be a positive finite number, got {v!r}")


def gpump_tf(k: float, c: float, omega_n: float, zeta: float, tau: float,
             A: float) -> signal.TransferFunction:
    """Gpump(s) = τ A D(s)/Δ(s) of eq. (8): torque [N m] per pump flow [m^3/s].

    DC gain τA/k: a stiffer relief valve (higher k) rejects the pump flow better.
    k [m^3/(s Pa)], c [m^3/Pa], omega_n [rad/s], zeta [-], tau [m], A [m^2].
    """
    num = [tau * A, tau * A * 2.0 * zeta * omega_n, tau * A * omega_n**2]
    return signal.TransferFunction(num, _den(k, c, omega_n, zeta))


def gref_tf(k: float, c: float, omega_n: float, zeta: float, tau: float,
            A: float) -> signal.TransferFunction:
    """Gref(s) = τ A k ωn^2/Δ(s) of eq. (8): torque [N m] per pressure reference [Pa].

    DC gain τA. Symbols as in :func:`gpump_tf`.
    """
    return signal.TransferFunction([tau * A * k * omega_n**2], _den(k, c, omega_n, zeta))


def krig_tf(k: float, c: float, omega_n: float, zeta: float, tau: float,
            A: float) -> signal.TransferFunction:
    """Krig(s) = τ A^2 s D(s)/Δ(s) of eq. (8): torque [N m] per rod displacement x [m].

    Low frequency τA^2 s/k (a damper, Krig(0) = 0); high frequency τA^2/c (eq. (9)).
    """
    g = tau * A**2
    num = [g, g * 2.0 * zeta * omega_n, g * omega_n**2, 0.0]
    return signal.TransferFunction(num, _den(k, c, omega_n, zeta))


def krig_rot_tf(k: float, c: float, omega_n: float, zeta: float, tau: float,
                A: float) -> signal.TransferFunction:
    """K_rot(s) = τ Krig(s) [N m/rad]: rig torque per shaft angle; τ^2 A^2/c above ωn."""
    g = tau**2 * A**2
    num = [g, g * 2.0 * zeta * omega_n, g * omega_n**2, 0.0]
    return signal.TransferFunction(num, _den(k, c, omega_n, zeta))


def krig_rot_high_freq(c: float, tau: float, A: float) -> float:
    """Eq. (9) in rotational form: τ^2 A^2/c [N m/rad] (c [m^3/Pa], τ [m], A [m^2])."""
    return tau**2 * A**2 / c


def krig_shape(w, k_over_c: float, omega_n: float, zeta: float) -> np.ndarray:
    """|Krig(jω)| / (τA^2/c) = |s D/(s D + (k/c) ωn^2)| at s = jω (eq. (8)), ``w`` [rad/s]."""
    s = 1j * np.asarray(w, dtype=float)
    sD = s * (s * s + 2.0 * zeta * omega_n * s + omega_n**2)
    return np.abs(sD / (sD + k_over_c * omega_n**2))


def krig_peak_factor(k_over_c, omega_n: float, zeta: float, n: int = 4000) -> np.ndarray:
    """Ms = max over ω of |s D/(s D + (k/c) ωn^2)| (vectorised over ``k_over_c`` [1/s]).

    Peak |Krig_rot(jω)| = Ms τ^2 A^2/c (physics.md sec. 4.7 (d)). Dense log grid from
    ωn/1000 to 1000 ωn with a parabolic refinement of the maximum in log ω.
    """
    K = np.atleast_1d(np.asarray(k_over_c, dtype=float))
    lw = np.linspace(math.log(omega_n) - 3 * math.log(10), math.log(omega_n) + 3 * math.log(10), n)
    s = 1j * np.exp(lw)[None, :]
    sD = s * (s * s + 2.0 * zeta * omega_n * s + omega_n**2)
    mag = np.abs(sD / (sD + K[:, None] * omega_n**2))
    i = np.clip(np.argmax(mag, axis=1), 1, n - 2)
    rows = np.arange(len(K))
    y0, y1, y2 = mag[rows, i - 1], mag[rows, i], mag[rows, i + 1]
    den = y0 - 2 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        peak = np.where(den < 0, y1 - 0.125 * (y2 - y0) ** 2 / den, y1)
    peak = np.maximum(peak, mag.max(axis=1))
    return peak if np.ndim(k_over_c) else peak[0]


def routh_limit_k_over_c(omega_n: float, zeta: float) -> float:
    """Routh stability limit of the B node: k/c < 2 ξ ωn [1/s]."""
    return 2.0 * zeta * omega_n


def critical_k(c: float, omega_n: float, zeta: float) -> float:
    """k_crit = 2 ξ ωn c [m^3/(s Pa)]: the relief gain where the locus crosses the jω axis."""
    return routh_limit_k_over_c(omega_n, zeta) * c


def gref_poles(k_over_c, omega_n: float, zeta: float) -> np.ndarray:
    """Closed-loop poles of Gref: roots of s^3 + 2ξωn s^2 + ωn^2 s + (k/c) ωn^2 = 0.

    ``k_over_c`` [1/s] scalar or array; returns shape (3,) or (n, 3), complex [rad/s], each
    row sorted by decreasing real part (the dominant pole first).
    """
    K = np.atleast_1d(np.asarray(k_over_c, dtype=float))
    out = np.empty((len(K), 3), dtype=complex)
    for j, kc in enumerate(K):
        r = np.roots([1.0, 2.0 * zeta * omega_n, omega_n**2, kc * omega_n**2])
        out[j] = r[np.lexsort((-r.imag, -r.real))]
    return out if np.ndim(k_over_c) else out[0]


def root_locus(k, c: float, omega_n: float, zeta: float) -> np.ndarray:
    """Root locus of Gref over the relief gain ``k`` [m^3/(s Pa)] at compliance ``c``:
    the closed-loop poles of 1 + k ωn^2/(c s D(s)) = 0, shape (len(k), 3) [rad/s]."""
    return gref_poles(np.asarray(k, dtype=float) / c, omega_n, zeta)


def dominant_pole(k_over_c: float, omega_n: float, zeta: float) -> complex:
    """The pole of Gref with the largest real part (upper one of a complex pair) [rad/s]."""
    return complex(gref_poles(k_over_c, omega_n, zeta)[0])


def gref_bandwidth(k_over_c: float, omega_n: float, zeta: float) -> float:
    """-3 dB bandwidth [rad/s] of Gref/(τA) = (k/c) ωn^2/(s D + (k/c) ωn^2) (DC gain 1):
    the highest ω where the magnitude crosses 1/sqrt(2) downwards."""

    def mag(w: float) -> float:
        s = 1j * w
        return abs(k_over_c * omega_n**2 / (s * (s * s + 2 * zeta * omega_n * s + omega_n**2)
                                            + k_over_c * omega_n**2))

    w = np.logspace(math.log10(omega_n) - 5, math.log10(omega_n) + 3, 4000)
    m = np.array([mag(x) for x in w]) - 1.0 / math.sqrt(2.0)
    idx = np.flatnonzero((m[:-1] >= 0) & (m[1:] < 0))
    if len(idx) == 0:
        raise ValueError("no -3 dB crossing found")
    i = idx[-1]
    return float(brentq(lambda x: mag(x) - 1.0 / math.sqrt(2.0), w[i], w[i + 1], xtol=1e-12))


# ---------------------------------------------------------------------------------------------
# Fig. 10 fit (physics.md sec. 4.5)


@dataclass(frozen=True)
class Fig10Fit:
    """ξ and k/c recovered from the marked point of Fig. 10 and what follows from them."""

    s_star: complex  # marked pole [rad/s]
    omega_n_rad_s: float
    zeta: float  # from the angle condition
    k_over_c: float  # from the gain condition [1/s]
    poles: tuple[complex, complex, complex]  # closed-loop poles at that gain [rad/s]
    routh_limit_k_over_c: float  # 2 ξ ωn [1/s]
    gain_margin: float  # k_crit/k
    bandwidth_rad_s: float  # -3 dB of Gref
    marked_damping: float  # -Re s*/|s*|
    marked_frequency_rad_s: float  # |s*|

    @property
    def bandwidth_hz(self) -> float:
        return self.bandwidth_rad_s / (2.0 * math.pi)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["s_star"] = [self.s_star.real, self.s_star.imag]
        d["poles"] = [[p.real, p.imag] for p in self.poles]
        d["bandwidth_hz"] = self.bandwidth_hz
        return {k: (float(v) if isinstance(v, float | np.floating) else v) for k, v in d.items()}


def angle_residual(zeta: float, s_star: complex, omega_n: float) -> float:
    """Angle condition of the locus 1 + K ωn^2/(s D(s)) = 0 at ``s_star``: arg(-s D(s)) [rad],
    zero when s* lies on the locus (s D(s*) real negative)."""
    sD = s_star * (s_star**2 + 2.0 * zeta * omega_n * s_star + omega_n**2)
    return float(np.angle(-sD))


def fit_fig10(s_star: complex = FIG10_POLE, omega_n: float = FIG10_OMEGA_N,
              zeta_bounds: tuple[float, float] = (0.05, 2.0)) -> Fig10Fit:
    """Recover ξ (angle condition) and k/c (gain condition) from a point ``s_star`` [rad/s]
    of the Gref root locus over k, given ``omega_n`` [rad/s] (physics.md sec. 4.5).

    Angle: arg(s* D(s*)) = ±180 deg, solved for ξ with brentq. Gain: k/c = |s* D(s*)|/ωn^2.
    """
    z = np.linspace(zeta_bounds[0], zeta_bounds[1], 800)
    r = np.array([angle_residual(x, s_star, omega_n) for x in z])
    idx = [i for i in range(len(z) - 1)
           if r[i] * r[i + 1] <= 0 and abs(r[i]) < 1.0 and abs(r[i + 1]) < 1.0]
    if not idx:
        raise ValueError(f"the locus passes through {s_star} for no damping in {zeta_bounds} "
                         f"at omega_n = {omega_n:g} rad/s")
    i = idx[0]
    zeta = float(brentq(angle_residual, z[i], z[i + 1], args=(s_star, omega_n), xtol=1e-14))
    sD = s_star * (s_star**2 + 2.0 * zeta * omega_n * s_star + omega_n**2)
    k_over_c = float(abs(sD) / omega_n**2)
    poles = gref_poles(k_over_c, omega_n, zeta)
    limit = routh_limit_k_over_c(omega_n, zeta)
    return Fig10Fit(
        s_star=complex(s_star),
        omega_n_rad_s=float(omega_n),
        zeta=zeta,
        k_over_c=k_over_c,
        poles=(complex(poles[0]), complex(poles[1]), complex(poles[2])),
        routh_limit_k_over_c=limit,
        gain_margin=limit / k_over_c,
        bandwidth_rad_s=gref_bandwidth(k_over_c, omega_n, zeta),
        marked_damping=float(-s_star.real / abs(s_star)),
        marked_frequency_rad_s=float(abs(s_star)),
    )


# ---------------------------------------------------------------------------------------------
# node compliance, eq. (6)


def gas_compliance_array(P, V0: float, p0_abs: float, kappa: float) -> np.ndarray:
    """Eq. (6) gas term |dV_acc/dP| = V_acc/(κ p_abs) [m^3/Pa], vectorised over gauge ``P``
    [Pa]; zero at or below the precharge ``p0_abs`` [Pa abs]. V0 [m^3], κ [-]."""
    p_abs = np.asarray(P, dtype=float) + P_ATM_PA
    safe = np.maximum(p_abs, p0_abs)
    c = V0 * (p0_abs / safe) ** (1.0 / kappa) / (kappa * safe)
    return np.where((p_abs > p0_abs) & (V0 > 0.0), c, 0.0)


def relief_omega_n(rig: RigParameters) -> float:
    """ωn of the servo-relief valve [rad/s]."""
    return 2.0 * math.pi * rig.relief_natural_freq_hz


def chamber_volumes_m3(alpha_rad, rig: RigParameters) -> tuple[np.ndarray, np.ndarray]:
    """(V_cap, V_ann) [m^3] at rig angle α with rigid joints: x_p = l(α) - l0 (sec. 8.2 step 2).

    V_cap = V_dead + A_cap x_p,  V_ann = V_dead + A_ann (S - x_p).
    """
    l = cylinder_length_m(alpha_rad, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)
    x_p = l - rig.l0_m
    v_dead = rig.dead_volume_l * LITRE
    return v_dead + rig.cap_area_m2 * x_p, v_dead + rig.annulus_area_m2 * (rig.stroke_m - x_p)


def active_area_m2(direction: int, rig: RigParameters) -> float:
    """Strategy B's active piston area: annulus for opening (+1), cap for closing (-1)."""
    return rig.annulus_area_m2 if direction > 0 else rig.cap_area_m2


def node_oil_volume_m3(rig: RigParameters, alpha_rad=0.0, direction: int = 1):
    """Oil of the B node [m^3]: the active chamber at α (annulus if ``direction`` = +1, cap if
    -1) plus V_node. The default (α = 0, annulus) is the 0.65 L of physics.md sec. 4.6."""
    v_cap, v_ann = chamber_volumes_m3(alpha_rad, rig)
    return (v_ann if direction > 0 else v_cap) + rig.node_volume_l * LITRE


def node_scaling(rig: RigParameters, s_m: float = 1.0) -> tuple[float, float]:
    """(k, p0_abs) for a profile scaled by ``s_m`` with adjustable compliance (sec. 4.6 item 3):
    p0 → s_M p0, k → k/s_M; the rig's own values if ``rig.adjustable_compliance`` is off."""
    if not rig.adjustable_compliance:
        s_m = 1.0
    return rig.relief_gain_m3_s_pa / s_m, rig.accumulator_precharge_bar_abs * BAR * s_m


def node_compliance(P, rig: RigParameters, oil_volume_m3=None, s_m: float = 1.0,
                    accumulator_volume_m3: float | None = None) -> np.ndarray:
    """Eq. (6): c(P) = V_oil/Eb + V_acc/(κ p_abs) [m^3/Pa] of the B node at gauge ``P`` [Pa].

    ``oil_volume_m3`` defaults to the annulus at mid-angle plus V_node (0.65 L, sec. 4.6);
    ``s_m`` applies the adjustable compliance; ``accumulator_volume_m3`` overrides V0.
    """
    if oil_volume_m3 is None:
        oil_volume_m3 = node_oil_volume_m3(rig)
    _, p0 = node_scaling(rig, s_m)
    V0 = rig.accumulator_volume_l * LITRE if accumulator_volume_m3 is None \
        else accumulator_volume_m3
    out = np.asarray(oil_volume_m3, dtype=float) / rig.bulk_modulus_pa \
        + gas_compliance_array(P, V0, p0, rig.accumulator_kappa)
    return out if out.ndim else float(out)


def fit_precharge_pa(k: float, k_over_c: float, p_design_pa: float, V0: float,
                     oil_volume_m3: float, bulk_modulus_pa: float, kappa: float) -> float:
    """Precharge p0 [Pa abs] such that c(P_design) = k/(k/c) with gas volume ``V0`` [m^3] and
    ``oil_volume_m3`` of oil (sec. 4.6: 9.87 bar abs for the defaults)."""
    target = k / k_over_c - oil_volume_m3 / bulk_modulus_pa
    if target <= 0:
        raise ValueError("the oil alone is already softer than k/(k/c): no precharge fits")
    p_abs = p_design_pa + P_ATM_PA

    def f(p0: float) -> float:
        return float(gas_compliance_array(p_design_pa, V0, p0, kappa)) - target

    lo, hi = 1.0, p_abs * (1.0 - 1e-12)
    if f(hi) < 0 or f(lo) > 0:
        raise ValueError("no precharge below the design pressure gives the target compliance")
    return float(brentq(f, lo, hi, xtol=1e-9, rtol=1e-14))


@dataclass(frozen=True)
class CompliancePoint:
    """One row of the sec. 4.6 table."""

    pressure_bar: float
    compliance_m3_pa: float
    k_over_c: float  # [1/s]
    routh_fraction: float  # (k/c)/(2ξωn)
    krig_rot_annulus_nm_rad: float  # τ0^2 A_ann^2/c
    krig_rot_cap_nm_rad: float  # τ0^2 A_cap^2/c
    dominant_pole: complex  # [rad/s]

    def as_dict(self) -> dict:
        d = asdict(self)
        d["dominant_pole"] = [self.dominant_pole.real, self.dominant_pole.imag]
        return {k: (float(v) if isinstance(v, float | np.floating) else v) for k, v in d.items()}


def compliance_table(rig: RigParameters | None = None,
                     pressures_bar=(5.0, 12.0, 20.0, 40.0, 75.0, 150.0, 191.0, 305.0),
                     alpha_rad: float = 0.0) -> list[CompliancePoint]:
    """The sec. 4.6 table: c(P), k/c, (k/c)/(2ξωn), τ0^2 A^2/c for both areas and the dominant
    Gref pole, with the node oil at ``alpha_rad`` (annulus + V_node) and τ0 = τ(alpha_rad)."""
    rig = rig or RigParameters()
    wn, zeta, k = relief_omega_n(rig), rig.relief_damping, rig.relief_gain_m3_s_pa
    tau0 = float(tau_m(alpha_rad, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m))
    oil = float(node_oil_volume_m3(rig, alpha_rad, +1))
    rows = []
    for p_bar in pressures_bar:
        c = float(node_compliance(p_bar * BAR, rig, oil))
        kc = k / c
        rows.append(CompliancePoint(
            pressure_bar=float(p_bar), compliance_m3_pa=c, k_over_c=kc,
            routh_fraction=kc / routh_limit_k_over_c(wn, zeta),
            krig_rot_annulus_nm_rad=krig_rot_high_freq(c, tau0, rig.annulus_area_m2),
            krig_rot_cap_nm_rad=krig_rot_high_freq(c, tau0, rig.cap_area_m2),
            dominant_pole=dominant_pole(kc, wn, zeta),
        ))
    return rows


# ---------------------------------------------------------------------------------------------
# Strategy A: chamber pressures, K_I, K_x, Kv (sec. 3.1, 3.2)


def valve_edge_coefficient(rig: RigParameters) -> float:
    """K_v = Q_N/sqrt(Δp_N) of an annulus edge [m^3/(s sqrt(Pa))]; cap edges are 2 K_v."""
    return rig.valve_nominal_flow_l_min * L_MIN / math.sqrt(rig.valve_nominal_drop_bar * BAR)


def strategy_a_chamber_pressures(force_n, direction: int, rig: RigParameters,
                                 supply_pa: float | None = None, tank_pa: float = 0.0,
                                 cap_edge_ratio: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Steady (P_cap, P_ann) [Pa] of Strategy A while the rod moves, with no seal friction.

    Flow continuity through the metering edges (cap edges ``cap_edge_ratio`` x K_v) gives
    Δp_cap = r Δp_ann, r = (A_cap/(cap_edge_ratio A_ann))^2, and the force balance
    A_cap P_cap - A_ann P_ann = F (``force_n``, positive extending). ``direction`` +1: the rod
    extends (cap from P_s, annulus to tank); -1: it retracts (cap to tank, annulus from P_s).
    """
    F = np.asarray(force_n, dtype=float)
    Ps = rig.supply_set_bar * BAR if supply_pa is None else supply_pa
    Ac, Aa = rig.cap_area_m2, rig.annulus_area_m2
    r = (Ac / (cap_edge_ratio * Aa)) ** 2
    if direction > 0:  # Ps - Pc = r (Pa - PT)
        Pa = (Ac * (Ps + r * tank_pa) - F) / (r * Ac + Aa)
        Pc = Ps - r * (Pa - tank_pa)
    else:  # Pc - PT = r (Ps - Pa)
        Pa = (Ac * (tank_pa + r * Ps) - F) / (r * Ac + Aa)
        Pc = tank_pa + r * (Ps - Pa)
    return Pc, Pa


@dataclass(frozen=True)
class StrategyAGains:
    """The linear force plant of Strategy A at one operating point (sec. 3.1, 3.2)."""

    K_I: np.ndarray  # [N/s per unit spool]
    K_x: np.ndarray  # [N/m]
    Kv: np.ndarray  # K_x/K_I [s/m]
    k_rot: np.ndarray  # τ^2 K_x [N m/rad]
    drop_cap_pa: np.ndarray
    drop_ann_pa: np.ndarray


def strategy_a_gains(P_cap, P_ann, alpha_rad, direction: int, rig: RigParameters,
                     supply_pa: float | None = None, tank_pa: float = 0.0,
                     port_compliance_m3_pa: float | None = None,
                     min_edge_drop_pa: float = 5.0 * BAR, cap_edge_ratio: float = 2.0,
                     cavitation_pa: float = CAVITATION_PA) -> StrategyAGains:
    """K_I, K_x, Kv and k_rot = τ^2 K_x from the chamber pressures (sec. 3.1, 3.2 schedule).

    c_e = V_e/Eb + c_port, hy_e = K_e sqrt(Δp_e), Δp_e ≥ ``min_edge_drop_pa`` chosen by the
    spool side (``direction`` +1: P_s → cap, annulus → T; -1: annulus from P_s, cap → T);
    a chamber within 0.5 bar of P_cav contributes to neither sum.
    K_I = Σ A_e hy_e/c_e [N/s], K_x = Σ A_e^2/c_e [N/m], Kv = K_x/K_I [s/m].
    ``port_compliance_m3_pa`` defaults to the rig's c_port (0 gives the oil-only figures).
    """
    Pc = np.asarray(P_cap, dtype=float)
    Pa = np.asarray(P_ann, dtype=float)
    Ps = rig.supply_set_bar * BAR if supply_pa is None else supply_pa
    cp = rig.port_compliance_m3_pa if port_compliance_m3_pa is None else port_compliance_m3_pa
    v_cap, v_ann = chamber_volumes_m3(alpha_rad, rig)
    c_cap = v_cap / rig.bulk_modulus_pa + cp
    c_ann = v_ann / rig.bulk_modulus_pa + cp
    if direction > 0:
        dpc, dpa = Ps - Pc, Pa - tank_pa
    else:
        dpc, dpa = Pc - tank_pa, Ps - Pa
    dpc = np.maximum(dpc, min_edge_drop_pa)
    dpa = np.maximum(dpa, min_edge_drop_pa)
    Kv_edge = valve_edge_coefficient(rig)
    on_c = (Pc > cavitation_pa + 0.5 * BAR).astype(float)
    on_a = (Pa > cavitation_pa + 0.5 * BAR).astype(float)
    Ac, Aa = rig.cap_area_m2, rig.annulus_area_m2
    K_I = on_c * Ac * cap_edge_ratio * Kv_edge * np.sqrt(dpc) / c_cap \
        + on_a * Aa * Kv_edge * np.sqrt(dpa) / c_ann
    K_x = on_c * Ac**2 / c_cap + on_a * Aa**2 / c_ann
    tau = tau_m(alpha_rad, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        Kv = np.where(K_I > 0, K_x / K_I, np.inf)
    return StrategyAGains(K_I=K_I, K_x=K_x, Kv=Kv, k_rot=tau**2 * K_x,
                          drop_cap_pa=dpc, drop_ann_pa=dpa)


def strategy_a_oil_stiffness(alpha_rad, rig: RigParameters,
                             port_compliance_m3_pa: float = 0.0) -> np.ndarray:
    """k_rot = τ^2 K_x [N m/rad] of Strategy A (both chambers, rigid joints), oil only by
    default (1.55e6 N m/rad at mid-angle); pass c_port for the calibrated A."""
    v_cap, v_ann = chamber_volumes_m3(alpha_rad, rig)
    c_cap = v_cap / rig.bulk_modulus_pa + port_compliance_m3_pa
    c_ann = v_ann / rig.bulk_modulus_pa + port_compliance_m3_pa
    tau = tau_m(alpha_rad, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)
    return tau**2 * (rig.cap_area_m2**2 / c_cap + rig.annulus_area_m2**2 / c_ann)


def strategy_a_run(profile: TorqueProfile, rig: RigParameters, direction: int,
                   n: int = 181) -> dict[str, np.ndarray]:
    """Strategy A along one run of ``profile``: F_des = -dir Mref/τ, the steady chamber
    pressures and the gains of :func:`strategy_a_gains` on ``n`` angles."""
    phi = np.linspace(0.0, profile.run_deg, n)
    alpha = (phi - 0.5 * profile.run_deg) * math.pi / 180.0
    tau = tau_m(alpha, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)
    M = profile.torque_nm(phi, direction)
    F = -direction * M / tau
    Pc, Pa = strategy_a_chamber_pressures(F, direction, rig)
    g = strategy_a_gains(Pc, Pa, alpha, direction, rig)
    return {"opening_deg": phi, "alpha_rad": alpha, "P_cap_pa": Pc, "P_ann_pa": Pa,
            "K_I": g.K_I, "K_x": g.K_x, "Kv": g.Kv, "k_rot": g.k_rot,
            "drop_cap_pa": g.drop_cap_pa, "drop_ann_pa": g.drop_ann_pa}


# ---------------------------------------------------------------------------------------------
# small gain, sec. 5 and 4.7 (d)


def yoke_geometry(alpha_rad, positioner: PositionerParameters, run_deg: float):
    """(y, dy/dθ, V_pn) of the scotch yoke at θ = α (sec. 6.1, 6.3): y = a(tanθ - tanθ_c)
    [m], dy/dθ = a/cos^2 θ [m/rad], V_pn = V_d,pn + A_pn y [m^3]; θ_c = -run/2."""
    th = np.asarray(alpha_rad, dtype=float)
    a = positioner.yoke_arm_m
    th_c = -0.5 * run_deg * math.pi / 180.0
    y = a * (np.tan(th) - math.tan(th_c))
    dy = a / np.cos(th) ** 2
    A_pn = math.pi / 4.0 * positioner.piston_bore_m**2
    return y, dy, positioner.dead_volume_l * LITRE + A_pn * y


def quasi_static_air_pressure(alpha_rad, torque_nm, direction: int,
                              positioner: PositionerParameters, run_deg: float) -> np.ndarray:
    """Frictionless quasi-static air pressure [Pa gauge] holding the rig torque (sec. 6.2):
    p A_pn = F_spr(y) + dir · M/(dy/dθ), F_spr = F_s0 + k_s y (air opens, spring closes)."""
    y, dy, _ = yoke_geometry(alpha_rad, positioner, run_deg)
    A_pn = math.pi / 4.0 * positioner.piston_bore_m**2
    f_spr = positioner.spring_preload_n + positioner.spring_rate_n_m * y
    p = (f_spr + direction * np.asarray(torque_nm, dtype=float) / dy) / A_pn
    return np.maximum(p, 0.0)


def positioner_stiffness(alpha_rad, p_gauge_pa, positioner: PositionerParameters,
                         run_deg: float) -> np.ndarray:
    """K_pos = (n p A_pn^2/V + k_s)(dy/dθ)^2 [N m/rad] (sec. 4.7 (d)): the air spring at
    absolute pressure p = P + P_atm plus the return spring, reflected through the yoke."""
    _, dy, V = yoke_geometry(alpha_rad, positioner, run_deg)
    A_pn = math.pi / 4.0 * positioner.piston_bore_m**2
    p_abs = np.asarray(p_gauge_pa, dtype=float) + P_ATM_PA
    return (positioner.polytropic_n * p_abs * A_pn**2 / V + positioner.spring_rate_n_m) * dy**2


def static_pressure_run(profile: TorqueProfile, rig: RigParameters, direction: int,
                        n: int = 181) -> dict[str, np.ndarray]:
    """Pstat = Mref/(τ A) (eq. (4)) along one run on ``n`` opening angles."""
    phi = np.linspace(0.0, profile.run_deg, n)
    alpha = (phi - 0.5 * profile.run_deg) * math.pi / 180.0
    tau = tau_m(alpha, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)
    M = profile.torque_nm(phi, direction)
    return {"opening_deg": phi, "alpha_rad": alpha, "tau_m": tau, "torque_nm": M,
            "pressure_pa": M / (tau * active_area_m2(direction, rig))}


def small_gain_curves(rig: RigParameters | None = None, profile: TorqueProfile | None = None,
                      positioner: PositionerParameters | None = None,
                      n: int = 181) -> dict[str, dict[str, np.ndarray]]:
    """Both sides of the small-gain condition of sec. 5 along both runs of Strategy B.

    At each angle of a run: P = Pstat, c = c(P) with the active chamber + V_node (eq. (6)),
    the peak over ω of |Krig_rot(jω)| = Ms(k/c) τ^2 A^2/c (near the relief valve's ωn, where
    the actuator's dynamic stiffness is its pneumatic stiffness) and, at the same angle,
    K_pos at the frictionless quasi-static air pressure and at supply [N·m/rad]. The
    condition compares the two at the same angle, not a minimum of one with a maximum of the
    other. Per run: opening_deg, alpha_rad, peak_krig_rot, k_over_c, peak_factor, k_pos,
    k_pos_supply, ratio (= peak_krig_rot/k_pos).
    """
    rig = rig or RigParameters()
    profile = profile or builtin_profile("paper-nominal")
    positioner = positioner or PositionerParameters()
    s_m = profile_scale(profile, rig)
    k, _ = node_scaling(rig, s_m)
    wn, zeta = relief_omega_n(rig), rig.relief_damping
    out: dict = {}
    for name, d in (("opening", +1), ("closing", -1)):
        st = static_pressure_run(profile, rig, d, n)
        A = active_area_m2(d, rig)
        oil = node_oil_volume_m3(rig, st["alpha_rad"], d)
        c = node_compliance(st["pressure_pa"], rig, oil, s_m)
        ms = krig_peak_factor(k / c, wn, zeta)
        peak = ms * st["tau_m"] ** 2 * A**2 / c
        p_air = quasi_static_air_pressure(st["alpha_rad"], st["torque_nm"], d, positioner,
                                          profile.run_deg)
        k_pos = positioner_stiffness(st["alpha_rad"], p_air, positioner, profile.run_deg)
        k_sup = positioner_stiffness(st["alpha_rad"], positioner.supply_pressure_bar * BAR,
                                     positioner, profile.run_deg)
        out[name] = {"opening_deg": st["opening_deg"], "alpha_rad": st["alpha_rad"],
                     "peak_krig_rot": peak, "k_over_c": k / c, "peak_factor": ms,
                     "k_pos": k_pos, "k_pos_supply": k_sup, "ratio": peak / k_pos}
    return out


def small_gain_check(rig: RigParameters | None = None, profile: TorqueProfile | None = None,
                     positioner: PositionerParameters | None = None, n: int = 181) -> dict:
    """Small-gain check of sec. 5 along both nominal runs of Strategy B
    (:func:`small_gain_curves`): per run the peak range, the max ratio |Krig_rot|/K_pos and
    where, K_pos at supply."""
    curves = small_gain_curves(rig, profile, positioner, n)
    out: dict = {}
    for name in ("opening", "closing"):
        cv = curves[name]
        peak, ms, k_sup, ratio = (cv["peak_krig_rot"], cv["peak_factor"], cv["k_pos_supply"],
                                  cv["ratio"])
        st = {"alpha_rad": cv["alpha_rad"]}
        c_ratio = cv["k_over_c"]
        i = int(np.argmax(ratio))
        out[name] = {
            "peak_krig_rot_min_nm_rad": float(peak.min()),
            "peak_krig_rot_max_nm_rad": float(peak.max()),
            "peak_factor_max": float(ms.max()),
            "k_over_c_min": float(c_ratio.min()),
            "k_over_c_max": float(c_ratio.max()),
            "max_ratio": float(ratio[i]),
            "max_ratio_alpha_deg": float(st["alpha_rad"][i] * 180.0 / math.pi),
            "max_ratio_at_supply": float((peak / k_sup).max()),
            "k_pos_supply_min_nm_rad": float(k_sup.min()),
            "k_pos_supply_max_nm_rad": float(k_sup.max()),
        }
    out["max_ratio"] = max(out["opening"]["max_ratio"], out["closing"]["max_ratio"])
    out["satisfied"] = bool(out["max_ratio"] < 1.0)
    return out


def profile_scale(profile: TorqueProfile, rig: RigParameters) -> float:
    """s_M of a profile for the adjustable compliance: max torque / rig's nominal torque."""
    if not rig.adjustable_compliance:
        return 1.0
    return profile.max_torque_nm / rig.nominal_torque_nm


# ---------------------------------------------------------------------------------------------
# open-loop responses and margins of the torque loops (sec. 3.2, 4.1)


def lp2(s, f_hz: float, zeta: float = FILTER_ZETA):
    """2nd-order low-pass ω^2/(s^2 + 2ζωs + ω^2) at ``f_hz`` (torque filter, valve)."""
    w = 2.0 * math.pi * f_hz
    return w * w / (s * s + 2.0 * zeta * w * s + w * w)


def zoh_and_delay(s, rate_hz: float):
    """Sampling at ``rate_hz``: zero-order hold (1 - e^{-sT})/(sT) times one period of
    computational delay e^{-sT}, T = 1/rate (output applied one period after its sample)."""
    T = 1.0 / rate_hz
    return (1.0 - np.exp(-s * T)) / (s * T) * np.exp(-s * T)


def strategy_b_open_loop(w, *, k: float, c: float, omega_n: float, zeta: float,
                         omega_b: float, kp_max: float, filter_hz: float, rate_hz: float,
                         filter_zeta: float = FILTER_ZETA, c_hat: float | None = None):
    """L_B(jω) of Strategy B's torque loop (sec. 4.1), ``w`` [rad/s]:

        L = (kp + ω_B/s) · k ωn^2/Δ(s) · LP2(s) · ZOH · e^{-sT}

    i.e. the scheduled PI Kp_B = kp/(τA), Ki_B = ω_B/(τA) times Gref (τA cancels),
    kp = min(ω_B c(P̂)/k, kp_max) with ``c_hat`` = c(P̂) (default ``c``).
    """
    s = 1j * np.asarray(w, dtype=float)
    kp = min(omega_b * (c if c_hat is None else c_hat) / k, kp_max)
    g = k * omega_n**2 / (c * s * (s * s + 2.0 * zeta * omega_n * s + omega_n**2)
                          + k * omega_n**2)
    return (kp + omega_b / s) * g * lp2(s, filter_hz, filter_zeta) * zoh_and_delay(s, rate_hz)


def strategy_a_open_loop(w, *, crossover_hz: float, valve_hz: float, valve_zeta: float,
                         filter_hz: float, rate_hz: float, filter_zeta: float = FILTER_ZETA,
                         pi_zero_ratio: float = PI_ZERO_RATIO_A):
    """L_A(jω) of Strategy A's force loop (sec. 3.2), ``w`` [rad/s]:

        L = Kp_A (1 + ωc/(4s)) · K_I/s · V(s) · LP2(s) · ZOH · e^{-sT},  Kp_A = ωc/K_I

    The Kv = K_x/K_I feed-forward cancels -K_x ẋ, leaving Ḟ = K_I y (K_I cancels); V(s) is
    the 2nd-order proportional valve.
    """
    s = 1j * np.asarray(w, dtype=float)
    wc = 2.0 * math.pi * crossover_hz
    return (wc * (1.0 + wc / (pi_zero_ratio * s)) / s * lp2(s, valve_hz, valve_zeta)
            * lp2(s, filter_hz, filter_zeta) * zoh_and_delay(s, rate_hz))


def velocity_estimate(s, rate_hz: float, filter_hz: float):
    """The controller's α̇ estimate per true α̇ (sec. 8.2 step 9): the encoder difference over
    one period, a first-order low-pass at ``filter_hz`` and the period's output delay,
    D(s) = (1 - e^{-sT})/(sT) · 1/(1 + s/ω_f) · e^{-sT}."""
    return zoh_and_delay(s, rate_hz) / (1.0 + s / (2.0 * math.pi * filter_hz))


def krig_a_rot(w, *, k_x: float, tau: float, rig: RigParameters,
               settings: ControllerSettings, rate_hz: float | None = None) -> np.ndarray:
    """Strategy A's interaction stiffness Krig_A,rot(jω) [N·m/rad] (sec. 3.2, 5), ``w``
    [rad/s], at an operating point with force-plant stiffness K_x = Σ A_e^2/c_e [N/m] and
    transmission ratio τ [m]:

        Krig_A,rot(s) = τ^2 K_x (1 - V(s) D(s)) / (1 + L_A(s))

    from Ḟ = K_I y - K_x ẋ, i = C(F_des - LP2 F) + Kv ẋ_meas with Kv = K_x/K_I: the
    velocity feed-forward cancels the oil's stiffness below the valve's bandwidth (V the
    valve, D the velocity estimate, :func:`velocity_estimate`), the force loop L_A
    (:func:`strategy_a_open_loop`) softens what is left, and above both τ^2 K_x remains
    (physics.md's τ A (G2 - Kv s G1)/(1 + L_A) with D = 1). Complex values."""
    rate = settings.rate_hz if rate_hz is None else rate_hz
    s = 1j * np.asarray(w, dtype=float)
    V = lp2(s, rig.valve_natural_freq_hz, rig.valve_damping)
    D = velocity_estimate(s, rate, settings.velocity_filter_hz)
    L = strategy_a_open_loop(w, crossover_hz=settings.flow_crossover_hz,
                             valve_hz=rig.valve_natural_freq_hz, valve_zeta=rig.valve_damping,
                             filter_hz=rig.torque_filter_hz, rate_hz=rate)
    return tau**2 * k_x * (1.0 - V * D) / (1.0 + L)


@dataclass(frozen=True)
class LoopMargins:
    """Classical margins of an open-loop response L(jω)."""

    crossover_hz: float  # |L| = 1 (first downward crossing)
    phase_margin_deg: float
    gain_margin: float  # 1/|L| at the first -180 deg crossing (inf if none below Nyquist)
    phase_crossover_hz: float  # nan if none

    def as_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}


def loop_margins(L: Callable[[np.ndarray], np.ndarray], w_min: float, w_max: float,
                 n: int = 40000) -> LoopMargins:
    """Crossover, phase margin and gain margin of ``L(w)`` on [w_min, w_max] [rad/s], with the
    phase unwrapped from ``w_min`` and both crossings refined with brentq."""
    w = np.logspace(math.log10(w_min), math.log10(w_max), n)
    Lw = L(w)
    mag = np.abs(Lw)
    ph = np.unwrap(np.angle(Lw))
    idx = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    if len(idx) == 0:
        raise ValueError("the open loop has no gain crossover in the frequency range")
    i = idx[0]
    wc = brentq(lambda x: abs(L(np.array([x]))[0]) - 1.0, w[i], w[i + 1], xtol=1e-12)
    pm = 180.0 + math.degrees(float(np.interp(wc, w, ph)))
    jdx = np.flatnonzero((ph[:-1] > -math.pi) & (ph[1:] <= -math.pi))
    if len(jdx) == 0:
        return LoopMargins(wc / (2 * math.pi), pm, math.inf, math.nan)
    j = jdx[0]
    wpc = brentq(lambda x: float(np.interp(x, w, ph)) + math.pi, w[j], w[j + 1], xtol=1e-12)
    gm = 1.0 / abs(L(np.array([wpc]))[0])
    return LoopMargins(wc / (2 * math.pi), pm, float(gm), wpc / (2 * math.pi))


def strategy_b_margins(pressure_pa: float, rig: RigParameters | None = None,
                       settings: ControllerSettings | None = None,
                       rate_hz: float | None = None, oil_volume_m3=None,
                       omega_n_scale: float = 1.0, filter_scale: float = 1.0) -> LoopMargins:
    """Margins of Strategy B's loop at node pressure ``pressure_pa`` (P̂ = P), c from eq. (6)
    with the sec. 4.6 node oil unless given. ``omega_n_scale``/``filter_scale`` perturb the
    relief valve's ωn and the torque filter (Table V rows) without changing the gains."""
    rig = rig or RigParameters()
    settings = settings or ControllerSettings()
    rate = settings.rate_hz if rate_hz is None else rate_hz
    c = float(node_compliance(pressure_pa, rig, oil_volume_m3))

    def L(w):
        return strategy_b_open_loop(
            w, k=rig.relief_gain_m3_s_pa, c=c, omega_n=relief_omega_n(rig) * omega_n_scale,
            zeta=rig.relief_damping, omega_b=2 * math.pi * settings.pressure_bandwidth_hz,
            kp_max=settings.pressure_kp_max, filter_hz=rig.torque_filter_hz * filter_scale,
            rate_hz=rate)

    return loop_margins(L, 1e-2, math.pi * rate * (1 - 1e-9))


def strategy_a_margins(rig: RigParameters | None = None,
                       settings: ControllerSettings | None = None,
                       rate_hz: float | None = None) -> LoopMargins:
    """Margins of Strategy A's force loop (sec. 3.2): ωc from ``settings``, the rig's valve
    and torque filter, ZOH and one period of delay at ``rate_hz``."""
    rig = rig or RigParameters()
    settings = settings or ControllerSettings()
    rate = settings.rate_hz if rate_hz is None else rate_hz

    def L(w):
        return strategy_a_open_loop(
            w, crossover_hz=settings.flow_crossover_hz, valve_hz=rig.valve_natural_freq_hz,
            valve_zeta=rig.valve_damping, filter_hz=rig.torque_filter_hz, rate_hz=rate)

    return loop_margins(L, 1e-2, math.pi * rate * (1 - 1e-9))


def strategy_b_margin_table(rig: RigParameters | None = None,
                            settings: ControllerSettings | None = None,
                            pressures_bar=(12.0, 20.0, 40.0, 75.0, 100.0, 150.0, 191.0, 305.0),
                            rates_hz=(1000.0, 500.0)) -> list[dict]:
    """The sec. 4.1 table: crossover, PM and GM of Strategy B at each pressure and rate."""
    rows = []
    for p in pressures_bar:
        row: dict = {"pressure_bar": float(p)}
        for r in rates_hz:
            m = strategy_b_margins(p * BAR, rig, settings, r)
            row[f"{int(r)}hz"] = m.as_dict()
        rows.append(row)
    return rows
