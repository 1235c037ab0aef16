"""Strategy B: pressure limitation with adjustable compliance (physics.md sec. 4.1, 8.2 step 7).

    Pstat = Mref(α) / (τ(α) A)                                                    (4)
    e     = Mref - Mfeed,   Mfeed = dir · M_meas
    Psl   = sat±Psl_max(Kp_B e + Ki_B ∫e dt)          clamping anti-windup
    P*    = clip(Pstat + Psl, P_floor, P_max);   Pref = P* - Qpump/k
    Kp_B  = min(ω_B c(P̂)/k, kp_max)/(τA),   Ki_B = ω_B/(τA),   P̂ = Pstat

The PI zero at k/c(P) cancels the node pole of Gref ≈ 1/(1 + s c/k), so L ≈ ω_B/s at every
pressure. A is the active chamber: the annulus while opening, the cap while closing.

Reversal in a hold between runs of opposite direction (PI frozen, reset after): R0 keep Pref
for 0.3 s; R1 if the new run's Pstat is lower, ramp P* to it in 0.5 s on the old chamber and
wait until |P_n - P_new| < 1 bar; R2 switch the distributor; R3 P* = P_new.
"""

from __future__ import annotations

from numba import njit

from ..accumulator import gas_compliance
from ..cylinder import volumes
from ..kinematics import transmission
from ..state import M_ALPHA, M_PN
from .common import (
    C_DIR,
    C_DIST,
    C_INT,
    C_PEND,
    C_PHASE,
    C_PREF,
    C_PSTAR,
    C_SEGREV,
    C_T1,
    O_DIST,
    O_MFEED,
    O_MREF,
    O_PREF,
    O_PSTAR,
    mref_at,
)


@njit(cache=True, error_model="numpy", _nrt=False)
def _area(p, direction: float) -> float:
    return p.A_ann if direction > 0 else p.A_cap


@njit(cache=True, error_model="numpy", _nrt=False)
def _pstat(p, alpha: float, tau: float, direction: float, prof_a, prof_o, prof_c) -> float:
    return mref_at(alpha, direction, prof_a, prof_o, prof_c) / (tau * _area(p, direction))


@njit(cache=True, error_model="numpy", _nrt=False)
def pressure_limitation_step(cs, m, p, mf: float, prof_a, prof_o, prof_c, seg_idx: int,
                             reversal: bool, next_dir: float, t_in: float, o) -> None:
    alpha = m[M_ALPHA]
    l, tau, _ = transmission(alpha, p.R, p.xp, p.yc)
    direction = cs[C_DIR]
    bias = p.Q_pump / p.k_rv
    if reversal:
        if cs[C_SEGREV] != seg_idx:
            cs[C_SEGREV] = seg_idx
            cs[C_PHASE] = 0.0
            cs[C_PEND] = cs[C_PSTAR]
        p_new = _pstat(p, alpha, tau, next_dir, prof_a, prof_o, prof_c)
        p_new = min(max(p_new, p.P_floor), p.P_max)
        phase = cs[C_PHASE]
        if phase == 0.0 and t_in >= p.revB_hold:
            if p_new < cs[C_PEND]:
                phase = 1.0
                cs[C_T1] = t_in
            else:
                phase = 2.0
        if phase == 0.0:
            pstar = cs[C_PSTAR]
            pref = cs[C_PREF]
        else:
            if phase == 1.0:
                f = min((t_in - cs[C_T1]) / p.revB_ramp, 1.0)
                pstar = cs[C_PEND] + f * (p_new - cs[C_PEND])
                if f >= 1.0 and abs(m[M_PN] - p_new) < p.revB_tol:
                    phase = 2.0
            if phase == 2.0:
                cs[C_DIST] = next_dir
                cs[C_DIR] = next_dir
                cs[C_INT] = 0.0
                phase = 3.0
            if phase == 3.0:
                pstar = p_new
            pref = max(pstar - bias, 0.0)
        cs[C_PHASE] = phase
        mref = mref_at(alpha, cs[C_DIR], prof_a, prof_o, prof_c)
    else:
        area = _area(p, direction)
        mref = mref_at(alpha, direction, prof_a, prof_o, prof_c)
        pstat = mref / (tau * area)
        e = mref - direction * mf
        xk = l - p.l0
        v_cap, v_ann = volumes(xk, p.A_cap, p.A_ann, p.V_dead, p.S)
        v_act = v_ann if direction > 0 else v_cap
        c_hat = (v_act + p.V_node) / p.Eb + gas_compliance(pstat, p.acc_V0, p.acc_p0,
                                                           p.acc_kappa)
        kp = min(p.w_B * c_hat / p.k_rv, p.kp_max_B) / (tau * area)
        ki = p.w_B / (tau * area)
        integ = cs[C_INT]
        trial = integ + ki * e * p.Tc
        psl = kp * e + trial
        if psl > p.Psl_max:
            if e > 0.0:
                trial = integ
            psl = min(kp * e + trial, p.Psl_max)
        elif psl < -p.Psl_max:
            if e < 0.0:
                trial = integ
            psl = max(kp * e + trial, -p.Psl_max)
        cs[C_INT] = trial
        pstar = min(max(pstat + psl, p.P_floor), p.P_max)
        pref = max(pstar - bias, 0.0)
    cs[C_PSTAR] = pstar
    cs[C_PREF] = pref
    o[O_PREF] = pref
    o[O_PSTAR] = pstar
    o[O_DIST] = cs[C_DIST]
    o[O_MREF] = mref
    o[O_MFEED] = cs[C_DIR] * mf
