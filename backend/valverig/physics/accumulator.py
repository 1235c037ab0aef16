"""Gas-loaded piston accumulator: compliance of eq. (6).

    c = V_oil/Eb + |dV_acc/dP| = V_oil/Eb + V_acc/(κ p_abs)                          (6)
    V_acc = V0 (p0/p_abs)^(1/κ) for p_abs > p0;  c_gas = 0 at or below the precharge

p0 is the absolute precharge, V0 the gas volume at precharge, κ the polytropic exponent;
P is gauge (p_abs = P + P_atm). Below the precharge the piston rests on its stop.
"""

from __future__ import annotations

from numba import njit

from .units import P_ATM_PA


@njit(cache=True, error_model="numpy")
def gas_compliance(P: float, V0: float, p0_abs: float, kappa: float) -> float:
    """c_gas = |dV/dP| [m^3/Pa] of the accumulator at gauge pressure ``P`` [Pa]."""
    p_abs = P + P_ATM_PA
    if p_abs <= p0_abs or V0 <= 0.0:
        return 0.0
    v = V0 * (p0_abs / p_abs) ** (1.0 / kappa)
    return v / (kappa * p_abs)


@njit(cache=True, error_model="numpy")
def gas_volume(P: float, V0: float, p0_abs: float, kappa: float) -> float:
    """Gas volume [m^3] at gauge pressure ``P``; V0 at or below the precharge."""
    p_abs = P + P_ATM_PA
    if p_abs <= p0_abs:
        return V0
    return V0 * (p0_abs / p_abs) ** (1.0 / kappa)


def node_compliance(P: float, oil_volume_m3: float, bulk_modulus_pa: float, V0: float,
                    p0_abs: float, kappa: float) -> float:
    """Eq. (6): total node compliance with ``oil_volume_m3`` of oil [m^3/Pa]."""
    return oil_volume_m3 / bulk_modulus_pa + gas_compliance(P, V0, p0_abs, kappa)
