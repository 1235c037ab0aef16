"""Joint friction (physics.md sec. 8.3): Stribeck kinetic law and the stick/slip switch.

Each element has a normal load N and radius r; static capacity T_s = μs N r and kinetic value
T_k(v) = [μk + (μs - μk) exp(-(v/v_St)^2)] N r. Elements acting on one shaft DOF are summed
into T_s and T_k; the switch model (not a tanh) decides stick or slip once per substep.
"""

from __future__ import annotations

import math

from numba import njit

G = 9.81


# The Stribeck term is skipped where it cannot change the result by a single bit, which saves
# most of the exp calls of a sliding plant step:
# - exp(-x) is exactly 0.0 in IEEE double for x > 745.2 (below the smallest subnormal);
# - μk + (μs - μk) e^{-r²} rounds to μk when (μs - μk) e^{-r²} < 2^-54 μk, which holds for
#   r² > 53 whenever μs - μk <= 2^20 μk (e^{-53} 2^20 = 9.9e-18 < 2^-54 = 5.6e-17), i.e. for
#   v > 7.3 v_St.
STRIBECK_ZERO = 746.0
STRIBECK_NEGLIGIBLE = 53.0
STRIBECK_RATIO_MAX = 1048576.0


@njit(cache=True, error_model="numpy")
def stribeck(mu_s: float, mu_k: float, v: float, v_st: float) -> float:
    """Kinetic friction coefficient at relative speed ``v`` with Stribeck speed ``v_st``."""
    r = v / v_st
    r2 = r * r
    if r2 > STRIBECK_ZERO or (r2 > STRIBECK_NEGLIGIBLE
                              and mu_s - mu_k <= STRIBECK_RATIO_MAX * mu_k):
        return mu_k + (mu_s - mu_k) * 0.0
    return mu_k + (mu_s - mu_k) * math.exp(-r2)


@njit(cache=True, error_model="numpy")
def rig_friction(
    w: float, F: float, tau: float, psi_p: float, mu_s: float, mu_k: float, r_j: float,
    m_p: float, seal_k: float, seal_s: float, seal_visc: float, w_st: float, v_st: float,
) -> tuple[float, float]:
    """(T_s, T_k(ω)) on the rig shaft [N·m]: shaft bearing + crank pin + trunnion, revolute
    with w(α) = 1 + |ψ' - 1| + |ψ'|; rod guide (prismatic, m_p g); seals reflected by τ."""
    wa = 1.0 + abs(psi_p - 1.0) + abs(psi_p)
    n_rev = r_j * abs(F) * wa
    n_pri = m_p * G * abs(tau)
    v = tau * w
    T_s = mu_s * (n_rev + n_pri) + abs(tau) * seal_s
    T_k = (stribeck(mu_s, mu_k, w, w_st) * n_rev + stribeck(mu_s, mu_k, v, v_st) * n_pri
           + abs(tau) * (stribeck(seal_s, seal_k, v, v_st) + seal_visc * abs(v)))
    return T_s, T_k


@njit(cache=True)
def yoke_friction(
    w: float, F_pin: float, theta: float, a: float, mu_s: float, mu_k: float, r_j: float,
    r_roll: float, seal_k: float, seal_s: float, w_st: float, v_st: float,
) -> tuple[float, float]:
    """(T_s, T_k(ω)) on the actuator shaft [N·m]: yoke pin roller in the slot and crosshead
    guide rollers (each μ (r_j/r_roll) |F_pin| a |tan θ|/cos^2 θ), yoke shaft bearing
    (μ r_j |F_pin|/cos θ), pneumatic piston seals reflected by dy/dθ."""
    return yoke_friction_ct(w, F_pin, math.cos(theta), math.tan(theta), a, mu_s, mu_k, r_j,
                            r_roll, seal_k, seal_s, w_st, v_st)


@njit(cache=True, error_model="numpy")
def yoke_friction_ct(
    w: float, F_pin: float, c: float, tan_th: float, a: float, mu_s: float, mu_k: float,
    r_j: float, r_roll: float, seal_k: float, seal_s: float, w_st: float, v_st: float,
) -> tuple[float, float]:
    """:func:`yoke_friction` from cos θ and tan θ, which the plant has already computed."""
    dydth = a / (c * c)
    n_joint = (2.0 * (r_j / r_roll) * abs(F_pin) * a * abs(tan_th) / (c * c)
               + r_j * abs(F_pin) / c)
    v = dydth * w
    T_s = mu_s * n_joint + dydth * seal_s
    T_k = stribeck(mu_s, mu_k, w, w_st) * n_joint + dydth * stribeck(seal_s, seal_k, v, v_st)
    return T_s, T_k


@njit(cache=True)
def slip_torque(w: float, T_k: float, smooth: bool, w_r: float) -> float:
    """Friction torque while slipping: T_k sign(ω); the validation variant (sec. 8.5) uses the
    smooth T_k tanh(ω/ω_r) so that an implicit integrator can follow it."""
    if smooth:
        return T_k * math.tanh(w / w_r)
    if w > 0.0:
        return T_k
    if w < 0.0:
        return -T_k
    return 0.0


STRIBECK_SPEED_M_S = 1e-3
"""v_St of the prismatic elements and seals [m/s] (physics.md sec. 9)."""
STRIBECK_SPEED_RAD_S = 5e-3
"""v_St of the revolute joints, rotational [rad/s] (physics.md sec. 9)."""
