"""Validation of the production integrator (physics.md sec. 8.5).

- **Radau variant**: the same model with smooth friction T_k(ω) tanh(ω/ω_r), no noise or
  quantisation, controller outputs computed at t_k and held over each interval, the plant
  integrated once by the production RK4 (0.1 ms) and once by scipy's Radau (rtol 1e-9), both
  restarting each positioner interval (1 ms) from their own state. Strategy B, nominal run.
- **Step halving** of the production model lives in the tests (6 seeds at h and h/2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .controllers.base import controller_init, controller_step
from .plant import _clamp, derivatives, plant_advance
from .positioner import pi_step
from .record import SimOptions
from .sensors import new_rng, sample
from .simulate import RunSpec, initial_state, prepare
from .state import (
    A_MC,
    A_PANN,
    A_PCAP,
    D_MC,
    D_PANN,
    D_PCAP,
    D_POS_CNT,
    D_POS_I,
    D_POS_U,
    D_STUCK_P,
    D_STUCK_R,
    M_TORQUE,
    NM,
    NU,
    NX,
    U_DIST,
    U_PREF,
    U_THREF,
    X_PN,
    X_TH,
)


@dataclass
class ValidationResult:
    time_s: np.ndarray
    meter_torque_rk4_nm: np.ndarray
    meter_torque_radau_nm: np.ndarray
    mfeed_rk4_nm: np.ndarray
    mfeed_radau_nm: np.ndarray
    pn_rk4_bar: np.ndarray
    pn_radau_bar: np.ndarray

    @property
    def max_meter_diff_nm(self) -> float:
        return float(np.max(np.abs(self.meter_torque_rk4_nm - self.meter_torque_radau_nm)))

    @property
    def max_mfeed_diff_nm(self) -> float:
        return float(np.max(np.abs(self.mfeed_rk4_nm - self.mfeed_radau_nm)))

    @property
    def max_pn_diff_bar(self) -> float:
        return float(np.max(np.abs(self.pn_rk4_bar - self.pn_radau_bar)))


class _Track:
    """One trajectory with its own plant and controller state."""

    def __init__(self, prep, radau: bool):
        self.prep = prep
        self.radau = radau
        p = prep.rec
        self.x = np.zeros(NX)
        self.d = np.zeros(24)
        self.cs = np.zeros(20)
        self.o = np.zeros(8)
        self.m = np.zeros(NM)
        self.u = np.zeros(NU)
        self.pending = np.zeros(NU)
        self.scratch = np.zeros((6, 16))
        self.rng = new_rng(1)
        m0 = initial_state(self.x, self.d, p, *prep.prof)
        self.d[D_STUCK_R] = 0.0
        self.d[D_STUCK_P] = 0.0
        self.u[U_THREF] = p["alpha_c"]
        self.u[U_DIST] = 1.0
        self.u[U_PREF] = self.x[X_PN] - p["Q_pump"] / p["k_rv"]
        self._publish()
        sample(self.x, self.d, p, self.rng, self.m)
        self.m[M_TORQUE] = m0
        controller_init(self.cs, self.m, p, m0)
        self.pending[:] = self.u

    def _publish(self) -> None:
        aux = self.scratch[5]
        derivatives(self.x, self.prep.rec, self.u, self.d, self.scratch[0], aux)
        self.d[D_MC] = aux[A_MC]
        self.d[D_PCAP] = aux[A_PCAP]
        self.d[D_PANN] = aux[A_PANN]

    def control(self, t: float, seg: int) -> None:
        prep = self.prep
        kinds, t0s, t1s, a0s, a1s, dirs, ndirs = prep.seg
        sample(self.x, self.d, prep.rec, self.rng, self.m)
        controller_step(self.cs, self.m, prep.rec, *prep.prof, seg, int(kinds[seg]),
                        float(dirs[seg]), float(ndirs[seg]), t - t0s[seg], self.o)
        dur = t1s[seg] - t0s[seg]
        frac = min(max((t - t0s[seg]) / dur, 0.0), 1.0) if dur > 0 else 1.0
        self.u[0:3] = self.pending[0:3]
        self.pending[0], self.pending[1], self.pending[2] = self.o[0], self.o[1], self.o[2]
        self.u[U_THREF] = a0s[seg] + frac * (a1s[seg] - a0s[seg])

    def advance(self, n_steps: int) -> None:
        p = self.prep.rec
        if not self.radau:
            plant_advance(self.x, self.d, p, self.u, n_steps, self.scratch)
            return
        h = float(p["h"])
        ucmd, integ = pi_step(self.u[U_THREF] - self.x[X_TH], self.d[D_POS_I],
                              float(p["Kp_pos"]), float(p["Ki_pos"]), n_steps * h,
                              float(p["db_pos"]))
        self.d[D_POS_U] = ucmd
        self.d[D_POS_I] = integ
        self.d[D_POS_CNT] += n_steps
        dx = np.zeros(NX)
        aux = np.zeros(16)
        u = self.u.copy()

        def f(_t, y):
            derivatives(y, p, u, self.d, dx, aux)
            return dx.copy()

        sol = solve_ivp(f, (0.0, n_steps * h), self.x.copy(), method="Radau", rtol=1e-9,
                        atol=1e-12 * np.maximum(np.abs(self.x), 1.0))
        self.x[:] = sol.y[:, -1]
        _clamp(self.x, p, False, False, aux)
        self._publish()


def radau_validation(t_start_s: float = 1.0, t_end_s: float = 6.0) -> ValidationResult:
    """Strategy B, nominal profile and sequence; compare over [t_start_s, t_end_s]."""
    # both clocks together: the positioner's PI runs at the start of each interval, as the
    # Radau track computes it
    spec = RunSpec(strategy="pressure_limitation",
                   options=SimOptions(noise=False, quantisation=False, smooth_friction=True,
                                      clock_phase=False))
    prep = prepare(spec)
    p = prep.rec
    n_sub = int(p["n_sub"])
    pos_every = int(p["pos_every"])
    tracks = [_Track(prep, radau=False), _Track(prep, radau=True)]
    Tc = float(p["Tc"])
    t1s = prep.seg[2]
    n_ctrl = round(t_end_s / Tc)
    rows = []
    seg = 0
    for k in range(n_ctrl):
        t = k * Tc
        while seg < len(t1s) - 1 and t >= t1s[seg] - 1e-9:
            seg += 1
        for tr in tracks:
            tr.control(t, seg)
            for _ in range(n_sub // pos_every):
                tr.advance(pos_every)
        if t + Tc >= t_start_s:
            rows.append([t + Tc] + [v for tr in tracks for v in
                                    (tr.d[D_MC], tr.cs[14], tr.x[X_PN] / 1e5)])
    a = np.array(rows)
    return ValidationResult(a[:, 0], a[:, 1], a[:, 4], a[:, 2], a[:, 5], a[:, 3], a[:, 6])
