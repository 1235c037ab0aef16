"""Strategy A's 4/3 proportional valve with a 2:1 spool (physics.md sec. 3, 8.2 step 6).

    f(Δp) = Δp / sqrt(|Δp| + Δp_tr)                        regularised sqrt law
    y >= 0: Q_cap =  2K_v y f(P_s - P_cap),  Q_ann = -K_v y f(P_ann - P_T)
    y <  0: Q_cap =  2K_v y f(P_cap - P_T),  Q_ann = -K_v y f(P_s - P_ann)
    ÿ = ωv^2 (i - y) - 2 εv ωv ẏ,   |y| <= 1

plus a null leakage C_L per edge; K_v = Q_N / sqrt(Δp_N) for the annulus edges.
"""

from __future__ import annotations

import math

from numba import njit

DP_TR_PA = 1.0e5


@njit(cache=True, error_model="numpy")
def sqrt_law(dp: float) -> float:
    return dp / math.sqrt(abs(dp) + DP_TR_PA)


@njit(cache=True, error_model="numpy")
def edge_flows(y: float, P_s: float, P_cap: float, P_ann: float, K_v: float,
               C_L: float) -> tuple[float, float, float]:
    """(Q_cap, Q_ann, Q_P): flows into the cap and annulus chambers and drawn from supply."""
    P_T = 0.0
    if y >= 0.0:
        q_cap = 2.0 * K_v * y * sqrt_law(P_s - P_cap)
        q_ann = -K_v * y * sqrt_law(P_ann - P_T)
        q_p = q_cap
    else:
        q_cap = 2.0 * K_v * y * sqrt_law(P_cap - P_T)
        q_ann = -K_v * y * sqrt_law(P_s - P_ann)
        q_p = q_ann
    leak_cap = C_L * (P_s - P_cap) - C_L * (P_cap - P_T)
    leak_ann = C_L * (P_s - P_ann) - C_L * (P_ann - P_T)
    return q_cap + leak_cap, q_ann + leak_ann, q_p + C_L * (2.0 * P_s - P_cap - P_ann)


@njit(cache=True, error_model="numpy")
def spool_accel(y: float, yd: float, i_cmd: float, wv: float, ev: float) -> float:
    return wv * wv * (i_cmd - y) - 2.0 * ev * wv * yd
