"""Flow budget of the Strategy-B node (physics.md sec. 4.7), pre-charge and depressurising.

The servo-relief valve only discharges (eq. (5): Qvalve <= 0), so only the pump and the rod
compressing the active chamber can raise P_n. Tracking Pstat = Mref/(τ A) (eq. (4)) along a
run at the ramp speed ω needs, with the node compliance c(P) of eq. (6),

    c(P) · dPstat/dt  <=  m (Qpump + A τ(α) ω),        m = 0.7 (30 % margin keeps q_d > 0)

Symbols: c [m^3/Pa]; Pstat [Pa]; Qpump [m^3/s]; A the active area [m^2] (annulus opening,
cap closing); τ [m] (eq. (1)); ω [rad/s]. The reported ratio is the left side over
(Qpump + A τ ω), i.e. the fraction of the available inflow the pressure rise needs.

Above the precharge the gas curve is fixed by the design point: V(p) V0^-1 p0^-1/κ is
invariant, so rescaling V0 at fixed p0 sets c(P_design) = k/(k/c)_design and the need
scales with k (:func:`max_relief_gain`).

Pre-charge (sec. 8.6): the pump fills the node from 0 bar g to P*; depressurise (sec. 8.7):
pump unloaded, the de-energised relief valve as an orifice q = Q_rv,max sqrt(P/10 bar).
Closed-end reversal (sec. 8.2 step 7): the new chamber joins the node, then the pump charges
it to the new run's Pstat. Heat (sec. 4.7): all inflow leaves through the relief valve at P_n.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.integrate import quad
from scipy.interpolate import PchipInterpolator
from scipy.optimize import brentq

from .kinematics import opening_to_alpha_rad, tau_m
from .linear import (
    DESIGN_PRESSURE_PA,
    active_area_m2,
    chamber_volumes_m3,
    gas_compliance_array,
    node_compliance,
    node_oil_volume_m3,
    node_scaling,
    profile_scale,
    relief_omega_n,
    routh_limit_k_over_c,
)
from .parameters import ControllerSettings, RigParameters
from .profiles import TorqueProfile, builtin_profile
from .units import BAR, L_MIN, LITRE, P_ATM_PA

NOMINAL_RAMP_RAD_S = 0.143
"""Table I nominal max angular speed [rad/s]; 0.157 is the max option."""
FLOW_MARGIN = 0.7
"""m: the pressure rise may use at most 70 % of the inflow (sec. 4.7)."""
ORIFICE_REFERENCE_PA = 10.0 * BAR
"""The vented relief valve passes Q_rv,max at 10 bar (sec. 8.7)."""


@dataclass(frozen=True)
class RunBudget:
    """Flow budget of one run; the ``worst_*`` fields are at the angle of the largest ratio."""

    run: str  # "opening" or "closing"
    chamber: str  # "annulus" or "cap"
    worst_ratio: float  # max of c dPstat/dt / (Qpump + A τ ω)
    worst_u: float  # travel fraction (α - α_c)/(α_o - α_c)
    worst_pressure_bar: float
    worst_rate_bar_s: float  # dPstat/dt there
    worst_need_l_min: float  # c dPstat/dt
    worst_supply_l_min: float  # Qpump + A τ ω
    pressure_min_bar: float
    pressure_max_bar: float
    k_over_c_min: float  # [1/s]
    k_over_c_max: float
    routh_fraction_max: float  # max (k/c)/(2ξωn)

    def as_dict(self) -> dict:
        return {k: (v if isinstance(v, str) else float(v)) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class FlowBudget:
    """Both runs at one ramp speed; ``ok`` when both worst ratios stay within the margin."""

    omega_ramp_rad_s: float
    margin: float
    opening: RunBudget
    closing: RunBudget

    @property
    def worst_ratio(self) -> float:
        return max(self.opening.worst_ratio, self.closing.worst_ratio)

    @property
    def ok(self) -> bool:
        return self.worst_ratio <= self.margin

    def as_dict(self) -> dict:
        return {"omega_ramp_rad_s": float(self.omega_ramp_rad_s), "margin": float(self.margin),
                "worst_ratio": float(self.worst_ratio), "ok": bool(self.ok),
                "opening": self.opening.as_dict(), "closing": self.closing.as_dict()}


def static_pressure_and_slope(profile: TorqueProfile, rig: RigParameters, direction: int,
                              n: int = 9001) -> dict[str, np.ndarray]:
    """Pstat = Mref/(τ A) (eq. (4)) and dPstat/dα along one run on ``n`` opening angles.

    Mref is a PCHIP through the profile's samples, so dMref/dα is continuous (the stored
    curve is piecewise linear); A is the active area of ``direction``.
    """
    curve = profile.opening if direction > 0 else profile.closing
    run = profile.run_deg
    spline = PchipInterpolator(curve.angle_deg, curve.torque_nm)
    phi = np.linspace(0.0, run, n)
    alpha = opening_to_alpha_rad(phi, run)
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    tau = tau_m(alpha, R, xp, yc)
    # dτ/dα by a central difference of eq. (1b) (smooth; h = 1e-6 rad)
    h = 1e-6
    dtau = (tau_m(alpha + h, R, xp, yc) - tau_m(alpha - h, R, xp, yc)) / (2 * h)
    A = active_area_m2(direction, rig)
    M = spline(phi)
    dM = spline(phi, 1) * 180.0 / math.pi  # per rad
    P = M / (tau * A)
    dP = (dM * tau - M * dtau) / (tau**2 * A)
    return {"opening_deg": phi, "alpha_rad": alpha, "tau_m": tau, "torque_nm": M,
            "pressure_pa": P, "dpressure_dalpha_pa_rad": dP}


def run_budget(profile: TorqueProfile, rig: RigParameters, direction: int,
               omega_ramp_rad_s: float = NOMINAL_RAMP_RAD_S, *, n: int = 9001,
               pump_flow_m3_s: float | None = None, relief_gain_m3_s_pa: float | None = None,
               accumulator_volume_m3: float | None = None) -> RunBudget:
    """The sec. 4.7 check along one run: c(P) from eq. (6) with the active chamber at α plus
    V_node as oil; dPstat/dt = dir · ω dPstat/dα (opening: α rises; closing: α falls)."""
    st = static_pressure_and_slope(profile, rig, direction, n)
    s_m = profile_scale(profile, rig)
    k = node_scaling(rig, s_m)[0] if relief_gain_m3_s_pa is None else relief_gain_m3_s_pa
    Q = rig.pump_flow_l_min * L_MIN if pump_flow_m3_s is None else pump_flow_m3_s
    A = active_area_m2(direction, rig)
    oil = node_oil_volume_m3(rig, st["alpha_rad"], direction)
    c = node_compliance(st["pressure_pa"], rig, oil, s_m, accumulator_volume_m3)
    rate = direction * omega_ramp_rad_s * st["dpressure_dalpha_pa_rad"]
    need = c * rate
    supply = Q + A * st["tau_m"] * omega_ramp_rad_s
    ratio = need / supply
    i = int(np.argmax(ratio))
    kc = k / c
    P = st["pressure_pa"]
    return RunBudget(
        run="opening" if direction > 0 else "closing",
        chamber="annulus" if direction > 0 else "cap",
        worst_ratio=float(ratio[i]),
        worst_u=float(st["opening_deg"][i] / profile.run_deg),
        worst_pressure_bar=float(P[i] / BAR),
        worst_rate_bar_s=float(rate[i] / BAR),
        worst_need_l_min=float(need[i] / L_MIN),
        worst_supply_l_min=float(supply[i] / L_MIN),
        pressure_min_bar=float(P.min() / BAR),
        pressure_max_bar=float(P.max() / BAR),
        k_over_c_min=float(kc.min()),
        k_over_c_max=float(kc.max()),
        routh_fraction_max=float(kc.max() / routh_limit_k_over_c(relief_omega_n(rig),
                                                                   rig.relief_damping)),
    )


def flow_budget(rig: RigParameters | None = None, profile: TorqueProfile | None = None,
                omega_ramp_rad_s: float = NOMINAL_RAMP_RAD_S, margin: float = FLOW_MARGIN, *,
                n: int = 9001, pump_flow_m3_s: float | None = None,
                relief_gain_m3_s_pa: float | None = None,
                accumulator_volume_m3: float | None = None) -> FlowBudget:
    """Flow budget of sec. 4.7 (c) for both runs of ``profile`` at ``omega_ramp_rad_s``.

    Defaults: the sec. 9 rig, the paper-nominal profile, 0.143 rad/s, margin 0.7. The keyword
    overrides replace Qpump [m^3/s], k [m^3/(s Pa)] or the accumulator's V0 [m^3].
    """
    rig = rig or RigParameters()
    profile = profile or builtin_profile("paper-nominal")
    if not (omega_ramp_rad_s > 0 and math.isfinite(omega_ramp_rad_s)):
        raise ValueError(f"omega_ramp_rad_s must be positive, got {omega_ramp_rad_s!r}")
    kw = {"n": n, "pump_flow_m3_s": pump_flow_m3_s, "relief_gain_m3_s_pa": relief_gain_m3_s_pa,
          "accumulator_volume_m3": accumulator_volume_m3}
    return FlowBudget(omega_ramp_rad_s, margin,
                      run_budget(profile, rig, +1, omega_ramp_rad_s, **kw),
                      run_budget(profile, rig, -1, omega_ramp_rad_s, **kw))


def design_accumulator_volume(k: float, rig: RigParameters, *,
                              p_design_pa: float = DESIGN_PRESSURE_PA,
                              k_over_c_design: float | None = None,
                              oil_volume_m3: float | None = None) -> float:
    """Gas volume V0 [m^3] (precharge kept) that gives c(P_design) = k/(k/c)_design.

    ``k_over_c_design`` defaults to the rig's own k/c at P_design (23.71 1/s for the sec. 9
    defaults, the Fig. 10 fit); the oil defaults to the sec. 4.6 node (0.65 L).
    """
    oil = float(node_oil_volume_m3(rig)) if oil_volume_m3 is None else oil_volume_m3
    V0 = rig.accumulator_volume_l * LITRE
    p0 = rig.accumulator_precharge_bar_abs * BAR
    c_gas = float(gas_compliance_array(p_design_pa, V0, p0, rig.accumulator_kappa))
    if c_gas <= 0:
        raise ValueError("the design pressure is below the accumulator's precharge")
    if k_over_c_design is None:
        k_over_c_design = rig.relief_gain_m3_s_pa / (oil / rig.bulk_modulus_pa + c_gas)
    target = k / k_over_c_design - oil / rig.bulk_modulus_pa
    if target <= 0:
        raise ValueError(f"k = {k:g} is too small: the oil alone exceeds k/(k/c)")
    return V0 * target / c_gas


def max_relief_gain(rig: RigParameters | None = None, profile: TorqueProfile | None = None,
                    omega_ramp_rad_s: float = NOMINAL_RAMP_RAD_S, margin: float = FLOW_MARGIN,
                    *, pump_flow_m3_s: float | None = None,
                    p_design_pa: float = DESIGN_PRESSURE_PA,
                    k_over_c_design: float | None = None, n: int = 4001) -> float:
    """Largest relief gain k [m^3/(s Pa)] whose flow budget keeps the worst ratio <= margin
    when the accumulator is resized so that c(P_design) = k/(k/c)_design (sec. 4.7: 3.07e-10
    at 12 L/min). Solved with brentq."""
    rig = rig or RigParameters()
    profile = profile or builtin_profile("paper-nominal")
    oil = float(node_oil_volume_m3(rig))
    if k_over_c_design is None:
        c_d = float(node_compliance(p_design_pa, rig, oil))
        k_over_c_design = rig.relief_gain_m3_s_pa / c_d

    def excess(k: float) -> float:
        V0 = design_accumulator_volume(k, rig, p_design_pa=p_design_pa,
                                       k_over_c_design=k_over_c_design, oil_volume_m3=oil)
        fb = flow_budget(rig, profile, omega_ramp_rad_s, margin, n=n,
                         pump_flow_m3_s=pump_flow_m3_s, relief_gain_m3_s_pa=k,
                         accumulator_volume_m3=V0)
        return fb.worst_ratio - margin

    k_lo = 1.0001 * k_over_c_design * oil / rig.bulk_modulus_pa
    k_hi = max(10.0 * rig.relief_gain_m3_s_pa, 2 * k_lo)
    while excess(k_hi) < 0:
        k_hi *= 4.0
        if k_hi > 1.0:
            raise ValueError("no finite relief gain reaches the flow margin")
    if excess(k_lo) > 0:
        raise ValueError("even the oil-only node exceeds the flow margin")
    return float(brentq(excess, k_lo, k_hi, xtol=1e-16, rtol=1e-10))


@dataclass(frozen=True)
class Precharge:
    """Filling the node from 0 bar g to the target before a sequence (sec. 8.6)."""

    target_bar: float
    volume_l: float
    time_s: float  # volume / Qpump (the relief valve stays shut below P* - Qpump/k)

    def as_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}


def node_volume_to_pressure(P_from_pa: float, P_to_pa: float, rig: RigParameters,
                            oil_volume_m3: float, s_m: float = 1.0) -> float:
    """∫ c(P) dP [m^3]: the oil volume that raises the node from ``P_from_pa`` to ``P_to_pa``
    (gauge): oil compression plus the gas law V0 (p0/p_abs)^(1/κ) above the precharge."""
    _, p0 = node_scaling(rig, s_m)
    V0 = rig.accumulator_volume_l * LITRE
    kappa = rig.accumulator_kappa

    def gas(P: float) -> float:
        p_abs = P + P_ATM_PA
        return V0 if p_abs <= p0 else V0 * (p0 / p_abs) ** (1.0 / kappa)

    return oil_volume_m3 * (P_to_pa - P_from_pa) / rig.bulk_modulus_pa + gas(P_from_pa) \
        - gas(P_to_pa)


def precharge(rig: RigParameters | None = None, target_pa: float | None = None,
              profile: TorqueProfile | None = None, s_m: float | None = None) -> Precharge:
    """Pre-charge volume and time (sec. 8.6): annulus active at the closed end, from 0 bar g
    to ``target_pa`` (default: Pstat at the start of the opening run, 152.5 bar nominal) at
    the fixed pump flow. 1.30 L, 6.5 s for the defaults."""
    rig = rig or RigParameters()
    profile = profile or builtin_profile("paper-nominal")
    if s_m is None:
        s_m = profile_scale(profile, rig)
    alpha_c = -0.5 * profile.run_deg * math.pi / 180.0
    if target_pa is None:
        tau_c = float(tau_m(alpha_c, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m))
        target_pa = float(profile.torque_nm(0.0, +1)) / (tau_c * rig.annulus_area_m2)
    oil = float(node_oil_volume_m3(rig, alpha_c, +1))
    vol = node_volume_to_pressure(0.0, target_pa, rig, oil, s_m)
    return Precharge(target_pa / BAR, vol / LITRE, vol / (rig.pump_flow_l_min * L_MIN))


def depressurise_time(rig: RigParameters | None = None, from_pa: float = 152.5 * BAR,
                      to_pa: float = 1.0 * BAR, *, alpha_rad: float | None = None,
                      direction: int = 1, run_deg: float = 90.0, s_m: float = 1.0) -> float:
    """Time [s] to vent the node from ``from_pa`` to ``to_pa`` (gauge) with the pump unloaded
    and the de-energised relief valve as a fixed orifice (sec. 8.7):

        c(P) dP/dt = -q(P),   q = Q_rv,max sqrt(P/10 bar),   t = ∫ c(P)/q(P) dP

    The oil is the active chamber at ``alpha_rad`` (default the closed end) plus V_node.
    152.5 → 1 bar in 1.33 s for the defaults.
    """
    rig = rig or RigParameters()
    if not (from_pa > to_pa > 0):
        raise ValueError("need from_pa > to_pa > 0 (gauge)")
    if alpha_rad is None:
        alpha_rad = -0.5 * run_deg * math.pi / 180.0
    oil = float(node_oil_volume_m3(rig, alpha_rad, direction))
    q_max = rig.relief_max_flow_l_min * L_MIN
    _, p0 = node_scaling(rig, s_m)

    def integrand(P: float) -> float:
        return float(node_compliance(P, rig, oil, s_m)) / (q_max * math.sqrt(P /
                                                                             ORIFICE_REFERENCE_PA))

    knee = p0 - P_ATM_PA  # gauge pressure where the gas bottoms out
    pts = sorted({to_pa, from_pa, *([knee] if to_pa < knee < from_pa else [])})
    return float(sum(quad(integrand, a, b, limit=200)[0] for a, b in itertools.pairwise(pts)))


@dataclass(frozen=True)
class ClosedEndReversal:
    """The reversal at the closed end between a closing and an opening run (sec. 8.2 step 7):
    the new run's Pstat is higher, so there is no R1; switch after R0, join, charge."""

    switch_pressure_bar: float  # P_n at the end of the closing run (cap)
    joined_pressure_bar: float  # P_n once the annulus (at tank pressure) has joined the node
    joined_torque_nm: float  # signed rig torque on the annulus at that pressure
    target_pressure_bar: float  # Pstat of the opening run at α_c
    charge_volume_l: float  # ∫ c dP from the joined to the target pressure
    charge_time_s: float  # charge volume / Qpump (relief shut below P* - Qpump/k)
    hold_time_s: float  # R0 + distributor transit + charge: the shortest closed-end hold

    def as_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}


def closed_end_reversal(rig: RigParameters | None = None, profile: TorqueProfile | None = None,
                        settings: ControllerSettings | None = None) -> ClosedEndReversal:
    """The closed-end reversal of sec. 8.2 step 7 for ``profile`` (default paper-nominal):

        P_end  = ETC/(τ(α_c) A_cap),   P_new = BTO/(τ(α_c) A_ann)          (eq. (4))
        join:  P_j = c_node P_end/(c_node + V_ann/Eb)   (annulus from tank, c_node = V_node/Eb
               + c_gas(P_end), the plant's distributor law)
        t_hold = R0 + transit + ∫_{P_j}^{P_new} c dP / Qpump   (oil: annulus at α_c + V_node)

    The pump's flow into the isolated node during the transit is left out, so the hold is an
    upper estimate by at most the transit. 74.7 → 73.6 → 152.5 bar, 0.74 s, 1.09 s nominal.
    """
    rig = rig or RigParameters()
    profile = profile or builtin_profile("paper-nominal")
    settings = settings or ControllerSettings()
    s_m = profile_scale(profile, rig)
    alpha_c = -0.5 * math.radians(profile.run_deg)
    tau_c = float(tau_m(alpha_c, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m))
    p_end = float(profile.torque_nm(0.0, -1)) / (tau_c * rig.cap_area_m2)
    p_new = float(profile.torque_nm(0.0, +1)) / (tau_c * rig.annulus_area_m2)
    if not p_new > p_end:
        raise ValueError("the opening run starts below the closing run's end pressure: the "
                         "reversal lowers P_n (R1) instead of charging")
    v_ann = float(chamber_volumes_m3(alpha_c, rig)[1])
    c_node = float(node_compliance(p_end, rig, rig.node_volume_l * LITRE, s_m))
    p_join = c_node * p_end / (c_node + v_ann / rig.bulk_modulus_pa)
    oil = float(node_oil_volume_m3(rig, alpha_c, +1))
    vol = node_volume_to_pressure(p_join, p_new, rig, oil, s_m)
    t_charge = vol / (rig.pump_flow_l_min * L_MIN)
    return ClosedEndReversal(
        switch_pressure_bar=p_end / BAR,
        joined_pressure_bar=p_join / BAR,
        joined_torque_nm=-tau_c * rig.annulus_area_m2 * p_join,
        target_pressure_bar=p_new / BAR,
        charge_volume_l=vol / LITRE,
        charge_time_s=t_charge,
        hold_time_s=settings.reversal_hold_s + rig.distributor_transit_s + t_charge,
    )


def relief_heat_w(pressure_pa: float | np.ndarray, rig: RigParameters,
                  rod_flow_m3_s: float | np.ndarray = 0.0) -> np.ndarray:
    """Heat [W] of the relief valve when the pump's flow and ``rod_flow_m3_s`` [m^3/s] (the
    active chamber's displacement) all leave through it at ``pressure_pa`` [Pa] (sec. 4.7)."""
    return np.asarray(pressure_pa, dtype=float) * (rig.pump_flow_l_min * L_MIN
                                                   + np.asarray(rod_flow_m3_s, dtype=float))


@dataclass(frozen=True)
class StrokeHeat:
    """Relief-valve heat over the nominal stroke of sec. 8.6 (quasi-static, P_n = P*)."""

    duration_s: float
    pump_energy_j: float  # ∫ P_n Qpump dt
    braking_energy_j: float  # ∫ P_n A τ ω dt = ∫ Mref ω dt over both ramps
    released_energy_j: float  # -∫ P_n c dP_n: what the node's gas and oil give back

    @property
    def mean_w(self) -> float:
        return (self.pump_energy_j + self.braking_energy_j + self.released_energy_j) \
            / self.duration_s

    def as_dict(self) -> dict:
        d = {k: float(v) for k, v in asdict(self).items()}
        d["mean_w"] = self.mean_w
        return d


def stroke_heat(rig: RigParameters | None = None, profile: TorqueProfile | None = None,
                omega_ramp_rad_s: float = NOMINAL_RAMP_RAD_S,
                settings: ControllerSettings | None = None, *, start_hold_s: float = 1.0,
                open_hold_s: float = 2.0, n: int = 9001) -> StrokeHeat:
    """Heat of the relief valve over one nominal stroke (sec. 8.6: hold closed, open, hold and
    reverse, close), with every inflow leaving through it at P_n (sec. 4.7):

        q_d = Qpump + A τ ω - c(P_n) dP_n/dt,     heat = ∫ P_n q_d dt

    P_n follows P* = Pstat (eq. (4); the profile is assumed above P_floor, as the nominal one
    is): BTO's Pstat in the start hold; the opening ramp; in the open hold R0 at the end
    pressure, R1 a linear ramp to the closing run's Pstat in ``settings.reversal_ramp_s``,
    then the cap at that pressure; the closing ramp. c(P) is eq. (6) with the active chamber
    plus V_node. The pressure the node sheds in R1 leaves as heat whatever its timing (the
    relief's 40 L/min limit only delays it); the cap's oil compression at the switch is left
    out (tens of joules). 1.5 kW mean for the defaults.
    """
    rig = rig or RigParameters()
    profile = profile or builtin_profile("paper-nominal")
    settings = settings or ControllerSettings()
    if not (omega_ramp_rad_s > 0 and math.isfinite(omega_ramp_rad_s)):
        raise ValueError(f"omega_ramp_rad_s must be positive, got {omega_ramp_rad_s!r}")
    s_m = profile_scale(profile, rig)
    Q = rig.pump_flow_l_min * L_MIN
    t_ramp = math.radians(profile.run_deg) / omega_ramp_rad_s
    pump = braking = released = 0.0
    ends: dict[int, tuple[float, float]] = {}
    for d in (+1, -1):
        st = static_pressure_and_slope(profile, rig, d, n)
        a, P = st["alpha_rad"], st["pressure_pa"]
        A = active_area_m2(d, rig)
        c = node_compliance(P, rig, node_oil_volume_m3(rig, a, d), s_m)
        pump += float(np.trapezoid(P * Q, a)) / omega_ramp_rad_s
        braking += float(np.trapezoid(P * A * st["tau_m"], a))
        # stored along the run in time order: α rises when opening, falls when closing
        released -= d * float(np.trapezoid(P * c * st["dpressure_dalpha_pa_rad"], a))
        ends[d] = (float(P[0]), float(P[-1]))  # at α_c, at α_o
    p_start, p_open = ends[+1]
    p_new = ends[-1][1]
    if not p_new < p_open:
        raise ValueError("the closing run starts above the opening run's end pressure")
    r0, r1 = settings.reversal_hold_s, settings.reversal_ramp_s
    if open_hold_s < r0 + r1:
        raise ValueError("open_hold_s must cover the reversal's R0 and R1")
    pump += Q * (p_start * start_hold_s + p_open * r0 + 0.5 * (p_open + p_new) * r1
                 + p_new * (open_hold_s - r0 - r1))
    oil_o = float(node_oil_volume_m3(rig, 0.5 * math.radians(profile.run_deg), +1))
    released += quad(lambda P: P * float(node_compliance(P, rig, oil_o, s_m)), p_new, p_open,
                     limit=200)[0]
    return StrokeHeat(duration_s=start_hold_s + open_hold_s + 2.0 * t_ramp,
                      pump_energy_j=pump, braking_energy_j=braking, released_energy_j=released)
