"""Strategy A: proportional flow controller (physics.md sec. 3.2).

    F_des  = -dir · Mref(α)/τ(α)                  desired extending force
    F_meas = -M_meas/τ (ramps);  A_cap P_cap - A_ann P_ann (holds)
    i      = sat±1(Kp_A e_F + ∫Ki_A e_F dt + Kv ẋ_meas),   ẋ_meas = τ α̇_meas

Gain schedule each period from the measured pressures (sec. 3.1): edge drops by the sign of the
last command (>= 5 bar), hy_e = K_e sqrt(Δp_e), c_e = V_e/Eb + c_port,
K_I = A_cap hy_c/c_cap + A_ann hy_a/c_ann, K_x = A_cap^2/c_cap + A_ann^2/c_ann; Kv = K_x/K_I,
Kp_A = ωc/K_I, Ki_A = Kp_A ωc/4. A chamber within 0.5 bar of cavitation contributes to neither.
Reversal: F_des ramps from the old run's end force to the new run's break force over 1.0 s
after 0.3 s.
"""

from __future__ import annotations

import math

from numba import njit

from ..cylinder import P_CAV_PA, volumes
from ..kinematics import transmission
from ..state import M_ALPHA, M_PANN, M_PCAP, M_PS
from .common import (
    C_DIR,
    C_FDES,
    C_INT,
    C_LASTI,
    C_PEND,
    C_SEGREV,
    O_FDES,
    O_I,
    O_MFEED,
    O_MREF,
    mref_at,
)

P_CAV_MARGIN = 0.5e5


@njit(cache=True, error_model="numpy", _nrt=False)
def flow_control_step(cs, m, p, mf: float, vel: float, prof_a, prof_o, prof_c, seg_idx: int,
                      hold: bool, reversal: bool, next_dir: float, t_in: float, o) -> None:
    alpha = m[M_ALPHA]
    l, tau, _ = transmission(alpha, p.R, p.xp, p.yc)
    direction = cs[C_DIR]
    if reversal:
        if cs[C_SEGREV] != seg_idx:
            cs[C_SEGREV] = seg_idx
            cs[C_PEND] = cs[C_FDES]
        f_new = -next_dir * mref_at(alpha, next_dir, prof_a, prof_o, prof_c) / tau
        if t_in < p.revA_delay:
            f_des = cs[C_PEND]
        else:
            f = min((t_in - p.revA_delay) / p.revA_ramp, 1.0)
            f_des = cs[C_PEND] + f * (f_new - cs[C_PEND])
            cs[C_DIR] = next_dir
    else:
        f_des = -direction * mref_at(alpha, direction, prof_a, prof_o, prof_c) / tau
    p_cap = m[M_PCAP]
    p_ann = m[M_PANN]
    p_s = m[M_PS]
    if hold:
        f_meas = p.A_cap * p_cap - p.A_ann * p_ann
    else:
        f_meas = -mf / tau
    # gain schedule from the measured pressures
    if cs[C_LASTI] >= 0.0:
        dp_c = p_s - p_cap
        dp_a = p_ann
    else:
        dp_c = p_cap
        dp_a = p_s - p_ann
    dp_c = max(dp_c, p.dp_min_A)
    dp_a = max(dp_a, p.dp_min_A)
    xk = l - p.l0
    v_cap, v_ann = volumes(xk, p.A_cap, p.A_ann, p.V_dead, p.S)
    c_cap = v_cap / p.Eb + p.c_port
    c_ann = v_ann / p.Eb + p.c_port
    k_i = 0.0
    k_x = 0.0
    if p_cap > P_CAV_PA + P_CAV_MARGIN:
        k_i += p.A_cap * 2.0 * p.K_v * math.sqrt(dp_c) / c_cap
        k_x += p.A_cap * p.A_cap / c_cap
    if p_ann > P_CAV_PA + P_CAV_MARGIN:
        k_i += p.A_ann * p.K_v * math.sqrt(dp_a) / c_ann
        k_x += p.A_ann * p.A_ann / c_ann
    k_i = max(k_i, 1.0)
    kv = k_x / k_i
    kp = p.wc_A / k_i
    ki = kp * p.wc_A / 4.0
    e = f_des - f_meas
    integ = cs[C_INT]
    trial = integ + ki * e * p.Tc
    ff = kv * tau * vel
    i_cmd = kp * e + trial + ff
    if i_cmd > 1.0:
        if e > 0.0:
            trial = integ
        i_cmd = min(kp * e + trial + ff, 1.0)
    elif i_cmd < -1.0:
        if e < 0.0:
            trial = integ
        i_cmd = max(kp * e + trial + ff, -1.0)
    cs[C_INT] = trial
    cs[C_LASTI] = i_cmd
    cs[C_FDES] = f_des
    o[O_I] = i_cmd
    o[O_FDES] = f_des
    d_now = cs[C_DIR]
    o[O_MREF] = mref_at(alpha, d_now, prof_a, prof_o, prof_c)
    o[O_MFEED] = d_now * mf
