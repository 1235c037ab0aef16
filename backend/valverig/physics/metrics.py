"""Run metrics (physics.md sec. 8.6), streamed inside the simulation loop and finished here.

- torque tracking error e = (Mref - Mfeed)/max(Mref) over the moving phases (ramps): RMS and
  peak, in % of the profile maximum, and the RMS in N·m;
- stroke times: from the start of each ramp of the setpoint until the valve is within 1 % of
  span of the ramp's target;
- final position error: |setpoint - valve angle| at the end of the sequence [deg];
- overshoot: the largest excursion past a ramp's target, in the direction of travel [deg];
- peak pressure of the controlled chamber [bar]; time on the actuator's travel stops during
  the ramps [s];
- stable: the run did not diverge and the peak error stayed below 100 % of max torque.

Every field is a plain Python value (``float``, ``bool``, ``list``; a figure that is not a
finite number is ``None``), so :meth:`RunMetrics.to_dict` is JSON as it stands: the CLI prints
it and the worker stores it (a numpy bool or a NaN would break ``json.dumps`` or a
PostgreSQL JSON column).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .sequence import RAMP, ExpandedSequence
from .units import BAR

MT_SUM_E2, MT_N, MT_EMAX, MT_STOP_T, MT_PEAK_P, MT_FINAL_ERR, MT_OVERSHOOT, MT_STABLE = range(8)
MT_MMAX, MT_STEPS, MT_NX = 8, 9, 10
NMT = 12


@dataclass(frozen=True)
class RunMetrics:
    torque_rms_error_nm: float
    torque_rms_error_pct: float
    torque_peak_error_pct: float
    stroke_times_s: list[float | None]
    final_position_error_deg: float
    overshoot_deg: float
    peak_pressure_bar: float
    stable: bool
    time_on_stops_s: float

    def to_dict(self) -> dict:
        """The metrics as plain JSON values: ``float``/``bool``/``list``, ``None`` for a figure
        that is not a finite number (a diverged run's error)."""
        return {k: _plain(v) for k, v in asdict(self).items()}


def _plain(v):
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    return v


def metrics_from_arrays(mt: np.ndarray, strokes: np.ndarray, seq: ExpandedSequence) -> RunMetrics:
    n = max(float(mt[MT_N]), 1.0)
    e_rms = math.sqrt(float(mt[MT_SUM_E2]) / n)
    e_max = float(mt[MT_EMAX])
    # plain Python bool (a numpy comparison would give numpy.bool_, which json cannot write)
    stable = bool(mt[MT_STABLE] > 0.5 and e_max < 1.0 and math.isfinite(e_rms))
    ramps = np.flatnonzero((seq.kind == RAMP) & (seq.t1_s > seq.t0_s))  # steps are no strokes
    stroke_list: list[float | None] = [
        None if not np.isfinite(strokes[i]) else float(strokes[i]) for i in ramps
    ]
    return RunMetrics(
        torque_rms_error_nm=float(e_rms * mt[MT_MMAX]),
        torque_rms_error_pct=float(100.0 * e_rms),
        torque_peak_error_pct=float(100.0 * e_max),
        stroke_times_s=stroke_list,
        final_position_error_deg=float(mt[MT_FINAL_ERR]),
        overshoot_deg=float(max(mt[MT_OVERSHOOT], 0.0)),
        peak_pressure_bar=float(mt[MT_PEAK_P] / BAR),
        stable=stable,
        time_on_stops_s=float(mt[MT_STOP_T]),
    )
