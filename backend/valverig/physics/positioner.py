"""Positioner under test: single-acting pneumatic scotch-yoke actuator with spring return and
its PI positioner (physics.md sec. 6).

    F_pin = (p_pn,abs - P_atm) A_pn - (F_s0 + k_s y)                          (sec. 6.2)
    ṗ_pn  = (n / V_pn) (R_air T0 (ṁ_in - ṁ_out) - p_pn,abs A_pn ẏ),  V_pn = V_d + A_pn y
    ṁ     = C ρ0 p_up φ(p_down/p_up)  (ISO 6358, T_up = T0)                   (sec. 6.3)
    u̇_v   = (u_cmd - u_v)/T_v;  u_cmd = sat±1(Kp_pos e + Ki_pos ∫e)          (sec. 6.4)

The compiled functions are the plant's; the sizing figures of sec. 6.3 (opening pressure, the
mass flow a stroke needs and the valve passes, venting a reversal) follow at the end, in
plain Python on the same laws.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from numba import njit
from scipy.integrate import quad

from .friction import STRIBECK_SPEED_M_S, STRIBECK_SPEED_RAD_S, yoke_friction
from .kinematics import yoke
from .parameters import PositionerParameters
from .units import BAR, LITRE, P_ATM_PA

R_AIR = 287.05  # J/(kg K)
RHO0 = 1.185  # kg/m^3, ISO 6358 reference density


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
def mass_flow(p_up: float, p_down: float, C: float, b: float) -> float:
    """Signed mass flow [kg/s] from p_up to p_down (absolute pressures) through conductance C
    [m^3/(s Pa)]; negative when the flow reverses."""
    if p_up >= p_down:
        return C * RHO0 * p_up * iso6358_phi(p_down / p_up, b)
    return -C * RHO0 * p_down * iso6358_phi(p_up / p_down, b)


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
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


# ---------------------------------------------------------------------------------------------
# sizing of the positioner valve (sec. 6.3): quasi-static, pure Python on the functions above
#
#   opening at θ against M at ω:  F_pin dy/dθ = M + T_k,yoke(ω, F_pin),  p A_pn = F_pin + F_spr
#   mass flow the stroke needs:   ṗ = 0 in sec. 6.3  ->  ṁ = p_abs A_pn ẏ/(R_air T0), ẏ = ω dy/dθ
#   a reversal M1 -> M2 (both resisting, one run each way) at rest:
#                                 Δp = (M1 + M2)/(A_pn dy/dθ),  Δm = V_pn Δp/(n R_air T0)
#   full vent (u_v = -1, ẏ = 0):  ṗ = -(n R_air T0/V_pn) ṁ(p -> P_atm; C_max)


@dataclass(frozen=True)
class ReversalVent:
    """Venting the air chamber through an open-end reversal (sec. 6.3)."""

    pressure_drop_pa: float  # Δp between the two frictionless balances
    chamber_volume_m3: float  # V_pn at θ
    vented_mass_kg: float  # Δm = V Δp/(n R_air T0)
    start_pressure_pa: float  # gauge, where the vent starts
    mean_flow_kg_s: float  # ṁ at the mean of start and end pressure, full vent
    vent_time_s: float  # ∫ dp/ṗ at full vent (exact for the chamber law)

    @property
    def mean_flow_vent_time_s(self) -> float:
        """Δm / ṁ(p̄): the first-order estimate of the vent time (ṁ ∝ p while choked)."""
        return self.vented_mass_kg / self.mean_flow_kg_s

    def as_dict(self) -> dict:
        d = {k: float(v) for k, v in asdict(self).items()}
        d["mean_flow_vent_time_s"] = self.mean_flow_vent_time_s
        return d


def _yoke(theta: float, pp: PositionerParameters, run_deg: float) -> tuple[float, float, float]:
    """(y, dy/dθ, V_pn) at actuator angle θ [rad] (sec. 6.1, 6.3)."""
    y, dy = yoke(theta, pp.yoke_arm_m, -0.5 * math.radians(run_deg))
    return y, dy, pp.dead_volume_l * LITRE + _piston_area(pp) * y


def _piston_area(pp: PositionerParameters) -> float:
    return math.pi / 4.0 * pp.piston_bore_m**2


def opening_air_pressure_pa(theta: float, torque_nm: float, pp: PositionerParameters,
                            run_deg: float, omega_rad_s: float) -> float:
    """Gauge air pressure [Pa] that opens the actuator at θ [rad] and ``omega_rad_s`` against a
    resisting torque ``torque_nm`` [N·m], its own yoke friction (joints and seals at ω, the
    plant's law of sec. 8.3) included. The friction is linear in |F_pin|, so the balance
    F_pin dy/dθ = M + T_k(F_pin) is solved exactly."""
    y, dy, _ = _yoke(theta, pp, run_deg)

    def t_k(F_pin: float) -> float:
        return yoke_friction(omega_rad_s, F_pin, theta, pp.yoke_arm_m, pp.joint_friction_static,
                             pp.joint_friction_kinetic, pp.joint_radius_m, pp.roller_radius_m,
                             pp.seal_friction_kinetic_n, pp.seal_friction_static_n,
                             STRIBECK_SPEED_RAD_S, STRIBECK_SPEED_M_S)[1]

    t0 = t_k(0.0)
    F_pin = (torque_nm + t0) / (dy - (t_k(1.0) - t0))
    return (F_pin + pp.spring_preload_n + pp.spring_rate_n_m * y) / _piston_area(pp)


def stroke_mass_flow_kg_s(theta: float, p_gauge_pa: float, pp: PositionerParameters,
                          run_deg: float, omega_rad_s: float) -> float:
    """Air mass flow [kg/s] that keeps the chamber at ``p_gauge_pa`` while the piston moves at
    ẏ = ω dy/dθ (sec. 6.3 with ṗ = 0): ṁ = p_abs A_pn ẏ/(R_air T0)."""
    _, dy, _ = _yoke(theta, pp, run_deg)
    return ((p_gauge_pa + P_ATM_PA) * _piston_area(pp) * dy * omega_rad_s
            / (R_AIR * pp.supply_temperature_k))


def fill_mass_flow_kg_s(p_gauge_pa: float, pp: PositionerParameters,
                        conductance_m3_s_pa: float | None = None) -> float:
    """Mass flow [kg/s] of the fully open valve (u_v = 1) from supply into the chamber at
    ``p_gauge_pa`` (ISO 6358, sec. 6.3); C defaults to the positioner's C_max."""
    C = pp.valve_conductance_m3_s_pa if conductance_m3_s_pa is None else conductance_m3_s_pa
    return mass_flow(pp.supply_pressure_bar * BAR + P_ATM_PA, p_gauge_pa + P_ATM_PA, C,
                     pp.critical_pressure_ratio)


def reversal_vent(theta: float, torque_before_nm: float, torque_after_nm: float,
                  start_pressure_pa: float, pp: PositionerParameters, run_deg: float,
                  conductance_m3_s_pa: float | None = None) -> ReversalVent:
    """The open-end reversal seen by the actuator: the rig's resisting torque goes from
    ``torque_before_nm`` (opening) to ``torque_after_nm`` (closing), so the air must fall by
    Δp = (M1 + M2)/(A_pn dy/dθ) from ``start_pressure_pa`` (gauge); vented at full opening
    (u_v = -1) through C (default C_max), the piston at rest."""
    C = pp.valve_conductance_m3_s_pa if conductance_m3_s_pa is None else conductance_m3_s_pa
    _, dy, V = _yoke(theta, pp, run_deg)
    dp = (torque_before_nm + torque_after_nm) / (_piston_area(pp) * dy)
    rt = R_AIR * pp.supply_temperature_k
    n = pp.polytropic_n
    b = pp.critical_pressure_ratio
    p1 = start_pressure_pa + P_ATM_PA
    p2 = p1 - dp
    if not p2 > P_ATM_PA:
        raise ValueError("the reversal would vent the chamber below atmospheric pressure")

    def dt_dp(p: float) -> float:  # 1/|ṗ| at full vent
        return V / (n * rt * mass_flow(p, P_ATM_PA, C, b))

    t = float(quad(dt_dp, p2, p1)[0])
    return ReversalVent(pressure_drop_pa=dp, chamber_volume_m3=V,
                        vented_mass_kg=V * dp / (n * rt), start_pressure_pa=start_pressure_pa,
                        mean_flow_kg_s=mass_flow(0.5 * (p1 + p2), P_ATM_PA, C, b),
                        vent_time_s=t)
