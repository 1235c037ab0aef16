"""Rig cylinder and the 4/3 distributor (physics.md sec. 8.2 steps 2, 3, 7; sec. 8.7).

Chamber volumes V_cap = V_dead + A_cap x_p, V_ann = V_dead + A_ann (S - x_p); hydraulic force
F_hyd = A_cap P_cap - A_ann P_ann (positive extending). A chamber open to tank through the
distributor (inactive in strategy B, both in the float centre) is algebraic:

    P_i = P_T - sign(Q_i) (Q_i / K_d)^2,   Q_i = dV_i/dt,   P_i >= P_cav

(its RC eigenvalue, up to 3.7e4 1/s, is beyond RK4 at 0.1 ms, sec. 8.5).
"""

from __future__ import annotations

from numba import njit

P_CAV_PA = -0.9e5


@njit(cache=True, error_model="numpy")
def tank_chamber_pressure(q_in: float, K_d: float) -> float:
    """Pressure [Pa gauge] of a chamber connected to tank while its volume grows by q_in."""
    r = q_in / K_d
    p = -r * r if q_in > 0.0 else r * r
    return max(p, P_CAV_PA)


@njit(cache=True, error_model="numpy")
def volumes(x_p: float, A_cap: float, A_ann: float, V_dead: float,
            S: float) -> tuple[float, float]:
    return V_dead + A_cap * x_p, V_dead + A_ann * (S - x_p)
