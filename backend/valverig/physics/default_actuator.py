"""The default simulated actuator, sized to a profile.

A simulated rig with a device that carries no simulation parameters, the offline
``valverig simulate`` and the robustness campaigns all drive the default pneumatic
scotch-yoke actuator of physics.md sec. 9, scaled to the profile's torque class (sec. 8.6:
A_pn, F_s0, k_s x s_M). One rule for all of them, so that a run through the service and the
same run offline use the same actuator.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .actuator_torque import available_torque_nm
from .errors import Issue, ProfileError
from .kinematics import opening_to_alpha_rad, tau_m
from .parameters import PositionerParameters, RigParameters
from .profiles import TorqueProfile, builtin_profile


def torque_margins(profile: TorqueProfile, positioner: PositionerParameters
                   ) -> tuple[float, float]:
    """(opening, closing): the smallest available actuator torque over the emulated torque
    along each run, as the stroke metric defines the torque margin (README "Metrics":
    :mod:`.actuator_torque` over Mref where Mref > 1 % of its maximum), here from the profile
    itself at every 0.1 deg and at its own points, not from a trace. inf where a run asks for
    no torque."""
    run = profile.run_deg
    ang = np.union1d(np.linspace(0.0, run, round(run * 10) + 1),
                     np.union1d(profile.opening.angle_deg, profile.closing.angle_deg))
    out = []
    for direction, curve in ((1, profile.opening), (-1, profile.closing)):
        mref = curve(ang)
        ok = mref > 0.01 * profile.max_torque_nm
        if not ok.any():
            out.append(math.inf)
            continue
        avail = available_torque_nm(ang[ok], direction, run, positioner)
        out.append(float(np.min(avail / mref[ok])))
    return out[0], out[1]


@lru_cache(maxsize=1)
def paper_nominal_margins() -> tuple[float, float]:
    """The margins the default actuator has against ``paper-nominal``, the profile it is
    sized for (opening about 1.56, closing about 1.68)."""
    return torque_margins(builtin_profile("paper-nominal"), PositionerParameters())


def actuator_scale(profile: TorqueProfile, rig: RigParameters) -> float:
    """The torque class s_M of the default simulated actuator for ``profile``.

    The default actuator (physics.md sec. 9) is sized for paper-nominal: its available
    torque (:mod:`.actuator_torque`: full supply opening, the spring closing, ideal
    kinematics) is at least m_o = 1.56 times the opening curve and m_c = 1.68 times the
    closing curve everywhere, and friction eats part of that. Scaled by s it delivers s times
    as much (physics.md sec. 8.6). The rule:

        s_0 = max Mref / 5000 N·m          (the profile's torque class, sec. 8.6)
        s_M = max(s_0, s_0 m_o / m_o(s_0), s_0 m_c / m_c(s_0))

    with m_o(s_0), m_c(s_0) the same margins of the actuator scaled by s_0 against this
    profile. A profile of the paper's shape (paper-nominal and the Table I profiles) has the
    paper's margins: s_M = s_0 exactly. A profile that asks for more at some angle than the
    scaled actuator can deliver with those margins (a flat or mid-heavy curve against the
    U-shaped scotch-yoke torque, which is lowest mid-travel) gets the actuator that has them:
    3000 N·m flat over 80 deg needs s_M = 1.15, not 0.6. The rig's own torque class (the
    adjustable compliance, sec. 4.6) stays s_0."""
    s0 = profile.max_torque_nm / rig.nominal_torque_nm
    m_o, m_c = torque_margins(profile, PositionerParameters().scaled(s0))
    ref_o, ref_c = paper_nominal_margins()
    need = max(s0 * ref_o / m_o, s0 * ref_c / m_c)
    # the paper's shapes reproduce its margins up to rounding: keep s_0 bit for bit
    return need if need > s0 * (1.0 + 1e-9) else s0


def default_positioner(profile: TorqueProfile, rig: RigParameters) -> PositionerParameters:
    """The default simulated actuator and positioner scaled by :func:`actuator_scale`.

    Raises :class:`ProfileError` (naming ``profile``) when there is none: a profile without
    torque, or a torque class so far from the rig's that the scaled actuator leaves the
    parameter ranges of :class:`PositionerParameters` (a 1-N·m valve, a rig rated 10 N·m)."""
    s0 = profile.max_torque_nm / rig.nominal_torque_nm
    if not (s0 > 0.0 and math.isfinite(s0)):
        raise ProfileError([Issue(("profile",), (
            f"profile {profile.name!r} has no torque (max {profile.max_torque_nm:g} N·m): "
            "there is no simulated actuator to size for it, and nothing to emulate"))])
    try:
        scaled = PositionerParameters().scaled(actuator_scale(profile, rig))
        # model_copy does not validate: the scaled values must be in range too
        return PositionerParameters.model_validate(scaled.model_dump())
    except (ValueError, ArithmeticError) as err:
        reason = err.errors()[0]["msg"] if hasattr(err, "errors") else str(err)
        raise ProfileError([Issue(("profile",), (
            f"the default simulated actuator cannot be sized for profile {profile.name!r} "
            f"(max {profile.max_torque_nm:g} N·m) on a rig of torque class "
            f"{rig.nominal_torque_nm:g} N·m: the scaled actuator is out of range ({reason}); "
            "give the device its own simulation parameters"))]) from None


def rig_friction_floor_nm(rig: RigParameters, run_deg: float) -> float:
    """The smallest torque the rig's own friction puts on its shaft while it moves: its
    cylinder seals' kinetic friction times the smallest lever arm τ(α) of the run (eq. (1);
    the joint friction is proportional to the load, and vanishes with it). A valve torque
    below it cannot be emulated: the rig's friction alone resists the motion more than that."""
    alpha = opening_to_alpha_rad(np.linspace(0.0, run_deg, 181), run_deg)
    tau = tau_m(alpha, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)
    return float(rig.seal_friction_kinetic_n * np.min(tau))
