"""Fast modes of the rig hydraulics and its piston, and what they ask of RK4 at h = 0.1 ms
(physics.md sec. 8.5).

Rig piston on the joint springs (2 DOF: rig shaft α and piston x_p, compliant-joint option of
sec. 8.2; the rod's spring k_j sits between the kinematic rod position τ α and x_p, the oil
adds a stiffness K_h on the piston):

    [J_r  0 ] [α̈ ]   [ k_j τ^2   -k_j τ    ] [α ]
    [0   m_p] [ẍ_p] + [ -k_j τ   k_j + K_h ] [x_p] = 0,     J_r = J_r0 + J_cyl ψ'^2

    ω^2 = (a + b)/2 ± sqrt(((a - b)/2)^2 + k_j^2 τ^2/(J_r m_p)),
    a = k_j τ^2/J_r,  b = (k_j + K_h)/m_p                                  (the + root: piston)

K_h for Strategy A is K_x = A_cap^2/c_cap + A_ann^2/c_ann with c_e = V_e/Eb + c_port (sec. 3.1);
the gas of the B node makes its K_h negligible.

Chamber emptying through a metering orifice q = K f(Δp), f(Δp) = Δp/sqrt(|Δp| + Δp_tr) (the
regularised sqrt law, sec. 8.2 step 6): at Δp → 0 its RC eigenvalue is

    λ = (K/sqrt(Δp_tr)) / c,     c = V/Eb + c_extra                        [1/s]

explicit RK4 is stable on the negative real axis for λh up to 2.785 (where its amplification
1 + z + z^2/2 + z^3/6 + z^4/24 returns to +1, z = -λh), so a chamber beyond it must stay
algebraic.

SI throughout; pure numerics.
"""

from __future__ import annotations

import math

import numpy as np

from .kinematics import psi_rate, tau_m
from .linear import chamber_volumes_m3
from .parameters import RigParameters
from .proportional_valve import DP_TR_PA
from .units import L_MIN


def rig_shaft_inertia_kg_m2(alpha_rad, rig: RigParameters) -> np.ndarray:
    """J_r(α) = J_r0 + J_cyl ψ'^2 [kg m^2] of the compliant-joint option (sec. 8.2 step 1): the
    piston mass is its own DOF, not reflected into the shaft."""
    psi = psi_rate(alpha_rad, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)
    return rig.shaft_inertia_kg_m2 + rig.cylinder_inertia_kg_m2 * psi**2


def strategy_a_piston_stiffness_n_m(alpha_rad, rig: RigParameters,
                                    port_compliance_m3_pa: float | None = None) -> np.ndarray:
    """K_x = A_cap^2/c_cap + A_ann^2/c_ann [N/m]: Strategy A's two chambers on the piston at rig
    angle α (sec. 3.1), c_e = V_e/Eb + c_port; ``port_compliance_m3_pa`` defaults to the rig's
    c_port (0 gives the oil-only chambers)."""
    cp = rig.port_compliance_m3_pa if port_compliance_m3_pa is None else port_compliance_m3_pa
    v_cap, v_ann = chamber_volumes_m3(alpha_rad, rig)
    Eb = rig.bulk_modulus_pa
    return rig.cap_area_m2**2 / (v_cap / Eb + cp) + rig.annulus_area_m2**2 / (v_ann / Eb + cp)


def piston_mode_hz(alpha_rad, rig: RigParameters,
                   hydraulic_stiffness_n_m: float | np.ndarray = 0.0,
                   joint_stiffness_n_m: float | None = None) -> np.ndarray:
    """Frequency [Hz] of the rig piston's mode on its joint springs (module docstring): the
    higher root of the 2-DOF shaft-piston system at rig angle ``alpha_rad`` [rad].

    ``hydraulic_stiffness_n_m`` is K_h, the oil on the piston [N/m] (broadcast with α);
    ``joint_stiffness_n_m`` overrides k_j [N/m] (e.g. k_j/λ of the compliance row, sec. 8.6).
    """
    k_j = rig.joint_stiffness_n_m if joint_stiffness_n_m is None else joint_stiffness_n_m
    if k_j is None or not k_j > 0:
        raise ValueError("the piston mode needs a finite joint stiffness k_j > 0 (rigid joints "
                         "have no piston DOF)")
    tau = tau_m(alpha_rad, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)
    J_r = rig_shaft_inertia_kg_m2(alpha_rad, rig)
    m_p = rig.piston_mass_kg
    a = k_j * tau**2 / J_r
    b = (k_j + np.asarray(hydraulic_stiffness_n_m, dtype=float)) / m_p
    w2 = 0.5 * (a + b) + np.sqrt(0.25 * (a - b) ** 2 + k_j**2 * tau**2 / (J_r * m_p))
    return np.sqrt(w2) / (2.0 * math.pi)


def orifice_chamber_eigenvalue(conductance_m3_s_sqrt_pa: float, volume_m3: float | np.ndarray,
                               rig: RigParameters, extra_compliance_m3_pa: float = 0.0,
                               transition_pa: float = DP_TR_PA) -> np.ndarray:
    """RC eigenvalue λ [1/s] of a chamber of ``volume_m3`` [m^3] emptying through an orifice
    q = K f(Δp), K = ``conductance_m3_s_sqrt_pa``, at Δp → 0 where the regularised law is
    steepest: λ = (K/sqrt(Δp_tr)) / (V/Eb + c_extra) (module docstring; Δp_tr = 1 bar)."""
    c = np.asarray(volume_m3, dtype=float) / rig.bulk_modulus_pa + extra_compliance_m3_pa
    return conductance_m3_s_sqrt_pa / math.sqrt(transition_pa) / c


def distributor_edge_conductance(rig: RigParameters) -> float:
    """K_d [m^3/(s sqrt(Pa))] of one distributor edge: its rated flow at 2 bar (sec. 9)."""
    return rig.distributor_flow_l_min * L_MIN / math.sqrt(2.0e5)


def float_centre_chamber_eigenvalue(rig: RigParameters, run_deg: float = 90.0,
                                    n: int = 1801) -> float:
    """The largest RC eigenvalue [1/s] a chamber open to tank through K_d (float centre, or
    B's inactive chamber) would have as a state: the smaller chamber at its smallest volume
    over the run (the annulus at α_o for the defaults), sec. 8.5."""
    alpha = np.radians(np.linspace(-0.5 * run_deg, 0.5 * run_deg, n))
    v_cap, v_ann = chamber_volumes_m3(alpha, rig)
    v_min = float(min(v_cap.min(), v_ann.min()))
    return float(orifice_chamber_eigenvalue(distributor_edge_conductance(rig), v_min, rig))


def rk4_real_axis_limit() -> float:
    """|z| where explicit RK4's stability region ends on the negative real axis: the nonzero
    real root of 1 + z + z^2/2 + z^3/6 + z^4/24 = 1, i.e. of z^3/24 + z^2/6 + z/2 + 1 = 0
    (2.785)."""
    roots = np.roots([1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0])
    real = roots[np.abs(roots.imag) < 1e-9].real
    return float(-real.min())
