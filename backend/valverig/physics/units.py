"""Unit conversions used at the package's boundaries (SI inside, bar/L/min/deg outside)."""

from __future__ import annotations

import math

P_ATM_PA = 1.0e5
"""Atmospheric pressure; pressures are gauge except inside gas laws (physics.md sec. 0)."""
G_M_S2 = 9.81
BAR = 1.0e5
L_MIN = 1.0e-3 / 60.0
LITRE = 1.0e-3
DEG = math.pi / 180.0


def bar_to_pa(p_bar: float) -> float:
    return p_bar * BAR


def pa_to_bar(p_pa: float) -> float:
    return p_pa / BAR


def l_min_to_m3_s(q_l_min: float) -> float:
    return q_l_min * L_MIN


def m3_s_to_l_min(q_m3_s: float) -> float:
    return q_m3_s / L_MIN
