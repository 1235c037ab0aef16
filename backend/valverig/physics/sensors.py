"""Rig sensors: encoder quantisation, torque transducer noise (seeded), pressure transducers.

The noise generator is a splitmix64 stream with Box-Muller, written out so that a run is
bit-for-bit reproducible for a seed in a single call, a batch, or the simulated rig node.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .state import (
    D_MC,
    D_PANN,
    D_PCAP,
    M_ALPHA,
    M_PANN,
    M_PCAP,
    M_PN,
    M_PS,
    M_THETA,
    M_TORQUE,
    X_ALPHA,
    X_PN,
    X_PS,
    X_TH,
)

_MASK = np.uint64(0xFFFFFFFFFFFFFFFF)


@njit(cache=True, error_model="numpy", _nrt=False)
def rng_next(state) -> float:
    """Uniform (0, 1) from the splitmix64 state ``state[0]`` (a uint64 array of length 2)."""
    z = state[0] + np.uint64(0x9E3779B97F4A7C15)
    state[0] = z
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True, error_model="numpy", _nrt=False)
def rng_normal(state) -> float:
    """Standard normal (Box-Muller; the second value is discarded for simplicity)."""
    u1 = rng_next(state)
    u2 = rng_next(state)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def new_rng(seed: int) -> np.ndarray:
    s = np.zeros(2, dtype=np.uint64)
    s[0] = np.uint64((int(seed) * 0x2545F4914F6CDD1D + 0x1234567) & 0xFFFFFFFFFFFFFFFF)
    return s


@njit(cache=True, error_model="numpy", _nrt=False)
def sample(x, d, p, rng, m) -> None:
    """What the rig's I/O measures now: α (encoder), shaft torque M_c (+ noise), pressures."""
    q = p.enc_q
    a = x[X_ALPHA]
    m[M_ALPHA] = q * math.floor(a / q + 0.5) if q > 0.0 else a
    m[M_TORQUE] = d[D_MC] + (p.noise * rng_normal(rng) if p.noise > 0.0 else 0.0)
    m[M_PCAP] = d[D_PCAP]
    m[M_PANN] = d[D_PANN]
    m[M_PS] = x[X_PS]
    m[M_PN] = x[X_PN]
    m[M_THETA] = x[X_TH]


# Resolution of the rig's I/O (value = raw * scale + offset, raw an integer, clipped to the
# range): what crosses the rig's fieldbus. The offline simulator applies the same rounding so
# that a lockstep run over the bus and an offline run see identical numbers; a bus test keeps
# these equal to the signals of rig.dbc.
IO_ANGLE = (1e-4, 0.0, -838.8608, 838.8607)  # valve opening angle [deg]
IO_TORQUE = (0.01, 0.0, -83886.08, 83886.07)  # shaft torque [N·m]
IO_PRESSURE = (0.01, -10.0, -10.0, 645.35)  # gauge pressures [bar]
IO_PREF = (0.01, 0.0, 0.0, 655.35)  # pressure reference [bar]
IO_VALVE = (3.0518509475997192e-05, 0.0, -1.0, 1.0)  # proportional-valve command [1]
IO_SETPOINT = (0.002, -10.0, -10.0, 121.07)  # positioner setpoint [deg]


@njit(cache=True, error_model="numpy", _nrt=False)
def io_round(v: float, scale: float, offset: float, lo: float, hi: float) -> float:
    """One value through the rig I/O: clipped to the range, rounded to the resolution (round
    half to even, as the bus codec does)."""
    if v < lo:
        v = lo
    elif v > hi:
        v = hi
    return np.rint((v - offset) / scale) * scale + offset


@njit(cache=True, error_model="numpy", _nrt=False)
def angle_out_deg(alpha: float, run: float) -> float:
    """Rig angle α [rad] to the valve opening angle at the I/O [deg]."""
    return alpha / (math.pi / 180.0) + 0.5 * run / (math.pi / 180.0)


@njit(cache=True, error_model="numpy", _nrt=False)
def angle_in_rad(deg: float, run: float) -> float:
    """Valve opening angle at the I/O [deg] to the rig angle α [rad]."""
    return (deg - 0.5 * run / (math.pi / 180.0)) * (math.pi / 180.0)


@njit(cache=True, error_model="numpy", _nrt=False)
def io_measurements(m, p) -> None:
    """Apply the I/O resolution to a measurement vector in place (SI units)."""
    sa, oa, la, ha = IO_ANGLE
    m[M_ALPHA] = angle_in_rad(io_round(angle_out_deg(m[M_ALPHA], p.run), sa, oa, la, ha), p.run)
    st, ot, lt, ht = IO_TORQUE
    m[M_TORQUE] = io_round(m[M_TORQUE], st, ot, lt, ht)
    sp, op, lp, hp = IO_PRESSURE
    m[M_PCAP] = io_round(m[M_PCAP] / 1e5, sp, op, lp, hp) * 1e5
    m[M_PANN] = io_round(m[M_PANN] / 1e5, sp, op, lp, hp) * 1e5
    src = m[M_PS] if p.strategy > 0.5 else m[M_PN]
    src = io_round(src / 1e5, sp, op, lp, hp) * 1e5
    m[M_PS] = src
    m[M_PN] = src


@njit(cache=True, error_model="numpy", _nrt=False)
def sample_rec(x, d, pa, rng, m) -> None:
    """:func:`sample` with the record as a one-element array (fast to call from Python)."""
    sample(x, d, pa[0], rng, m)
