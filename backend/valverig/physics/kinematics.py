"""Rig transmission, eq. (1), and the angle conventions of physics.md sec. 2.

The valve axis is O = (0, 0); the rig cylinder's fixed pivot is C = (xp, yc); the crank
pin is P(α) = R (-sin α, cos α). With l the pin distance and τ = T/F the transmission ratio:

    l(α)  = sqrt((R sin α + xp)^2 + (R cos α - yc)^2)            (1a)   [m]
    τ(α)  = R (yc sin α + xp cos α) / l(α)  (= dl/dα)            (1b)   [m]
    ψ'(α) = R (R - yc cos α + xp sin α) / l^2                     cylinder-axis rate [-]

Angles at every interface are the valve's opening angle φ (0 = closed); inside, the rig
angle is α = φ - run/2, so the valve is closed at α_c = -run/2 and open at +run/2.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .units import DEG


@njit(cache=True, fastmath=False, error_model="numpy")
def transmission(alpha: float, R: float, xp: float, yc: float) -> tuple[float, float, float]:
    """Return (l, τ, ψ') of eq. (1) at rig angle ``alpha`` [rad] for crank R, pivot (xp, yc)."""
    s = math.sin(alpha)
    c = math.cos(alpha)
    dx = R * s + xp
    dy = R * c - yc
    l2 = dx * dx + dy * dy
    l = math.sqrt(l2)
    tau = R * (yc * s + xp * c) / l
    psi_p = R * (R - yc * c + xp * s) / l2
    return l, tau, psi_p


def cylinder_length_m(alpha_rad, R: float = 0.260, xp: float = 0.379, yc: float = 0.147):
    """Eq. (1a), vectorised over ``alpha_rad``."""
    a = np.asarray(alpha_rad, dtype=float)
    return np.sqrt((R * np.sin(a) + xp) ** 2 + (R * np.cos(a) - yc) ** 2)


def tau_m(alpha_rad, R: float = 0.260, xp: float = 0.379, yc: float = 0.147):
    """Eq. (1b), the transmission ratio τ = T/F = dl/dα [m], vectorised over ``alpha_rad``."""
    a = np.asarray(alpha_rad, dtype=float)
    return R * (yc * np.sin(a) + xp * np.cos(a)) / cylinder_length_m(a, R, xp, yc)


def psi_rate(alpha_rad, R: float = 0.260, xp: float = 0.379, yc: float = 0.147):
    """dψ/dα, the cylinder axis' angular rate per shaft angle (reflected cylinder inertia)."""
    a = np.asarray(alpha_rad, dtype=float)
    l = cylinder_length_m(a, R, xp, yc)
    return R * (R - yc * np.cos(a) + xp * np.sin(a)) / l**2


def opening_to_alpha_rad(opening_deg, run_deg: float):
    """Valve opening angle (0 = closed) [deg] to the rig angle α [rad] (DESIGN.md sec. 3)."""
    return (np.asarray(opening_deg, dtype=float) - 0.5 * run_deg) * DEG


def alpha_to_opening_deg(alpha_rad, run_deg: float):
    """Rig angle α [rad] to the valve opening angle [deg]."""
    return np.asarray(alpha_rad, dtype=float) / DEG + 0.5 * run_deg


@njit(cache=True, error_model="numpy")
def yoke(theta: float, a: float, theta_c: float) -> tuple[float, float]:
    """Scotch-yoke kinematics (physics.md sec. 6.1): piston travel y(θ) and dy/dθ = a/cos^2 θ."""
    c = math.cos(theta)
    return a * (math.tan(theta) - math.tan(theta_c)), a / (c * c)
