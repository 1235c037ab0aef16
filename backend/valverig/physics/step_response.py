"""Step-response metrics of a positioner (ISA-75.25.01 terms), from sampled arrays.

For one step commanded at t = t_step from x0 (the position at the step) towards x_cmd, on a
trace (t, x) that ends when the next step begins; span = the valve's run [deg]:

- realised step R = x_final - x0, x_final the mean position over the last 10 % of the window;
- travel gain = R / (x_cmd - x0_setpoint), the commanded step;
- dead time Td: time from the step until |x - x0| first exceeds the noise band plus 0.1 %
  of span (noise band: the peak-to-peak position noise before the step, half of it);
- T63, T86: time from the step until x first reaches 63.2 % / 86.5 % of R;
- overshoot: the largest excursion past x_final in the direction of the step, % of |R|;
- settling time: from the step until x stays within ±max(2 % of |R|, 0.1 % of span) of
  x_final;
- time constant τ and fitted dead time: least-squares fit (scipy ``curve_fit``) of the
  first-order-plus-dead-time model x = x0 + R (1 - exp(-(t - Td)/τ)) for t > Td. For a
  first-order lag T86 - T63 = τ exactly; the fit uses the whole response.

All times in s, positions in deg. Pure numerics: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import curve_fit

MOVE_THRESHOLD_FRACTION = 0.001  # Td: 0.1 % of span beyond the noise band
SETTLE_BAND_FRACTION = 0.02  # settling: within 2 % of the realised step


@dataclass(frozen=True)
class StepMetrics:
    t_step_s: float
    from_deg: float
    commanded_deg: float
    commanded_step_pct: float  # % of span, signed
    realised_step_pct: float  # % of span, signed
    travel_gain: float | None
    dead_time_s: float | None
    t63_s: float | None
    t86_s: float | None
    overshoot_pct: float | None
    settling_time_s: float | None
    time_constant_s: float | None
    fitted_dead_time_s: float | None
    window_s: float = math.nan  # length of the measured window (the settling hold)

    def to_dict(self) -> dict:
        return asdict(self)


def _first_time(tt: np.ndarray, cond: np.ndarray) -> float | None:
    idx = np.flatnonzero(cond)
    return float(tt[idx[0]]) if len(idx) else None


def _fopdt(t, td, tau, r):
    return r * (1.0 - np.exp(-np.clip(t - td, 0.0, None) / tau))


def fit_first_order(tt: np.ndarray, dx: np.ndarray, r: float) -> tuple[float, float] | None:
    """(τ, Td) of x - x0 = R (1 - e^{-(t - Td)/τ}) fitted to ``dx`` over ``tt`` [s]."""
    if len(tt) < 8 or r == 0.0 or not np.all(np.isfinite(dx)):
        return None
    i63 = np.flatnonzero(dx / r >= 0.632)
    tau0 = max(float(tt[i63[0]]) if len(i63) else float(tt[-1]) / 3.0, 1e-3)
    try:
        popt, _ = curve_fit(_fopdt, tt, dx, p0=(0.0, tau0, r),
                            bounds=([0.0, 1e-4, -np.inf], [float(tt[-1]), 1e4, np.inf]),
                            maxfev=5000)
    except (RuntimeError, ValueError):
        return None
    return float(popt[1]), float(popt[0])


def step_metrics(t_s: np.ndarray, x_deg: np.ndarray, *, t_step_s: float, setpoint_from_deg: float,
                 commanded_deg: float, span_deg: float, noise_band_deg: float = 0.0
                 ) -> StepMetrics:
    """Metrics of one step; ``t_s``/``x_deg`` cover the step's window (from the step to the
    end of its settling hold)."""
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x_deg, dtype=float)
    sel = t >= t_step_s - 1e-9
    tt = t[sel] - t_step_s
    xx = x[sel]
    cmd = commanded_deg - setpoint_from_deg
    window = float(tt[-1]) if len(tt) else 0.0
    none = StepMetrics(t_step_s, setpoint_from_deg, commanded_deg, 100.0 * cmd / span_deg,
                       math.nan, None, None, None, None, None, None, None, None, window)
    if len(xx) < 4 or not np.all(np.isfinite(xx)):
        return none
    x0 = float(xx[0])
    n_tail = max(1, len(xx) // 10)
    x_final = float(np.mean(xx[-n_tail:]))
    r = x_final - x0
    dx = xx - x0
    gain = r / cmd if cmd != 0 else None
    threshold = 0.5 * noise_band_deg + MOVE_THRESHOLD_FRACTION * span_deg
    td = _first_time(tt, np.abs(dx) > threshold)
    moved = abs(r) > threshold
    if not moved:
        return StepMetrics(t_step_s, setpoint_from_deg, commanded_deg, 100.0 * cmd / span_deg,
                           100.0 * r / span_deg, gain, None, None, None, None, None, None, None,
                           window)
    frac = dx / r
    t63 = _first_time(tt, frac >= 0.632)
    t86 = _first_time(tt, frac >= 0.865)
    over = float(max(0.0, np.max(frac) - 1.0) * 100.0)
    band = max(SETTLE_BAND_FRACTION * abs(r), MOVE_THRESHOLD_FRACTION * span_deg)
    outside = np.flatnonzero(np.abs(xx - x_final) > band)
    settle = float(tt[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(tt) else (
        0.0 if not len(outside) else None)
    fit = fit_first_order(tt, dx, r)
    return StepMetrics(
        t_step_s, setpoint_from_deg, commanded_deg, 100.0 * cmd / span_deg,
        100.0 * r / span_deg, gain, td, t63, t86, over, settle,
        None if fit is None else fit[0], None if fit is None else fit[1], window)


def noise_band_deg(x_deg: np.ndarray) -> float:
    """Peak-to-peak of the position about its linear trend (the noise band before a step)."""
    x = np.asarray(x_deg, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) < 3:
        return 0.0
    k = np.arange(len(x))
    trend = np.polyval(np.polyfit(k, x, 1), k)
    return float(np.ptp(x - trend))
