"""The full nonlinear plant: rig mechanics, rig hydraulics (A or B), couplings and the
positioner under test (physics.md sec. 8.1-8.4, 8.7).

Fixed-step RK4 at h = 0.1 ms with all discrete logic (stick/slip switch, valve seat, spool
stops, distributor, positioner PI) evaluated once per substep and frozen within the RK stages
(sec. 8.5). A slipping shaft slower than 10 Stribeck speeds takes a substep as several RK4
steps (the break-away, sec. 8.3; physics.md does not specify it): adaptively, at least
``n_fine_min``, as many as keep λ h_f <= 0.25 on the break-away mode and all ``n_fine_max``
when ω may reach zero within two substeps (:func:`fine_steps_rig`, :func:`reaches_zero`), or
all ``n_fine_max`` throughout (the earlier scheme, ``SimOptions.adaptive_fine_steps=False``).
Evaluation order of :func:`derivatives` is that of sec. 8.2:

1. kinematics: l, τ, ψ' (eq. 1); x_k = l - l0; yoke y(θ), dy/dθ
2. chamber volumes; 3. hydraulic force; 4. joint spring F_j = k_j (x_k - x_p) + c_j (τ ω_r - v_p)
5. mechanics:  m_p v̇_p = F_hyd + F_j;  J_r ω̇_r = -F_j τ + M_c - T_f,rig;
               J_p ω̇_p = F_pin a/cos^2 θ - M_c - T_f,yoke + T_stop
6. strategy A hydraulics (chambers with c_port, supply node, relief, spool)
7. strategy B hydraulics: c_B(P_n) Ṗ_n = Q_pump - q_d - C_i (P_n - P_i) - dV_act/dt   (eq. 5, 6)
8. pneumatics (sec. 6.3)

The safe state (sec. 8.7): pump unloaded, relief as a fixed orifice, distributor and
proportional valve in float (both chambers to tank).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .accumulator import gas_compliance
from .cylinder import P_CAV_PA, tank_chamber_pressure, volumes
from .friction import rig_friction, slip_torque, yoke_friction_ct
from .kinematics import transmission
from .positioner import chamber_rate, pi_step
from .proportional_valve import edge_flows, spool_accel
from .relief_valve import relief_accel, relief_flow, vented_flow
from .state import (
    A_FHYD,
    A_MC,
    A_ONSTOP,
    A_PANN,
    A_PCAP,
    A_QD,
    A_TA_P,
    A_TA_R,
    A_TS_P,
    A_TS_R,
    D_DIST,
    D_DIST_T,
    D_DIST_TGT,
    D_FHYD,
    D_MC,
    D_ONSTOP,
    D_PANN,
    D_PCAP,
    D_POS_CNT,
    D_POS_I,
    D_POS_REF,
    D_POS_REFINIT,
    D_POS_U,
    D_PREVW_P,
    D_PREVW_R,
    D_QD,
    D_RK_STEPS,
    D_SAFE,
    D_STUCK_P,
    D_STUCK_R,
    D_TA_P,
    D_TA_R,
    D_TS_P,
    D_TS_R,
    NA,
    ND,
    NX,
    U_DIST,
    U_I,
    U_PREF,
    U_SAFE,
    U_THREF,
    X_ALPHA,
    X_PANN,
    X_PCAP,
    X_PN,
    X_PPN,
    X_PS,
    X_TH,
    X_UV,
    X_VP,
    X_WP,
    X_WR,
    X_XP,
    X_Y,
    X_YD,
    X_Z,
    X_ZD,
)
from .units import P_ATM_PA

W_EPS = 1e-5  # rad/s: below this a slipping shaft is tested for sticking (sec. 8.3)
W_FINE = 10.0  # x the Stribeck speed: below it a slipping shaft is integrated finer
N_FINE = 32  # fine RK4 steps per plant step at most (SimOptions.fine_steps)
LAMBDA_H_FINE = 0.25  # adaptive fine steps keep λ h_f below this on the break-away mode
P_PN_MIN_ABS = 0.1e5
G = 9.81


@njit(cache=True, error_model="numpy", _nrt=False)
def derivatives(x, p, u, d, dx, aux) -> None:
    """dx/dt of the plant for held inputs ``u`` and frozen discrete state ``d``; loads and
    chamber pressures of this evaluation go to ``aux``."""
    flow_control = p.strategy > 0.5
    safe = u[U_SAFE] > 0.5
    rigid_j = p.rigid_j > 0.5
    rigid_c = p.rigid_c > 0.5
    smooth = p.smooth_friction > 0.5

    alpha = x[X_ALPHA]
    wr = x[X_WR]
    if rigid_c:
        th = alpha
        wp = wr
    else:
        th = x[X_TH]
        wp = x[X_WP]

    # 1. kinematics
    l, tau, psi = transmission(alpha, p.R, p.xp, p.yc)
    xk = l - p.l0
    cth = math.cos(th)
    tth = math.tan(th)
    dydth = p.a_y / (cth * cth)
    yy = p.a_y * (tth - p.tan_alpha_c)
    ydot = dydth * wp

    # 8. pneumatics: force on the crosshead pin
    p_pn = max(x[X_PPN], P_PN_MIN_ABS)
    F_pin = (p_pn - P_ATM_PA) * p.A_pn - (p.F_s0 + p.k_s * yy)
    T_pin = F_pin * dydth
    T_stop = 0.0
    on_stop = 0.0
    if th < p.th_lo:
        T_stop = max(-p.k_stop * (th - p.th_lo) - p.c_stop * wp, 0.0)
        on_stop = 1.0
    elif th > p.th_hi:
        T_stop = min(-p.k_stop * (th - p.th_hi) - p.c_stop * wp, 0.0)
        on_stop = 1.0

    # 2.-3. chambers and hydraulic force
    if rigid_j:
        xpp = xk
        vpp = tau * wr
    else:
        xpp = x[X_XP]
        vpp = x[X_VP]
    V_cap, V_ann = volumes(xpp, p.A_cap, p.A_ann, p.V_dead, p.S)
    for i in range(NX):
        dx[i] = 0.0
    q_d = 0.0
    if safe:
        P_cap = tank_chamber_pressure(p.A_cap * vpp, p.K_d)
        P_ann = tank_chamber_pressure(-p.A_ann * vpp, p.K_d)
        if flow_control:
            c_s = p.V_s / p.Eb + gas_compliance(x[X_PS], p.sacc_V0, p.sacc_p0, p.acc_kappa)
            q_d = vented_flow(x[X_PS], p.Q_rv_max)
            dx[X_PS] = -q_d / c_s
        else:
            c_b = p.V_node / p.Eb + gas_compliance(x[X_PN], p.acc_V0, p.acc_p0, p.acc_kappa)
            q_d = vented_flow(x[X_PN], p.Q_rv_max)
            dx[X_PN] = -q_d / c_b
    elif flow_control:
        # 6. strategy A
        P_cap = x[X_PCAP]
        P_ann = x[X_PANN]
        P_s = x[X_PS]
        q_cap, q_ann, q_p = edge_flows(x[X_Y], P_s, P_cap, P_ann, p.K_v, p.C_L)
        leak = p.C_i * (P_cap - P_ann)
        dx[X_PCAP] = (q_cap - p.A_cap * vpp - leak) / (V_cap / p.Eb + p.c_port)
        dx[X_PANN] = (q_ann + p.A_ann * vpp + leak) / (V_ann / p.Eb + p.c_port)
        c_s = p.V_s / p.Eb + gas_compliance(P_s, p.sacc_V0, p.sacc_p0, p.acc_kappa)
        q_d = relief_flow(x[X_Z], p.Q_rv_max)
        dx[X_PS] = (p.Q_pump - q_d - q_p) / c_s
        dx[X_Z] = x[X_ZD]
        dx[X_ZD] = relief_accel(x[X_Z], x[X_ZD], P_s, p.P_set - p.Q_pump / p.k_rv, p.k_rv,
                                p.wn_rv, p.xi_rv)
        dx[X_Y] = x[X_YD]
        dx[X_YD] = spool_accel(x[X_Y], x[X_YD], u[U_I], p.wv, p.ev)
    else:
        # 7. strategy B: active chamber + node + accumulator; the other chamber to tank
        P_n = x[X_PN]
        dist = d[D_DIST]
        if dist > 0.5:
            V_act = V_ann
            dV_act = -p.A_ann * vpp
            P_i = tank_chamber_pressure(p.A_cap * vpp, p.K_d)
            P_ann = P_n
            P_cap = P_i
        elif dist < -0.5:
            V_act = V_cap
            dV_act = p.A_cap * vpp
            P_i = tank_chamber_pressure(-p.A_ann * vpp, p.K_d)
            P_cap = P_n
            P_ann = P_i
        else:
            V_act = 0.0
            dV_act = 0.0
            P_i = P_n
            P_cap = tank_chamber_pressure(p.A_cap * vpp, p.K_d)
            P_ann = tank_chamber_pressure(-p.A_ann * vpp, p.K_d)
        c_b = (V_act + p.V_node) / p.Eb + gas_compliance(P_n, p.acc_V0, p.acc_p0, p.acc_kappa)
        q_d = relief_flow(x[X_Z], p.Q_rv_max)
        dx[X_PN] = (p.Q_pump - q_d - p.C_i * (P_n - P_i) - dV_act) / c_b
        dx[X_Z] = x[X_ZD]
        dx[X_ZD] = relief_accel(x[X_Z], x[X_ZD], P_n, u[U_PREF], p.k_rv, p.wn_rv, p.xi_rv)
    F_hyd = p.A_cap * P_cap - p.A_ann * P_ann

    # 4.-5. joint spring and mechanics
    if rigid_j:
        T_cyl = F_hyd * tau
        F_norm = F_hyd
        J_r = p.J_r0 + p.J_cyl * psi * psi + p.m_p * tau * tau
    else:
        F_j = p.k_j * (xk - x[X_XP]) + p.c_j * (tau * wr - x[X_VP])
        dx[X_XP] = x[X_VP]
        dx[X_VP] = (F_hyd + F_j) / p.m_p
        T_cyl = -F_j * tau
        F_norm = F_j
        J_r = p.J_r0 + p.J_cyl * psi * psi
    Ts_r, Tk_r = rig_friction(wr, F_norm, tau, psi, p.mu_s_r, p.mu_k_r, p.r_j_r, p.m_p,
                              p.seal_k, p.seal_s, p.seal_visc, p.w_st, p.v_st)
    Ts_p, Tk_p = yoke_friction_ct(wp, F_pin, cth, tth, p.a_y, p.mu_s_y, p.mu_k_y, p.r_j_y,
                                  p.r_roll, p.sealpn_k, p.sealpn_s, p.w_st, p.v_st)
    J_p = p.J_p0 + p.m_pn * dydth * dydth
    if rigid_c:
        J = J_r + J_p
        T_a = T_cyl + T_pin + T_stop
        if d[D_STUCK_R] > 0.5:
            acc = 0.0
            T_f_r = T_a * Ts_r / max(Ts_r + Ts_p, 1e-12)
        else:
            w_r = 3.0 * p.h * (Ts_r + Ts_p) / J
            T_f_r = slip_torque(wr, Tk_r, smooth, max(w_r, 1e-6))
            T_f = T_f_r + slip_torque(wr, Tk_p, smooth, max(w_r, 1e-6))
            acc = (T_a - T_f) / J
        dx[X_ALPHA] = wr
        dx[X_WR] = acc
        # the meter sits between the shafts: rig-side balance (sec. 8.5)
        M_c = J_r * acc - T_cyl + T_f_r
        aux[A_TA_R] = T_a
        aux[A_TS_R] = Ts_r + Ts_p
        aux[A_TA_P] = 0.0
        aux[A_TS_P] = 0.0
    else:
        M_c = p.k_c * (th - alpha) + p.c_c * (wp - wr)
        T_a_r = T_cyl + M_c
        T_a_p = T_pin - M_c + T_stop
        if d[D_STUCK_R] > 0.5:
            dx[X_ALPHA] = 0.0
            dx[X_WR] = 0.0
        else:
            w_r = 3.0 * p.h * Ts_r / J_r
            dx[X_ALPHA] = wr
            dx[X_WR] = (T_a_r - slip_torque(wr, Tk_r, smooth, max(w_r, 1e-6))) / J_r
        if d[D_STUCK_P] > 0.5:
            dx[X_TH] = 0.0
            dx[X_WP] = 0.0
        else:
            w_p = 3.0 * p.h * Ts_p / J_p
            dx[X_TH] = wp
            dx[X_WP] = (T_a_p - slip_torque(wp, Tk_p, smooth, max(w_p, 1e-6))) / J_p
        aux[A_TA_R] = T_a_r
        aux[A_TS_R] = Ts_r
        aux[A_TA_P] = T_a_p
        aux[A_TS_P] = Ts_p

    # 8. pneumatics
    dx[X_PPN] = chamber_rate(p_pn, x[X_UV], yy, ydot, p.A_pn, p.V_dpn, p.n_pn, p.T0,
                             p.p_sup_abs, P_ATM_PA, p.C_max, p.b_crit)
    dx[X_UV] = (d[D_POS_U] - x[X_UV]) / p.T_v

    aux[A_MC] = M_c
    aux[A_PCAP] = P_cap
    aux[A_PANN] = P_ann
    aux[A_FHYD] = F_hyd
    aux[A_QD] = q_d
    aux[A_ONSTOP] = on_stop


@njit(cache=True, error_model="numpy", _nrt=False)
def stribeck_rate(w: float, w_st: float) -> float:
    """max over v of |d/dv exp(-(v/v_St)^2)| at speed ``w`` per unit speed: 2 r e^{-r^2}/v_St,
    r = w/v_St [1/(rad/s) or 1/(m/s)]; 0 beyond r = 6 (below 1e-14 of its peak)."""
    r = abs(w) / w_st
    if r > 6.0:
        return 0.0
    return 2.0 * r * math.exp(-r * r) / w_st


@njit(cache=True, error_model="numpy", _nrt=False)
def reaches_zero(w: float, acc: float, h: float) -> bool:
    """Whether a shaft decelerating at ``acc`` (the last stage's ω̇) may reach ω = 0 within
    two plant steps: the stick test of sec. 8.3 then needs the fine steps to place the
    event, not just the Stribeck slope."""
    return w * acc < 0.0 and abs(w) < 2.0 * h * abs(acc)


@njit(cache=True, error_model="numpy", _nrt=False)
def fine_count(lam_h: float, n_min: int, n_max: int) -> int:
    """Fine RK4 steps that bring λ h below :data:`LAMBDA_H_FINE` (n_min .. n_max)."""
    if lam_h <= LAMBDA_H_FINE * n_min:
        return n_min
    return min(n_max, math.ceil(lam_h / LAMBDA_H_FINE))


@njit(cache=True, error_model="numpy", _nrt=False)
def fine_steps_rig(x, p, aux, rigid_c: bool, h: float, n_min: int, n_max: int) -> int:
    """Fine steps for the slipping rig shaft (or the one shaft of a rigid coupling).

    The break-away mode of sec. 8.3: where the kinetic friction falls with speed (Stribeck),
    the shaft is locally unstable with λ = |dT_k/dω|/J. Bounded by the static capacity T_s
    (>= T_s - T_k of every element) times the steepest Stribeck rate among the element
    speeds (revolute ω, seals and rod guide v = τ ω, in a rigid coupling also the yoke's
    v = (dy/dθ) ω) over the smallest inertia the shaft can have."""
    w = x[X_WR]
    _, tau, _ = transmission(x[X_ALPHA], p.R, p.xp, p.yc)
    g = max(stribeck_rate(w, p.w_st), abs(tau) * stribeck_rate(tau * w, p.v_st))
    J = p.J_r0
    if rigid_c:
        c = math.cos(x[X_ALPHA])
        dy = p.a_y / (c * c)
        g = max(g, dy * stribeck_rate(dy * w, p.v_st))
        J += p.J_p0 + p.m_pn * p.a_y * p.a_y
    return fine_count(aux[A_TS_R] * g / J * h, n_min, n_max)


@njit(cache=True, error_model="numpy", _nrt=False)
def fine_steps_yoke(x, p, aux, h: float, n_min: int, n_max: int) -> int:
    """Fine steps for the slipping actuator shaft, as :func:`fine_steps_rig` (yoke joints at
    ω, piston seals at v = (dy/dθ) ω; J_p = J_p0 + m_pn (dy/dθ)^2)."""
    w = x[X_WP]
    c = math.cos(x[X_TH])
    dy = p.a_y / (c * c)
    g = max(stribeck_rate(w, p.w_st), dy * stribeck_rate(dy * w, p.v_st))
    J = p.J_p0 + p.m_pn * dy * dy
    return fine_count(aux[A_TS_P] * g / J * h, n_min, n_max)


@njit(cache=True, error_model="numpy", _nrt=False)
def _stick_update(x, d, aux, rigid_c: bool) -> bool:
    """The switch model of sec. 8.3 per shaft DOF; returns True if a flag changed."""
    changed = False
    # rig shaft (or the single shaft when the coupling is rigid)
    w = x[X_WR]
    if d[D_STUCK_R] > 0.5:
        if abs(aux[A_TA_R]) > aux[A_TS_R]:
            d[D_STUCK_R] = 0.0
            changed = True
    elif (w * d[D_PREVW_R] < 0.0 or abs(w) < W_EPS) and abs(aux[A_TA_R]) <= aux[A_TS_R]:
        d[D_STUCK_R] = 1.0
        x[X_WR] = 0.0
        if rigid_c:
            x[X_WP] = 0.0
        changed = True
    if not rigid_c:
        w = x[X_WP]
        if d[D_STUCK_P] > 0.5:
            if abs(aux[A_TA_P]) > aux[A_TS_P]:
                d[D_STUCK_P] = 0.0
                changed = True
        elif (w * d[D_PREVW_P] < 0.0 or abs(w) < W_EPS) and abs(aux[A_TA_P]) <= aux[A_TS_P]:
            d[D_STUCK_P] = 1.0
            x[X_WP] = 0.0
            changed = True
    return changed


@njit(cache=True, error_model="numpy", _nrt=False)
def _distributor(x, d, p, u, h, aux) -> None:
    """4/3 distributor: a new command passes the float centre for the transit time; joining a
    chamber to the node compresses its oil: ΔP_n ≈ -V_act (P_n - P_ch)/(Eb c_B) (sec. 8.2)."""
    if u[U_SAFE] > 0.5:
        d[D_DIST] = 0.0
        d[D_DIST_TGT] = 0.0
        d[D_DIST_T] = 0.0
        return
    tgt = u[U_DIST]
    if tgt != d[D_DIST_TGT]:
        d[D_DIST_TGT] = tgt
        d[D_DIST] = 0.0
        d[D_DIST_T] = p.dist_transit
    if d[D_DIST] != d[D_DIST_TGT]:
        d[D_DIST_T] -= h
        if d[D_DIST_T] <= 0.0:
            d[D_DIST_T] = 0.0
            new = d[D_DIST_TGT]
            if new != 0.0:
                if p.rigid_j > 0.5:
                    l, _, _ = transmission(x[X_ALPHA], p.R, p.xp, p.yc)
                    xpp = l - p.l0
                else:
                    xpp = x[X_XP]
                V_cap, V_ann = volumes(xpp, p.A_cap, p.A_ann, p.V_dead, p.S)
                V_new = V_ann if new > 0.0 else V_cap
                P_ch = aux[A_PANN] if new > 0.0 else aux[A_PCAP]
                P_n = x[X_PN]
                c_node = p.V_node / p.Eb + gas_compliance(P_n, p.acc_V0, p.acc_p0, p.acc_kappa)
                c_ch = V_new / p.Eb
                x[X_PN] = (c_node * P_n + c_ch * P_ch) / (c_node + c_ch)
            d[D_DIST] = new


@njit(cache=True, error_model="numpy", _nrt=False)
def _clamp(x, p, flow_control: bool, safe: bool, aux) -> None:
    """Saturations of sec. 8.4 after each substep."""
    if x[X_Z] <= 0.0:
        x[X_Z] = 0.0
        if x[X_ZD] < 0.0:
            x[X_ZD] = 0.0
    elif x[X_Z] >= p.Q_rv_max:
        x[X_Z] = p.Q_rv_max
        if x[X_ZD] > 0.0:
            x[X_ZD] = 0.0
    if x[X_Y] > 1.0:
        x[X_Y] = 1.0
        if x[X_YD] > 0.0:
            x[X_YD] = 0.0
    elif x[X_Y] < -1.0:
        x[X_Y] = -1.0
        if x[X_YD] < 0.0:
            x[X_YD] = 0.0
    x[X_UV] = min(max(x[X_UV], -1.0), 1.0)
    x[X_PPN] = max(x[X_PPN], P_PN_MIN_ABS)
    x[X_PN] = min(max(x[X_PN], P_CAV_PA), p.P_max)
    x[X_PS] = min(max(x[X_PS], P_CAV_PA), p.P_max)
    if flow_control:
        if safe:
            x[X_PCAP] = aux[A_PCAP]
            x[X_PANN] = aux[A_PANN]
        x[X_PCAP] = min(max(x[X_PCAP], P_CAV_PA), p.P_max)
        x[X_PANN] = min(max(x[X_PANN], P_CAV_PA), p.P_max)


@njit(cache=True, error_model="numpy", _nrt=False)
def plant_advance(x, d, p, u, n_steps, scratch) -> None:
    """Advance the plant ``n_steps`` substeps of ``p.h`` with inputs ``u`` held (ZOH).

    ``scratch`` is a (6, NX) work array (RK4 stages). The positioner PI runs every
    ``p.pos_every`` substeps on the actuator angle, towards ``u[U_THREF]``.
    """
    h = p.h
    flow_control = p.strategy > 0.5
    safe = u[U_SAFE] > 0.5
    rigid_c = p.rigid_c > 0.5
    smooth = p.smooth_friction > 0.5
    k1 = scratch[0]
    k2 = scratch[1]
    k3 = scratch[2]
    k4 = scratch[3]
    xt = scratch[4]
    aux = scratch[5]
    d[D_SAFE] = 1.0 if safe else 0.0
    pos_every = int(p.pos_every)
    for _ in range(n_steps):
        # discrete logic, frozen within the RK stages
        if int(d[D_POS_CNT]) % pos_every == 0:
            th = x[X_ALPHA] if rigid_c else x[X_TH]
            # first-order setpoint filter of the positioner (exact discretisation)
            if d[D_POS_REFINIT] < 0.5:
                d[D_POS_REF] = u[U_THREF]
                d[D_POS_REFINIT] = 1.0
            elif p.T_pos_ref > 0.0:
                d[D_POS_REF] += (u[U_THREF] - d[D_POS_REF]) * (
                    1.0 - math.exp(-pos_every * h / p.T_pos_ref))
            else:
                d[D_POS_REF] = u[U_THREF]
            ucmd, integ = pi_step(d[D_POS_REF] - th, d[D_POS_I], p.Kp_pos, p.Ki_pos,
                                  pos_every * h, p.db_pos)
            d[D_POS_U] = ucmd
            d[D_POS_I] = integ
        d[D_POS_CNT] += 1.0
        _distributor(x, d, p, u, h, aux)
        # Near zero speed the Stribeck slope makes a slipping shaft locally unstable at up to
        # ~8e4 1/s (break-away, sec. 8.3) and the stick test needs the instant ω reaches 0:
        # resolve both with finer RK4 steps (module doc); elsewhere one step of h.
        # (a side without static friction has no Stribeck break-away: no fine steps)
        n_fine = 1
        if not smooth:
            slow = W_FINE * p.w_st
            fric_r = p.mu_s_r > 0.0 or p.seal_s > 0.0 or (
                rigid_c and (p.mu_s_y > 0.0 or p.sealpn_s > 0.0))
            fric_p = p.mu_s_y > 0.0 or p.sealpn_s > 0.0
            n_max = int(p.n_fine_max)
            n_min = int(p.n_fine_min)
            adaptive = p.fine_adaptive > 0.5
            if fric_r and d[D_STUCK_R] < 0.5 and abs(x[X_WR]) < slow:
                if not adaptive or reaches_zero(x[X_WR], k4[X_WR], h):
                    n_fine = n_max
                else:
                    n_fine = fine_steps_rig(x, p, aux, rigid_c, h, n_min, n_max)
            if fric_p and not rigid_c and d[D_STUCK_P] < 0.5 and abs(x[X_WP]) < slow:
                if not adaptive or reaches_zero(x[X_WP], k4[X_WP], h):
                    n_fine = n_max
                else:
                    n_fine = max(n_fine, fine_steps_yoke(x, p, aux, h, n_min, n_max))
        hf = h / n_fine
        d[D_RK_STEPS] += n_fine
        for _f in range(n_fine):
            derivatives(x, p, u, d, k1, aux)
            # the validation variant's smooth friction never sticks
            if not smooth and _stick_update(x, d, aux, rigid_c):
                derivatives(x, p, u, d, k1, aux)
            d[D_PREVW_R] = x[X_WR]
            d[D_PREVW_P] = x[X_WP]
            for i in range(NX):
                xt[i] = x[i] + 0.5 * hf * k1[i]
            derivatives(xt, p, u, d, k2, aux)
            for i in range(NX):
                xt[i] = x[i] + 0.5 * hf * k2[i]
            derivatives(xt, p, u, d, k3, aux)
            for i in range(NX):
                xt[i] = x[i] + hf * k3[i]
            derivatives(xt, p, u, d, k4, aux)
            for i in range(NX):
                x[i] += hf / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            if rigid_c:
                x[X_TH] = x[X_ALPHA]
                x[X_WP] = x[X_WR]
            _clamp(x, p, flow_control, safe, aux)
    # publish the loads of the last evaluation (measurement and diagnostics)
    derivatives(x, p, u, d, k1, aux)
    d[D_TA_R] = aux[A_TA_R]
    d[D_TS_R] = aux[A_TS_R]
    d[D_TA_P] = aux[A_TA_P]
    d[D_TS_P] = aux[A_TS_P]
    d[D_MC] = aux[A_MC]
    d[D_PCAP] = aux[A_PCAP]
    d[D_PANN] = aux[A_PANN]
    d[D_FHYD] = aux[A_FHYD]
    d[D_QD] = aux[A_QD]
    d[D_ONSTOP] = aux[A_ONSTOP]


@njit(cache=True, error_model="numpy", _nrt=False)
def plant_advance_rec(x, d, pa, u, n_steps, scratch) -> None:
    """:func:`plant_advance` with the record as a one-element array (fast to call from
    Python: the simulated rig node calls it every control period)."""
    plant_advance(x, d, pa[0], u, n_steps, scratch)


def new_scratch() -> np.ndarray:
    return np.zeros((6, max(NX, NA)))


def new_discrete() -> np.ndarray:
    return np.zeros(ND)
