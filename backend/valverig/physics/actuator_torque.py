"""Available actuator torque along the stroke (for the torque margin of a stroke).

Simulated device (physics.md sec. 6.1-6.2, scotch yoke with spring return), at the valve's
opening angle φ (θ = φ - run/2, θ_c = -run/2), y = a (tan θ - tan θ_c), dy/dθ = a/cos^2 θ:

    opening (air stroke):   T_avail = (p_sup A_pn - (F_s0 + k_s y)) · a/cos^2 θ
    closing (spring stroke): T_avail = (F_s0 + k_s y) · a/cos^2 θ   (air vented)

i.e. what the actuator can deliver at full supply pressure (opening) or on its spring alone
(closing), ideal kinematics, before its own friction. It is a function of the measured angle
only, so the offline simulator and the control worker give the same channel. A real device
(no simulation parameters) has only its rated torque: the curve is then flat at
``rated_torque_nm`` (the device record holds no torque curve).
"""

from __future__ import annotations

import math

import numpy as np

from .parameters import PositionerParameters
from .units import BAR


def available_torque_nm(opening_deg, direction, run_deg: float,
                        positioner: PositionerParameters | None = None,
                        rated_torque_nm: float | None = None) -> np.ndarray:
    """Available torque [N·m] at ``opening_deg`` for ``direction`` (+1 opening, -1 closing),
    both broadcast; NaN where neither a model nor a rating is known."""
    phi = np.asarray(opening_deg, dtype=float)
    d = np.broadcast_to(np.asarray(direction, dtype=float), phi.shape)
    if positioner is None:
        val = math.nan if rated_torque_nm is None else float(rated_torque_nm)
        return np.full(phi.shape, val)
    th = (phi - 0.5 * run_deg) * math.pi / 180.0
    th_c = -0.5 * run_deg * math.pi / 180.0
    a = positioner.yoke_arm_m
    y = a * (np.tan(th) - math.tan(th_c))
    dy = a / np.cos(th) ** 2
    f_spr = positioner.spring_preload_n + positioner.spring_rate_n_m * y
    a_pn = math.pi / 4.0 * positioner.piston_bore_m**2
    f_air = positioner.supply_pressure_bar * BAR * a_pn
    return np.where(d >= 0, (f_air - f_spr) * dy, f_spr * dy)
