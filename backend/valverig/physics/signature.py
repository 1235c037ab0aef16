"""Signature deviation: how far a run's torque-against-angle signature lies from its job's
golden run (issue 17, item 5).

Each stroke direction is compared on its own, opening (setpoint increasing) with opening,
closing (setpoint decreasing) with closing; samples where the setpoint holds still are no
stroke. Both runs' samples of a direction are averaged per angle bin of width ``bin_deg``
(a curve that is well defined even where the angle went back and forth within a stroke, and
that averages the measurement noise out: a signature is the systematic curve). In each bin
k that both runs' strokes of direction d reach, the run's mean torque is compared with the
golden curve, linearly interpolated, at the run's mean angle in that bin::

    e_k = M_k - M_gold,d(phi_k)
    signature_deviation_pct = 100 * sqrt(mean_k e_k^2) / M_max

with phi_k and M_k the run's mean opening angle [deg] and measured resisting torque [N·m]
in bin k, M_max the profile's maximum torque [N·m]; the mean runs over the common bins of
both strokes (each angle counts once however long the valve stayed there). A bin only one
of the runs reaches does not count: only the overlap does. Samples with a non-finite angle,
torque or setpoint are left out. No overlap at all gives no number but a reason.

The same trace gives exactly 0; a constant torque offset of x % of M_max gives x.

Pure numerics: the caller reads the traces (the worker, from the database).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

DEFAULT_BIN_DEG = 0.5
OPEN, CLOSE = "open", "close"


def stroke_direction(setpoint_deg: np.ndarray) -> np.ndarray:
    """Per sample: +1 while the setpoint increases (opening), -1 while it decreases
    (closing), 0 while it holds (or is not finite). The first sample takes the second's."""
    sp = np.asarray(setpoint_deg, dtype=float)
    out = np.zeros(len(sp), dtype=np.int8)
    if len(sp) < 2:
        return out
    d = np.diff(sp)
    s = np.where(np.isfinite(d), np.sign(d), 0.0).astype(np.int8)
    out[1:] = s
    out[0] = s[0]
    return out


@dataclass(frozen=True)
class ReferenceCurve:
    """One stroke direction of a run binned by angle: the bins that hold samples (their
    index on the grid ``k = floor(phi / bin_deg)``), the mean angle and mean torque in
    each."""

    bins: np.ndarray  # int64, increasing
    angle_deg: np.ndarray  # strictly increasing (each mean lies inside its bin)
    torque_nm: np.ndarray

    @property
    def empty(self) -> bool:
        return len(self.bins) == 0

    def at(self, angle_deg: np.ndarray) -> np.ndarray:
        """The curve's torque at ``angle_deg``: linear between bin means, and beyond the
        first and last mean (at most a bin away, for a covered angle) along the end
        segments."""
        x, y = self.angle_deg, self.torque_nm
        a = np.asarray(angle_deg, dtype=float)
        out = np.interp(a, x, y)
        if len(x) >= 2:
            lo, hi = a < x[0], a > x[-1]
            out[lo] = y[0] + (a[lo] - x[0]) * (y[1] - y[0]) / (x[1] - x[0])
            out[hi] = y[-1] + (a[hi] - x[-1]) * (y[-1] - y[-2]) / (x[-1] - x[-2])
        return out


def _curve(angle: np.ndarray, torque: np.ndarray, bin_deg: float) -> ReferenceCurve:
    if not len(angle):
        return ReferenceCurve(np.empty(0, np.int64), np.empty(0), np.empty(0))
    k = np.floor(angle / bin_deg).astype(np.int64)
    bins, inv, counts = np.unique(k, return_inverse=True, return_counts=True)
    mean_a = np.bincount(inv, weights=angle) / counts
    mean_m = np.bincount(inv, weights=torque) / counts
    return ReferenceCurve(bins, mean_a, mean_m)


def _finite_strokes(angle_deg, torque_nm, setpoint_deg):
    a = np.asarray(angle_deg, dtype=float)
    m = np.asarray(torque_nm, dtype=float)
    sp = np.asarray(setpoint_deg, dtype=float)
    if not (len(a) == len(m) == len(sp)):
        raise ValueError(f"angle_deg, torque_nm and setpoint_deg must have one length, got "
                         f"{len(a)}, {len(m)} and {len(sp)}")
    d = stroke_direction(sp)
    ok = np.isfinite(a) & np.isfinite(m) & np.isfinite(sp)
    return a, m, d, ok


@dataclass(frozen=True)
class GoldenSignature:
    """The golden run's reference curves, one per stroke direction."""

    opening: ReferenceCurve
    closing: ReferenceCurve
    bin_deg: float = DEFAULT_BIN_DEG

    def curve(self, direction: int) -> ReferenceCurve:
        return self.opening if direction > 0 else self.closing


def golden_signature(angle_deg, torque_nm, setpoint_deg, *,
                     bin_deg: float = DEFAULT_BIN_DEG) -> GoldenSignature:
    """The golden run's curves from its trace channels ``angle_deg``, ``torque_nm`` and
    ``setpoint_deg`` (equal lengths, NaNs allowed)."""
    if not (bin_deg > 0 and math.isfinite(bin_deg)):
        raise ValueError(f"bin_deg must be a positive number, got {bin_deg}")
    a, m, d, ok = _finite_strokes(angle_deg, torque_nm, setpoint_deg)
    up, dn = ok & (d > 0), ok & (d < 0)
    return GoldenSignature(_curve(a[up], m[up], bin_deg), _curve(a[dn], m[dn], bin_deg),
                           bin_deg)


@dataclass(frozen=True)
class SignatureDeviation:
    """The result: the combined figure and each direction's (None where not measured),
    the angle bins compared, and why there is no figure (None when there is one)."""

    deviation_pct: float | None
    opening_pct: float | None
    closing_pct: float | None
    bins: int
    reason: str | None = None

    def to_dict(self) -> dict:
        return {"deviation_pct": self.deviation_pct, "opening_pct": self.opening_pct,
                "closing_pct": self.closing_pct, "bins": self.bins,
                "reason": self.reason}


def _rms_pct(e: np.ndarray, m_max: float) -> float | None:
    return float(100.0 * math.sqrt(float(np.mean(e * e))) / m_max) if len(e) else None


def signature_deviation(golden: GoldenSignature, angle_deg, torque_nm, setpoint_deg, *,
                        max_torque_nm: float) -> SignatureDeviation:
    """The run's deviation from ``golden`` (module docstring), in % of ``max_torque_nm``."""
    if not (math.isfinite(max_torque_nm) and max_torque_nm > 0):
        return SignatureDeviation(None, None, None, 0, "the profile's maximum torque is not "
                                  f"a positive number ({max_torque_nm})")
    if golden.opening.empty and golden.closing.empty:
        return SignatureDeviation(None, None, None, 0, "the golden run has no stroke (its "
                                  "setpoint never moved, or its trace holds no numbers)")
    a, m, d, ok = _finite_strokes(angle_deg, torque_nm, setpoint_deg)
    errors: dict[int, np.ndarray] = {}
    for direction in (1, -1):
        ref = golden.curve(direction)
        sel = ok & (d == direction)
        run = _curve(a[sel], m[sel], golden.bin_deg)
        common = np.isin(run.bins, ref.bins)
        errors[direction] = (run.torque_nm[common] - ref.at(run.angle_deg[common])
                             if not ref.empty else np.empty(0))
    both = np.concatenate([errors[1], errors[-1]])
    if not len(both):
        return SignatureDeviation(None, None, None, 0, "no stroke of this run overlaps the "
                                  "golden run's strokes in angle and direction")
    return SignatureDeviation(_rms_pct(both, max_torque_nm),
                              _rms_pct(errors[1], max_torque_nm),
                              _rms_pct(errors[-1], max_torque_nm), len(both))


@dataclass(frozen=True)
class GoldenRun:
    """The golden run a run is compared with: its id and its curves, or (``signature``
    None) why they could not be had (``run_id`` None: the job had no golden run)."""

    run_id: int | None
    signature: GoldenSignature | None
    unavailable: str | None = None


def deviation_metrics(golden: GoldenRun, trace: Mapping[str, np.ndarray], *,
                      max_torque_nm: float) -> dict:
    """The run's metrics ``signature_deviation_pct`` (a number, or None) and
    ``signature_deviation`` (the details: golden run, each direction, angle bins compared, and
    the reason when there is no number)."""
    if golden.signature is None:
        res = SignatureDeviation(None, None, None, 0,
                                 golden.unavailable or "the golden run's trace is unavailable")
    else:
        res = signature_deviation(golden.signature, trace["angle_deg"], trace["torque_nm"],
                                  trace["setpoint_deg"], max_torque_nm=max_torque_nm)
    bin_deg = golden.signature.bin_deg if golden.signature is not None else None
    return {"signature_deviation_pct": res.deviation_pct,
            "signature_deviation": {"golden_run_id": golden.run_id, **res.to_dict(),
                                    "bin_deg": bin_deg}}
