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


@njit(cache=True)
def rng_next(state) -> float:
    """Uniform (0, 1) from the splitmix64 state ``state[0]`` (a uint64 array of length 2)."""
    z = state[0] + np.uint64(0x9E3779B97F4A7C15)
    state[0] = z
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def rng_normal(state) -> float:
    """Standard normal (Box-Muller; the second value is discarded for simplicity)."""
    u1 = rng_next(state)
    u2 = rng_next(state)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def new_rng(seed: int) -> np.ndarray:
    s = np.zeros(2, dtype=np.uint64)
    s[0] = np.uint64((int(seed) * 0x2545F4914F6CDD1D + 0x1234567) & 0xFFFFFFFFFFFFFFFF)
    return s


@njit(cache=True)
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
