"""What strategy A can emulate on a rig: its supply pressure for a profile, and the light
profiles its fixed port compliance makes it track poorly.

**Supply.** Strategy A feeds both chambers from P_s through a 2:1 spool (physics.md sec. 3.2):
at the opening ends the annulus needs 186 bar of P_s = 210 bar for 5000 N·m, and every chamber
pressure scales with the torque. The supply set pressure therefore follows the torque class
s_M = max Mref / M_nom of the profile, within the rig's pressure limit P_max:

    P_s = min(max(s_M, 1) P_set,nom, P_max)

so the 250-bar rig keeps 210 bar for every profile up to the nominal class, and table1-max
(s_M = 2) on a 400-bar rig gets 400 bar, as the robustness study gives it (sec. 8.6).

**Light profiles.** Strategy A keeps c_port when the profile is scaled (sec. 8.6: it has no
adjustable compliance), so its interaction stiffness k_rot = τ² K_x (sec. 3.2, 5) stays that
of the nominal class while the scaled actuator's stiffness K_pos falls with s_M: the ratio
k_rot/K_pos, up to 3.3 at the nominal class (where A tracks to about 3 %), grows as 1/s_M
(table1-min, s_M = 0.2: about 15 % RMS, sec. 10). :func:`strategy_a_limits` warns when the
ratio exceeds :data:`STIFFNESS_RATIO_WARN` times that of the nominal class.
"""

from __future__ import annotations

import numpy as np

from .linear import positioner_stiffness, quasi_static_air_pressure, strategy_a_run
from .parameters import PositionerParameters, RigParameters
from .profiles import TorqueProfile, builtin_profile, fmt_number
from .record import torque_class

# warn when k_rot/K_pos exceeds the nominal class's ratio this many times (s_M below ~0.5)
STIFFNESS_RATIO_WARN = 2.0


def supply_set_bar(profile: TorqueProfile, rig: RigParameters,
                   nominal_supply_bar: float | None = None) -> float:
    """P_s [bar] of strategy A for ``profile`` on ``rig`` (module doc); the nominal class's
    P_set,nom is ``nominal_supply_bar`` (default: the rig's ``supply_set_bar``)."""
    nom = rig.supply_set_bar if nominal_supply_bar is None else nominal_supply_bar
    return min(max(torque_class(profile, rig), 1.0) * nom, rig.pressure_limit_bar)


def stiffness_ratio(profile: TorqueProfile, rig: RigParameters,
                    positioner: PositionerParameters) -> float:
    """max over both runs of k_rot,A(α)/K_pos(α): strategy A's interaction stiffness (with
    c_port, at the steady chamber pressures of the run) over the actuator's, K_pos at the
    frictionless quasi-static air pressure (sec. 4.7 (d))."""
    worst = 0.0
    for d in (1, -1):
        run = strategy_a_run(profile, rig, d)
        p_air = quasi_static_air_pressure(run["alpha_rad"], profile.torque_nm(
            run["opening_deg"], d), d, positioner, profile.run_deg)
        k_pos = positioner_stiffness(run["alpha_rad"], p_air, positioner, profile.run_deg)
        worst = max(worst, float(np.max(run["k_rot"] / k_pos)))
    return worst


def strategy_a_limits(profile: TorqueProfile, rig: RigParameters,
                      positioner: PositionerParameters) -> list[str]:
    """Why strategy A will track ``profile`` poorly on ``rig`` against ``positioner`` (empty:
    no reason known)."""
    nominal = builtin_profile("paper-nominal")
    ref = stiffness_ratio(nominal, rig, PositionerParameters())
    ratio = stiffness_ratio(profile, rig, positioner)
    if ratio <= STIFFNESS_RATIO_WARN * ref:
        return []
    return [
        f"strategy A keeps its fixed port compliance at every torque class (physics.md sec. "
        f"3.3, 8.6): against this actuator (profile max {fmt_number(profile.max_torque_nm)} "
        f"N·m, s_M {torque_class(profile, rig):.3g}) its interaction stiffness τ²K_x is up to "
        f"{ratio:.3g} times the actuator's K_pos ({ref:.3g} at the nominal class, where A "
        "tracks to about 3 %); expect poor tracking (table1-min: about 15 % RMS), strategy B "
        "scales its compliance with the profile"]
