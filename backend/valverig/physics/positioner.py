"""Positioner under test: single-acting pneumatic scotch-yoke actuator with spring return and
its PI positioner (physics.md sec. 6).

    F_pin = (p_pn,abs - P_atm) A_pn - (F_s0 + k_s y)                          (sec. 6.2)
    ṗ_pn  = (n / V_pn) (R_air T0 (ṁ_in - ṁ_out) - p_pn,abs A_pn ẏ),  V_pn = V_d + A_pn y
    ṁ     = C ρ0 p_up φ(p_down/p_up)  (ISO 6358, T_up = T0)                   (sec. 6.3)
    u̇_v   = (u_cmd - u_v)/T_v;  u_cmd = sat±1(Kp_pos e + Ki_pos ∫e)          (sec. 6.4)
"""

from __future__ import annotations

import math

from numba import njit

R_AIR = 287.05  # J/(kg K)
RHO0 = 1.185  # kg/m^3, ISO 6358 reference density


@njit(cache=True)
def iso6358_phi(r: float, b: float) -> float:
    """Flow function φ(r) of ISO 6358; linear in (1 - r) above r = 0.999 to avoid the
    infinite slope at r = 1."""
    if r <= b:
        return 1.0
    if r >= 1.0:
        return 0.0
    if r > 0.999:
        q = (0.999 - b) / (1.0 - b)
        phi999 = math.sqrt(1.0 - q * q)
        return phi999 * (1.0 - r) / 0.001
    q = (r - b) / (1.0 - b)
    return math.sqrt(1.0 - q * q)


@njit(cache=True)
def mass_flow(p_up: float, p_down: float, C: float, b: float) -> float:
    """Signed mass flow [kg/s] from p_up to p_down (absolute pressures) through conductance C
    [m^3/(s Pa)]; negative when the flow reverses."""
    if p_up >= p_down:
        return C * RHO0 * p_up * iso6358_phi(p_down / p_up, b)
    return -C * RHO0 * p_down * iso6358_phi(p_up / p_down, b)


@njit(cache=True)
def chamber_rate(
    p_abs: float, u_v: float, y: float, ydot: float, A_pn: float, V_d: float, n: float,
    T0: float, p_sup_abs: float, p_atm: float, C_max: float, b: float,
) -> float:
    """dp/dt of the air chamber [Pa/s]: fill from supply for u_v > 0, vent for u_v < 0."""
    if u_v > 0.0:
        mdot = mass_flow(p_sup_abs, p_abs, u_v * C_max, b)
    elif u_v < 0.0:
        mdot = -mass_flow(p_abs, p_atm, -u_v * C_max, b)
    else:
        mdot = 0.0
    V = V_d + A_pn * y
    return n / V * (R_AIR * T0 * mdot - p_abs * A_pn * ydot)


@njit(cache=True)
def pi_step(
    e: float, integ: float, kp: float, ki: float, dt: float, dead_band: float
) -> tuple[float, float]:
    """One positioner PI period with clamping anti-windup; returns (u_cmd in ±1, integrator)."""
    if abs(e) < dead_band:
        e = 0.0
    elif e > 0.0:
        e -= dead_band
    else:
        e += dead_band
    trial = integ + ki * e * dt
    u = kp * e + trial
    if u > 1.0:
        if e > 0.0:
            trial = integ
        u = min(kp * e + trial, 1.0)
    elif u < -1.0:
        if e < 0.0:
            trial = integ
        u = max(kp * e + trial, -1.0)
    return max(-1.0, min(1.0, u)), trial
