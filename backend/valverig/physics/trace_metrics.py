"""Test-type metrics from a run's trace, after the run: the one module the offline simulator
(``valverig simulate``) and the control worker both call, on the same trace channels
(``time_s, setpoint_deg, angle_deg, torque_ref_nm, torque_nm, available_torque_nm``) and the
same expanded sequence. Definitions: README.md "Test types and metrics".

- per step (segments of role ``step``): :mod:`valverig.physics.step_response`;
- per ramp loop (two legs of role ``loop``): :mod:`valverig.physics.hysteresis`;
- per stroke (a plain ramp over at least 90 % of the run): stroke time (until within 1 % of
  span of the target), break-away delay (until the valve has moved 0.5 % of span), torque
  tracking error (RMS of (Mref - M)/max Mref, %), torque margin (min over the stroke of
  available actuator torque / emulated torque Mref, where Mref > 1 % of its maximum);
- endurance (two or more open/close cycles): cycles completed, first-to-last drift and the
  least-squares trend per cycle of stroke time and torque margin, with the per-cycle series
  (plotted on the run page).

Flat scalar summaries (criteria can use them) sit at the top level of the result; the
per-item lists under ``steps``, ``loops``, ``strokes`` and ``endurance``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .hysteresis import loop_metrics
from .sequence import HOLD, RAMP, ROLE_LOOP, ROLE_PLAIN, ROLE_STEP, ExpandedSequence
from .step_response import noise_band_deg, step_metrics

STROKE_FRACTION = 0.9
STROKE_TOL_FRACTION = 0.01
BREAKAWAY_FRACTION = 0.005

SCALAR_METRICS = {
    "step_dead_time_max_s": "largest dead time Td of the steps [s]",
    "step_t63_max_s": "largest T63 of the steps [s]",
    "step_t86_max_s": "largest T86 of the steps [s]",
    "step_overshoot_max_pct": "largest overshoot of the steps [% of the realised step]",
    "step_travel_gain_min": "smallest travel gain (realised / commanded step)",
    "step_travel_gain_max": "largest travel gain",
    "step_settling_time_max_s": "longest settling time of the steps [s]",
    "step_time_constant_median_s": "median fitted first-order time constant of the steps [s]",
    "dead_band_hysteresis_pct": "dead band plus hysteresis, largest over the loops [% span]",
    "dynamic_error_band_pct": "dynamic error band, largest over the loops [% span]",
    "stroke_time_max_s": "longest stroke time [s]",
    "break_away_delay_max_s": "longest break-away delay [s]",
    "stroke_torque_error_max_pct": "largest torque RMS error of a stroke [% of max]",
    "torque_margin_min": "smallest actuator torque margin (available / emulated)",
    "cycles_completed": "open/close cycles completed",
    "stroke_time_drift_s": "stroke time, last cycle minus first [s]",
    "torque_margin_drift": "torque margin, last cycle minus first",
}


def _finite(vals) -> list[float]:
    return [float(v) for v in vals if v is not None and math.isfinite(v)]


class _Windows:
    """Index ranges of ``t0 <= t <= t1`` (1 ns tolerance). The trace's time is sorted, so a
    window is a slice found by bisection: an endurance run has thousands of strokes over
    millions of samples, and a boolean mask per stroke would cost O(samples) each (and read
    the whole of a disk-backed trace each time). An unsorted trace falls back to masks."""

    def __init__(self, t: np.ndarray) -> None:
        self.t = t
        self.sorted = len(t) < 2 or bool(np.all(t[1:] >= t[:-1]))

    def __call__(self, t0: float, t1: float) -> slice | np.ndarray:
        if not self.sorted:
            return np.flatnonzero((self.t >= t0 - 1e-9) & (self.t <= t1 + 1e-9))
        lo = int(np.searchsorted(self.t, t0 - 1e-9, side="left"))
        hi = int(np.searchsorted(self.t, t1 + 1e-9, side="right"))
        return slice(lo, max(lo, hi))


def _count(w: slice | np.ndarray) -> int:
    return w.stop - w.start if isinstance(w, slice) else len(w)


def trace_metrics(trace: Mapping[str, np.ndarray], seq: ExpandedSequence) -> dict:
    """Every test-type metric of one run (see the module docstring)."""
    t = np.asarray(trace["time_s"], dtype=float)
    sp = np.asarray(trace["setpoint_deg"], dtype=float)
    x = np.asarray(trace["angle_deg"], dtype=float)
    mref = np.asarray(trace["torque_ref_nm"], dtype=float)
    meas = np.asarray(trace["torque_nm"], dtype=float)
    avail = np.asarray(trace.get("available_torque_nm", np.full(len(t), np.nan)), dtype=float)
    span = seq.run_deg
    roles = seq.roles()
    t_end = float(t[-1]) if len(t) else 0.0
    window = _Windows(t)
    # the profile maximum seen over the run normalises every stroke's error: once, not per
    # stroke
    m_max = float(np.nanmax(mref)) if np.any(np.isfinite(mref)) else math.nan
    steps, loops, strokes = [], [], []
    n = seq.n
    i = 0
    while i < n:
        if seq.t0_s[i] > t_end:
            break
        kind, role = int(seq.kind[i]), int(roles[i])
        if kind == RAMP and role == ROLE_STEP and seq.t1_s[i] == seq.t0_s[i]:
            # the step's window: its settling hold (the next segment)
            t0 = float(seq.t0_s[i])
            t1 = float(seq.t1_s[i + 1]) if i + 1 < n and seq.kind[i + 1] == HOLD else t0
            pre = window(t0 - 1.0, t0 - 1e-6)
            win = window(t0, t1)
            if t1 <= t_end and _count(win) > 4:
                steps.append(step_metrics(
                    t[win], x[win], t_step_s=t0, setpoint_from_deg=float(seq.phi0_deg[i]),
                    commanded_deg=float(seq.phi1_deg[i]), span_deg=span,
                    noise_band_deg=noise_band_deg(x[pre]) if _count(pre) > 2 else 0.0,
                ).to_dict())
        elif kind == RAMP and role == ROLE_LOOP:
            j = i + 1
            while j < n and not (seq.kind[j] == RAMP and roles[j] == ROLE_LOOP):
                j += 1
            if j < n and seq.t1_s[j] <= t_end + 1e-9:
                up, dn = (i, j) if seq.phi1_deg[i] > seq.phi0_deg[i] else (j, i)
                wu = window(seq.t0_s[up], seq.t1_s[up])
                wd = window(seq.t0_s[dn], seq.t1_s[dn])
                speed = abs(seq.phi1_deg[i] - seq.phi0_deg[i]) / max(
                    seq.t1_s[i] - seq.t0_s[i], 1e-12)
                loops.append(loop_metrics(sp[wu], x[wu], sp[wd], x[wd], span_deg=span,
                                          speed_deg_s=float(speed)).to_dict())
            i = j + 1
            continue
        elif (kind == RAMP and role == ROLE_PLAIN
              and abs(seq.phi1_deg[i] - seq.phi0_deg[i]) >= STROKE_FRACTION * span):
            strokes.append(_stroke(window, x, mref, meas, avail, m_max, seq, i, t_end))
        i += 1
    out: dict = {"steps": steps, "loops": loops, "strokes": strokes}
    out.update(_step_summary(steps))
    out["dead_band_hysteresis_pct"] = max(_finite(lp["dead_band_hysteresis_pct"]
                                                  for lp in loops), default=None)
    out["dynamic_error_band_pct"] = max(_finite(lp["dynamic_error_band_pct"] for lp in loops),
                                        default=None)
    out["stroke_time_max_s"] = max(_finite(s["stroke_time_s"] for s in strokes), default=None)
    out["break_away_delay_max_s"] = max(_finite(s["break_away_delay_s"] for s in strokes),
                                        default=None)
    out["stroke_torque_error_max_pct"] = max(
        _finite(s["torque_rms_error_pct"] for s in strokes), default=None)
    out["torque_margin_min"] = min(_finite(s["torque_margin_min"] for s in strokes),
                                   default=None)
    out["endurance"] = _endurance(strokes)
    for k in ("cycles_completed", "stroke_time_drift_s", "torque_margin_drift"):
        out[k] = out["endurance"].get(k) if out["endurance"] else None
    return _json_safe(out)


def _json_safe(v):
    """Plain JSON values: NaN and infinities become None (JSON has no such numbers; a metric
    not measured is null), numpy scalars Python ones (``json`` cannot write a numpy bool)."""
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def _stroke(window: _Windows, x, mref, meas, avail, m_max: float, seq: ExpandedSequence,
            i: int, t_end: float) -> dict:
    t = window.t
    t0, t1 = float(seq.t0_s[i]), float(seq.t1_s[i])
    target, start = float(seq.phi1_deg[i]), float(seq.phi0_deg[i])
    direction = 1 if target > start else -1
    span = seq.run_deg
    # the stroke lasts until the valve reaches the target or the next ramp begins
    nxt = next((k for k in range(i + 1, seq.n) if seq.kind[k] == RAMP), None)
    t_lim = float(seq.t0_s[nxt]) if nxt is not None else t_end
    win = window(t0, t_lim)
    tt, xx = np.asarray(t[win]) - t0, np.asarray(x[win])
    reached = np.flatnonzero(np.abs(xx - target) <= STROKE_TOL_FRACTION * span)
    stroke_time = float(tt[reached[0]]) if len(reached) else None
    moved = np.flatnonzero(np.abs(xx - xx[0]) > BREAKAWAY_FRACTION * span) if len(xx) else []
    breakaway = float(tt[moved[0]]) if len(moved) else None
    ramp = window(t0, t1)
    r_ref, r_meas = np.asarray(mref[ramp]), np.asarray(meas[ramp])
    r_avail, r_x = np.asarray(avail[ramp]), np.asarray(x[ramp])
    err = (r_ref - r_meas) / m_max if m_max > 0 else np.array([])
    rms = float(100.0 * math.sqrt(np.mean(err**2))) if len(err) else None
    ok = np.isfinite(r_avail) & (r_ref > 0.01 * m_max)
    margin = r_avail[ok] / r_ref[ok]
    if len(margin):
        k = int(np.argmin(margin))
        mmin, at = float(margin[k]), float(r_x[ok][k])
    else:
        mmin, at = None, None
    return {"t0_s": t0, "direction": "open" if direction > 0 else "close",
            "stroke_time_s": stroke_time, "break_away_delay_s": breakaway,
            "torque_rms_error_pct": rms, "torque_margin_min": mmin,
            "torque_margin_min_at_deg": at}


def _step_summary(steps: list[dict]) -> dict:
    def mx(key):
        return max(_finite(s[key] for s in steps), default=None)

    gains = _finite(s["travel_gain"] for s in steps)
    taus = _finite(s["time_constant_s"] for s in steps)
    return {
        "step_dead_time_max_s": mx("dead_time_s"), "step_t63_max_s": mx("t63_s"),
        "step_t86_max_s": mx("t86_s"), "step_overshoot_max_pct": mx("overshoot_pct"),
        "step_travel_gain_min": min(gains, default=None),
        "step_travel_gain_max": max(gains, default=None),
        "step_settling_time_max_s": mx("settling_time_s"),
        "step_time_constant_median_s": float(np.median(taus)) if taus else None,
    }


def _trend(y: list[float | None]) -> tuple[float | None, float | None]:
    """(last - first, least-squares slope per cycle) of a per-cycle series."""
    pts = [(k, v) for k, v in enumerate(y) if v is not None and math.isfinite(v)]
    if len(pts) < 2:
        return None, None
    k, v = np.array(pts).T
    return float(v[-1] - v[0]), float(np.polyfit(k, v, 1)[0])


def _endurance(strokes: list[dict]) -> dict:
    opens = [s for s in strokes if s["direction"] == "open"]
    closes = [s for s in strokes if s["direction"] == "close"]
    n = min(len(opens), len(closes))
    if n < 2:
        return {}
    cyc_time = [max(_finite([o["stroke_time_s"], c["stroke_time_s"]]), default=None)
                if o["stroke_time_s"] is not None and c["stroke_time_s"] is not None else None
                for o, c in zip(opens[:n], closes[:n], strict=True)]
    cyc_margin = [min(_finite([o["torque_margin_min"], c["torque_margin_min"]]), default=None)
                  for o, c in zip(opens[:n], closes[:n], strict=True)]
    completed = sum(1 for o, c in zip(opens[:n], closes[:n], strict=True)
                    if o["stroke_time_s"] is not None and c["stroke_time_s"] is not None)
    d_time, s_time = _trend(cyc_time)
    d_margin, s_margin = _trend(cyc_margin)
    return {
        "cycle": list(range(1, n + 1)),
        "open_stroke_time_s": [o["stroke_time_s"] for o in opens[:n]],
        "close_stroke_time_s": [c["stroke_time_s"] for c in closes[:n]],
        "torque_margin_min": cyc_margin,
        "cycles_completed": completed,
        "stroke_time_drift_s": d_time, "stroke_time_trend_s_per_cycle": s_time,
        "torque_margin_drift": d_margin, "torque_margin_trend_per_cycle": s_margin,
    }
