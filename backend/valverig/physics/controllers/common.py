"""Pieces both torque controllers share: state layout, torque filter, speed estimate, Mref."""

from __future__ import annotations

from numba import njit

# controller state
C_F0, C_F1, C_APREV, C_VEL, C_INT, C_DIR, C_LASTI, C_PHASE = 0, 1, 2, 3, 4, 5, 6, 7
C_PEND, C_PSTAR, C_PREF, C_DIST, C_SEGREV, C_INIT, C_MF, C_T1, C_FDES, C_I = (
    8, 9, 10, 11, 12, 13, 14, 15, 16, 17)
NC = 20
# outputs
O_I, O_PREF, O_DIST, O_PSTAR, O_MREF, O_MFEED, O_DIR, O_FDES = 0, 1, 2, 3, 4, 5, 6, 7
NO = 8


@njit(cache=True, error_model="numpy", _nrt=False)
def mref_at(alpha: float, direction: float, prof_a, prof_o, prof_c) -> float:
    """Mref at rig angle ``alpha`` on the opening (+1) or closing (-1) curve; linear
    interpolation on the profile grid, held constant beyond its ends."""
    curve = prof_o if direction > 0 else prof_c
    n = prof_a.shape[0]
    if alpha <= prof_a[0]:
        return curve[0]
    if alpha >= prof_a[n - 1]:
        return curve[n - 1]
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if prof_a[mid] <= alpha:
            lo = mid
        else:
            hi = mid
    f = (alpha - prof_a[lo]) / (prof_a[hi] - prof_a[lo])
    return curve[lo] + f * (curve[hi] - curve[lo])


@njit(cache=True, error_model="numpy", _nrt=False)
def filter_torque(cs, p, m_raw: float) -> float:
    """Torque-feedback filter (2nd order, f_fb, ζ 0.707), discretised exactly (ZOH)."""
    f0 = cs[C_F0]
    f1 = cs[C_F1]
    cs[C_F0] = p.fAd00 * f0 + p.fAd01 * f1 + p.fBd0 * m_raw
    cs[C_F1] = p.fAd10 * f0 + p.fAd11 * f1 + p.fBd1 * m_raw
    cs[C_MF] = cs[C_F0]
    return cs[C_F0]


@njit(cache=True, error_model="numpy", _nrt=False)
def speed_estimate(cs, p, alpha_m: float) -> float:
    """α̇ from the encoder: difference plus a first-order low-pass (50 Hz default)."""
    diff = (alpha_m - cs[C_APREV]) / p.Tc
    cs[C_APREV] = alpha_m
    cs[C_VEL] = p.a_vel * cs[C_VEL] + (1.0 - p.a_vel) * diff
    return cs[C_VEL]


@njit(cache=True, error_model="numpy", _nrt=False)
def sat(v: float, lim: float) -> float:
    return min(max(v, -lim), lim)
