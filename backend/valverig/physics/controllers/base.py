"""The controller interface: initial state and one control period for either strategy."""

from __future__ import annotations

import numpy as np
from numba import njit

from ..sequence import HOLD
from ..state import M_ALPHA, M_PN, M_TORQUE
from .common import (
    C_APREV,
    C_DIR,
    C_DIST,
    C_F0,
    C_F1,
    C_INIT,
    C_INT,
    C_MF,
    C_PREF,
    C_PSTAR,
    C_SEGREV,
    NC,
    NO,
    O_DIR,
    O_DIST,
    O_FDES,
    O_I,
    O_MFEED,
    O_MREF,
    O_PREF,
    O_PSTAR,
    filter_torque,
    mref_at,
    speed_estimate,
)
from .flow_control import flow_control_step
from .pressure_limitation import pressure_limitation_step

__all__ = [
    "NC", "NO", "O_DIR", "O_DIST", "O_FDES", "O_I", "O_MFEED", "O_MREF", "O_PREF", "O_PSTAR",
    "controller_init", "controller_step", "mref_at",
]


@njit(cache=True, error_model="numpy", _nrt=False)
def controller_init(cs, m, p, torque0: float) -> None:
    """Shared initial state (sec. 8.6): filter at Mref(0), rates and integrators 0, dir = +1,
    strategy B on the annulus at P* = Pstat."""
    for i in range(cs.shape[0]):
        cs[i] = 0.0
    cs[C_F0] = torque0
    cs[C_F1] = 0.0
    cs[C_MF] = torque0
    cs[C_APREV] = m[M_ALPHA]
    cs[C_DIR] = 1.0
    cs[C_DIST] = 1.0
    cs[C_SEGREV] = -1.0
    cs[C_PSTAR] = m[M_PN]
    cs[C_PREF] = m[M_PN] - p.Q_pump / p.k_rv
    cs[C_INIT] = 1.0


@njit(cache=True, error_model="numpy", _nrt=False)
def controller_step(cs, m, p, prof_a, prof_o, prof_c, seg_idx: int, kind: int, seg_dir: float,
                    next_dir: float, t_in: float, o) -> None:
    """One control period: filter the torque, estimate the speed, run strategy A or B."""
    mf = filter_torque(cs, p, m[M_TORQUE])
    vel = speed_estimate(cs, p, m[M_ALPHA])
    hold = kind == HOLD
    reversal = hold and next_dir != seg_dir
    if not hold and cs[C_DIR] != seg_dir:
        # a reversal hold too short to finish: the new run starts now
        cs[C_DIR] = seg_dir
        cs[C_DIST] = seg_dir
        cs[C_INT] = 0.0
    if p.strategy > 0.5:
        flow_control_step(cs, m, p, mf, vel, prof_a, prof_o, prof_c, seg_idx, hold, reversal,
                          next_dir, t_in, o)
    else:
        pressure_limitation_step(cs, m, p, mf, prof_a, prof_o, prof_c, seg_idx, reversal,
                                 next_dir, t_in, o)
    o[O_DIR] = cs[C_DIR]


def new_controller_state() -> np.ndarray:
    return np.zeros(NC)


def new_outputs() -> np.ndarray:
    return np.zeros(NO)
