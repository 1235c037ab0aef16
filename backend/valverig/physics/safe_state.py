"""Why the safe state floats the distributor (physics.md sec. 8.7): what a closed centre would
trap, and the small torque the floated rig leaves on a moving actuator.

Closed centre (P, A, B blocked): the cylinder is locked, so the actuator's whole torque goes
into one trapped chamber (frictionless, static):

    annulus at α_c:  P_ann = T_open(α_c)/(τ(α_c) A_ann),   T_open = (p_sup A_pn - F_spr) dy/dθ
    cap at α_o:      P_cap = T_close(α_o)/(τ(α_o) A_cap),  T_close = F_spr dy/dθ   (air vented)

(T_open, T_close: :mod:`valverig.physics.actuator_torque`, sec. 6.1-6.2.)

Float centre (both chambers to tank through one distributor edge K_d each, filling side
clamped at P_cav, sec. 8.2 step 7): a rig shaft turning at ω moves the rod at v = τ ω and

    P_cap = P_T - sign(Q_cap)(Q_cap/K_d)^2,  Q_cap = A_cap v;   P_ann likewise, Q_ann = -A_ann v
    F_hyd = A_cap P_cap - A_ann P_ann
    M_res = τ |F_hyd| + T_k,rig(ω, |F_hyd|)          (T_k,rig: joints, rod guide, seals, 8.3)

at constant speed (the piston's joint force is then -F_hyd); the breakaway is the static
capacity T_s,rig at rest (no oil flow, F_hyd = 0).

SI throughout; pure numerics.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .actuator_torque import available_torque_nm
from .cylinder import tank_chamber_pressure
from .friction import STRIBECK_SPEED_M_S, STRIBECK_SPEED_RAD_S, rig_friction
from .hydraulic_modes import distributor_edge_conductance
from .kinematics import psi_rate, tau_m
from .parameters import PositionerParameters, RigParameters


@dataclass(frozen=True)
class ClosedCentre:
    """Trapped-chamber pressures [Pa gauge] a closed centre would lock in (sec. 8.7)."""

    annulus_pa: float  # actuator at supply, opening from α_c
    cap_pa: float  # spring alone, closing from α_o
    opening_torque_nm: float  # T_open(α_c)
    closing_torque_nm: float  # T_close(α_o)

    def as_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}


def closed_centre_pressures(rig: RigParameters | None = None,
                            positioner: PositionerParameters | None = None,
                            run_deg: float = 90.0) -> ClosedCentre:
    """The trapped annulus (actuator at supply, α_c) and cap (spring, α_o) of a closed centre
    (module docstring); 296 and 222 bar for the sec. 9 defaults."""
    rig = rig or RigParameters()
    positioner = positioner or PositionerParameters()
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    t_open = float(available_torque_nm(0.0, +1, run_deg, positioner))
    t_close = float(available_torque_nm(run_deg, -1, run_deg, positioner))
    tau_c = float(tau_m(-0.5 * math.radians(run_deg), R, xp, yc))
    tau_o = float(tau_m(0.5 * math.radians(run_deg), R, xp, yc))
    return ClosedCentre(annulus_pa=t_open / (tau_c * rig.annulus_area_m2),
                        cap_pa=t_close / (tau_o * rig.cap_area_m2),
                        opening_torque_nm=t_open, closing_torque_nm=t_close)


def _rig_friction(omega_rad_s: float, F_n: float, tau: float, psi: float,
                  rig: RigParameters) -> tuple[float, float]:
    """(T_s, T_k) of the rig shaft (sec. 8.3) through the plant's own friction law."""
    return rig_friction(omega_rad_s, F_n, tau, psi, rig.joint_friction_static,
                        rig.joint_friction_kinetic, rig.joint_radius_m, rig.piston_mass_kg,
                        rig.seal_friction_kinetic_n, rig.seal_friction_static_n,
                        rig.seal_viscous_n_s_m, STRIBECK_SPEED_RAD_S, STRIBECK_SPEED_M_S)


def float_residual_torque_nm(alpha_rad, omega_rad_s: float,
                             rig: RigParameters | None = None) -> np.ndarray:
    """M_res [N·m] the floated rig puts on an actuator turning it at ``omega_rad_s`` [rad/s]
    (either sign) at rig angle ``alpha_rad`` [rad] (module docstring), vectorised over α."""
    rig = rig or RigParameters()
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    K_d = distributor_edge_conductance(rig)
    alphas = np.atleast_1d(np.asarray(alpha_rad, dtype=float))
    out = np.empty(alphas.shape)
    for i, a in enumerate(alphas):
        tau = float(tau_m(a, R, xp, yc))
        v = tau * omega_rad_s
        F = (rig.cap_area_m2 * tank_chamber_pressure(rig.cap_area_m2 * v, K_d)
             - rig.annulus_area_m2 * tank_chamber_pressure(-rig.annulus_area_m2 * v, K_d))
        _, T_k = _rig_friction(omega_rad_s, F, tau, float(psi_rate(a, R, xp, yc)), rig)
        out[i] = abs(F * tau) + T_k
    return out if np.ndim(alpha_rad) else out[0]


def float_breakaway_torque_nm(alpha_rad, rig: RigParameters | None = None) -> np.ndarray:
    """Static capacity T_s,rig [N·m] of the floated rig at rest (no oil flow, so only the
    seals and the rod guide load it), vectorised over ``alpha_rad`` [rad]."""
    rig = rig or RigParameters()
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    alphas = np.atleast_1d(np.asarray(alpha_rad, dtype=float))
    out = np.array([_rig_friction(0.0, 0.0, float(tau_m(a, R, xp, yc)),
                                  float(psi_rate(a, R, xp, yc)), rig)[0] for a in alphas])
    return out if np.ndim(alpha_rad) else out[0]


def max_float_residual_torque_nm(omega_rad_s: float, rig: RigParameters | None = None,
                                 run_deg: float = 90.0, n: int = 721) -> float:
    """The largest M_res over the run at ``omega_rad_s``, both directions of motion [N·m]."""
    alpha = np.radians(np.linspace(-0.5 * run_deg, 0.5 * run_deg, n))
    return float(max(float_residual_torque_nm(alpha, w, rig).max()
                     for w in (abs(omega_rad_s), -abs(omega_rad_s))))
