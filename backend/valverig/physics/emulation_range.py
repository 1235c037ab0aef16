"""What strategy B can emulate on a rig: the torques below its pressure floor.

Strategy B holds the node at P* = clip(Pstat + Psl, P_floor, P_max) (physics.md sec. 4.1)
with P_floor = 1.25 p0,abs - P_atm, which keeps the accumulator's gas in play. With the
adjustable compliance of sec. 4.6 the precharge p0 scales with the torque class s_M, so a
light profile gets a low floor, and below about p0 = P_atm the node runs on oil alone
(k/c far above 2 ξ ωn: the limit cycle of sec. 4.6). A torque the floor exceeds,

    M_floor(α) = P_floor τ(α) A_chamber          (eq. (4) read backwards),

cannot be emulated: the rig resists at least that much. Pure numerics; the CLI turns what
this finds into warnings.

**The emulation floor.** Below any pressure floor, a profile needs a maximum torque the rig can
emulate at all (:func:`min_emulated_torque_nm`); the job checks and the queue refuse one below
it (:mod:`.runnable`):

    M_min = max(N_res q_M, F_seal,k min τ(α))

with q_M = 0.01 N·m the resolution of the rig's shaft-torque signal (``IO_TORQUE``, the DBC's
ShaftTorque), N_res = 100 (the torque errors are in % of the profile's maximum and the
criteria resolve 1 %: one step of the signal must be at most 1 % of it), and the second term
the rig's own friction floor (:func:`.default_actuator.rig_friction_floor_nm`): below it the
rig's seals alone resist the motion more than the profile asks anywhere, so no run can track
it. A profile of zero torque (or a denormal one) also leaves the model without a torque class
(s_M = 0 divides, :mod:`.record`).
"""

from __future__ import annotations

import numpy as np

from .default_actuator import rig_friction_floor_nm
from .kinematics import opening_to_alpha_rad, tau_m
from .parameters import RigParameters
from .profiles import TorqueProfile, fmt_number
from .record import torque_class
from .sensors import IO_TORQUE
from .units import BAR, P_ATM_PA

# a floor this close to the tank pressure leaves the gas hardly any travel (sec. 4.6)
MIN_USEFUL_FLOOR_BAR = 1.0
# steps of the torque signal a profile's maximum spans at least: one step is then at most 1 %
# of it, the resolution of the torque-error criteria (module doc)
MIN_TORQUE_STEPS = 100


def min_emulated_torque_nm(rig: RigParameters, run_deg: float) -> float:
    """M_min [N·m]: the smallest maximum torque a profile of run ``run_deg`` may have on
    ``rig`` (module doc): the torque signal's resolution times :data:`MIN_TORQUE_STEPS`, or
    the rig's own friction floor if that is higher."""
    return max(MIN_TORQUE_STEPS * IO_TORQUE[0], rig_friction_floor_nm(rig, run_deg))


def precharge_pa(profile: TorqueProfile, rig: RigParameters) -> float:
    """The accumulator precharge p0 [Pa abs] strategy B runs ``profile`` with (sec. 4.6)."""
    s_m = torque_class(profile, rig) if rig.adjustable_compliance else 1.0
    return rig.accumulator_precharge_bar_abs * BAR * s_m


def pressure_floor_pa(profile: TorqueProfile, rig: RigParameters) -> float:
    """P_floor [Pa gauge] of strategy B for ``profile`` on ``rig`` (sec. 4.1, 4.6)."""
    return 1.25 * precharge_pa(profile, rig) - P_ATM_PA


def strategy_b_limits(profile: TorqueProfile, rig: RigParameters) -> list[str]:
    """Why strategy B cannot emulate all of ``profile`` on ``rig`` (empty: it can)."""
    out = []
    floor = pressure_floor_pa(profile, rig)
    p0_abs = precharge_pa(profile, rig)
    if floor < MIN_USEFUL_FLOOR_BAR * BAR:
        out.append(
            f"strategy B at this torque class (max {fmt_number(profile.max_torque_nm)} N·m, "
            f"s_M {profile.max_torque_nm / rig.nominal_torque_nm:.3g}) scales the accumulator "
            f"precharge to {p0_abs / BAR:.2f} bar abs: its pressure floor "
            f"({floor / BAR:.2f} bar g) leaves the node nearly oil-only, which limit-cycles "
            "(physics.md sec. 4.6); expect poor tracking")
        return out
    for run, curve, area in (("opening", profile.opening, rig.annulus_area_m2),
                             ("closing", profile.closing, rig.cap_area_m2)):
        angle = np.union1d(np.linspace(0.0, profile.run_deg, 181), curve.angle_deg)
        tau = tau_m(opening_to_alpha_rad(angle, profile.run_deg), rig.crank_radius_m,
                    rig.pivot_x_m, rig.pivot_y_m)
        m_floor = floor * np.asarray(tau) * area
        short = np.asarray(curve(angle)) < m_floor
        if short.any():
            i = int(np.flatnonzero(short)[np.argmax((m_floor - curve(angle))[short])])
            out.append(
                f"strategy B cannot emulate less than its pressure floor "
                f"({floor / BAR:.1f} bar g): on the {run} run it resists at least "
                f"{fmt_number(m_floor[i])} N·m at {angle[i]:g} deg, where the profile asks "
                f"for {fmt_number(float(curve(angle[i:i + 1])[0]))} N·m")
    return out
