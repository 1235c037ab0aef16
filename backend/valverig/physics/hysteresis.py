"""Ramp-loop metrics: dead band plus hysteresis and the dynamic error band.

For a slow loop, the setpoint ramps up from s_lo to s_hi, then back down; x_up(s), x_dn(s)
are the positions against the setpoint on each leg (span = the valve's run, deg):

- dead band plus hysteresis = max over s of |x_dn(s) - x_up(s)|, in % of span, over the
  middle of the loop (the first and last 10 % of its travel are ignored: there the response
  is still leaving or settling at the ends). For a positioner with a dead band DB (total
  width) and a first-order lag τ on a loop at speed v it is DB + 2 v τ;
- dynamic error band = max(e) - min(e) of the error e = x - s over both legs in the same
  middle part, % of span (ISA-75.25.01: the band that contains the response during the
  ramp test, dead band, hysteresis and dynamic lag together).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

EDGE_FRACTION = 0.10


@dataclass(frozen=True)
class LoopMetrics:
    from_deg: float
    to_deg: float
    speed_deg_s: float
    dead_band_hysteresis_pct: float | None
    dynamic_error_band_pct: float | None

    def to_dict(self) -> dict:
        return asdict(self)


def loop_metrics(s_up: np.ndarray, x_up: np.ndarray, s_dn: np.ndarray, x_dn: np.ndarray, *,
                 span_deg: float, speed_deg_s: float = float("nan"),
                 grid_n: int = 400) -> LoopMetrics:
    """Metrics of one up/down loop from the setpoint ``s_*`` and position ``x_*`` [deg] of
    each leg (``s_up`` increasing, ``s_dn`` decreasing in time)."""
    s_up, x_up = np.asarray(s_up, float), np.asarray(x_up, float)
    s_dn, x_dn = np.asarray(s_dn, float), np.asarray(x_dn, float)
    lo = float(min(np.nanmin(s_up), np.nanmin(s_dn)))
    hi = float(max(np.nanmax(s_up), np.nanmax(s_dn)))
    if not hi > lo or len(s_up) < 4 or len(s_dn) < 4:
        return LoopMetrics(lo, hi, speed_deg_s, None, None)
    a = lo + EDGE_FRACTION * (hi - lo)
    b = hi - EDGE_FRACTION * (hi - lo)
    g = np.linspace(a, b, grid_n)
    up = _on_grid(s_up, x_up, g)
    dn = _on_grid(s_dn, x_dn, g)
    hyst = float(np.max(np.abs(dn - up)))
    mu = (s_up >= a) & (s_up <= b)
    md = (s_dn >= a) & (s_dn <= b)
    e = np.concatenate([x_up[mu] - s_up[mu], x_dn[md] - s_dn[md]])
    deb = float(np.ptp(e)) if len(e) else None
    return LoopMetrics(lo, hi, speed_deg_s, 100.0 * hyst / span_deg,
                       None if deb is None else 100.0 * deb / span_deg)


def _on_grid(s: np.ndarray, x: np.ndarray, g: np.ndarray) -> np.ndarray:
    """x(s) on the grid ``g``; ``s`` monotonic in either direction (ties averaged)."""
    order = np.argsort(s, kind="stable")
    ss, xs = s[order], x[order]
    uniq, inv = np.unique(ss, return_inverse=True)
    xm = np.bincount(inv, weights=xs) / np.bincount(inv)
    return np.interp(g, uniq, xm)
