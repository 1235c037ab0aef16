"""Servo-relief valve, eq. (5): discharge-only, proportional gain k, 2nd-order dynamics.

    z̈ = ωn^2 (k (P - Pref) - z) - 2 ξ ωn ż,    q_d = clip(z, 0, Q_rv,max)          (5)

z is the discharged-flow demand [m^3/s]; the valve only discharges (Qvalve <= 0 in the paper's
sign), so z is clamped at the seat (z >= 0, ż >= 0 there). In the safe state the valve is
de-energised open and acts as a fixed orifice q = Q_rv,max sqrt(P / 10 bar) (sec. 8.7).
"""

from __future__ import annotations

import math

from numba import njit

SAFE_ORIFICE_REF_PA = 10.0e5


@njit(cache=True, error_model="numpy")
def relief_accel(z: float, zd: float, P: float, Pref: float, k: float, wn: float,
                 xi: float) -> float:
    """z̈ of eq. (5) [m^3/s^3]."""
    return wn * wn * (k * (P - Pref) - z) - 2.0 * xi * wn * zd


@njit(cache=True, error_model="numpy")
def relief_flow(z: float, q_max: float) -> float:
    """Discharged flow q_d [m^3/s]: never negative, never above Q_rv,max."""
    return min(max(z, 0.0), q_max)


@njit(cache=True, error_model="numpy")
def vented_flow(P: float, q_max: float) -> float:
    """Safe state: the de-energised valve as an orifice, q = Q_rv,max sqrt(P/10 bar)."""
    return q_max * math.sqrt(max(P, 0.0) / SAFE_ORIFICE_REF_PA)
