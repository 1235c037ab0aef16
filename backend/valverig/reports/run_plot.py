"""PNG of one simulated or measured run, drawn so that an engineer can read it:

- torque against angle: Mref and the measured resisting torque of each run (magnitudes, as the
  paper's Fig. 3 and 12 draw them);
- torque against time: what the torque transducer reads, signed (+ in the opening direction),
  beside the signed reference. The controller's Mfeed = dir · M_meas (physics.md sec. 4.1) is a
  magnitude whose sign flips when dir does, which at a reversal would draw a spike that no
  transducer ever saw; the transducer reading is dir · Mfeed again. Reversals are marked where
  the controller's direction changes;
- valve angle and setpoint, with the holds shaded and the actuator's travel-stop contact;
- the controlled pressure beside P* (its target, Pstat + Psl clipped to the floor and the
  limit) and, when the offset is known, the relief valve's own reference Pref = P* - Q_pump/k.

:func:`trace_figure` builds the figure (matplotlib's object API: no pyplot, no display) so a
test can read what is drawn; :func:`plot_trace` writes it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

TRANSDUCER_LABEL = "shaft torque (transducer, + opening)"
SIGNED_REF_LABEL = "±Mref (signed by the run direction)"
PSTAR_LABEL = "P* (target of P_n)"
PREF_LABEL = "Pref = P* - Q_pump/k (relief reference)"
KPOS_LABEL = "K_pos"


def _spans(mask: np.ndarray, t: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) times of the runs of True in ``mask``."""
    if not mask.any():
        return []
    m = np.r_[False, mask, False].astype(int)
    edges = np.flatnonzero(np.diff(m))
    out = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        out.append((float(t[a]), float(t[min(b, len(t) - 1)])))
    return out


def _direction(trace: dict[str, np.ndarray]) -> np.ndarray | None:
    """The controller's run direction per sample: the offline simulator records it; for a
    measured trace it is the sign of the setpoint's last motion (a reversal then shows where
    the setpoint turns, not where the controller switched)."""
    d = trace.get("direction")
    if d is not None and np.isfinite(d).all():
        return np.asarray(d, dtype=float)
    sp = trace.get("setpoint_deg")
    if sp is None:
        return None
    step = np.r_[0.0, np.diff(sp)]
    out = np.ones(len(sp))
    last = 1.0
    for i, s in enumerate(step):
        if abs(s) > 1e-9:
            last = 1.0 if s > 0 else -1.0
        out[i] = last
    return out


def shaft_torque_nm(trace: dict[str, np.ndarray]) -> np.ndarray:
    """What the torque transducer reads, signed (+ opening): dir · Mfeed."""
    d = _direction(trace)
    meas = np.asarray(trace["torque_nm"], dtype=float)
    return meas if d is None else d * meas


def _shade(ax: Axes, trace: dict[str, np.ndarray], holds: list, stops: list) -> None:
    for i, (a, b) in enumerate(holds):
        ax.axvspan(a, b, color="0.85", alpha=0.5, lw=0, label="hold" if i == 0 else None)
    for i, (a, b) in enumerate(stops):
        ax.axvspan(a, b, color="tab:orange", alpha=0.25, lw=0,
                   label="actuator on its travel stop" if i == 0 else None)


def trace_figure(trace: dict[str, np.ndarray], title: str = "",
                 relief_offset_bar: float | None = None) -> Figure:
    """The four-panel figure of one run (module docstring). ``relief_offset_bar`` is
    Q_pump/k of strategy B's rig, to draw the relief valve's reference Pref beside P*."""
    fig = Figure(figsize=(13, 8.5), dpi=100, layout="constrained")
    axs = fig.subplots(2, 2)
    t = np.asarray(trace["time_s"], dtype=float)
    ang = trace["angle_deg"]
    sp = np.asarray(trace["setpoint_deg"], dtype=float)
    ref = np.asarray(trace["torque_ref_nm"], dtype=float)
    meas = np.asarray(trace["torque_nm"], dtype=float)
    dsp = np.r_[0.0, np.diff(sp)]
    moving = np.abs(dsp) > 1e-9
    holds = _spans(~moving, t)
    on_stop = trace.get("on_stop")
    stops = _spans(np.nan_to_num(np.asarray(on_stop, dtype=float)) > 0.5, t) \
        if on_stop is not None else []
    direction = _direction(trace)

    ax = axs[0, 0]
    for mask, name, c in ((moving & (dsp > 0), "opening", "tab:blue"),
                          (moving & (dsp < 0), "closing", "tab:red")):
        if mask.any():
            ax.plot(ang[mask], ref[mask], color=c, lw=2, alpha=0.5, label=f"Mref {name}")
            ax.plot(ang[mask], meas[mask], color=c, lw=0.8, label=f"M {name} (resisting)")
    ax.set(xlabel="valve opening angle [deg]", ylabel="resisting torque [N·m]",
           title="resisting torque against angle (ramps)")
    ax.legend(fontsize=8)

    ax = axs[0, 1]
    _shade(ax, trace, holds, stops)
    if direction is not None:
        ax.plot(t, direction * ref, lw=2, alpha=0.5, label=SIGNED_REF_LABEL)
        ax.plot(t, direction * meas, lw=0.8, label=TRANSDUCER_LABEL)
        flips = np.flatnonzero(np.diff(direction) != 0) + 1
        for j, i in enumerate(flips):
            ax.axvline(t[i], color="k", ls=":", lw=1,
                       label="reversal (controller's direction)" if j == 0 else None)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="time [s]", ylabel="torque [N·m]", title="shaft torque against time")
    ax.legend(fontsize=8)

    ax = axs[1, 0]
    _shade(ax, trace, holds, stops)
    ax.plot(t, sp, lw=1.5, label="setpoint")
    ax.plot(t, ang, lw=0.8, label="valve angle")
    act = trace.get("actuator_angle_deg")
    if act is not None and np.isfinite(act).any():
        ax.plot(t, act, lw=0.6, ls="--", label="actuator shaft angle")
    ax.set(xlabel="time [s]", ylabel="opening angle [deg]", title="angle and setpoint")
    ax.legend(fontsize=8)

    ax = axs[1, 1]
    _shade(ax, trace, holds, stops)
    ax.plot(t, trace["pressure_bar"], lw=0.8, label="controlled chamber P_n")
    pstar = trace.get("pressure_ref_bar")
    if pstar is not None and np.isfinite(pstar).any():
        ax.plot(t, pstar, lw=1.2, ls="--", label=PSTAR_LABEL)
        if relief_offset_bar is not None:
            ax.plot(t, np.maximum(np.asarray(pstar) - relief_offset_bar, 0.0), lw=0.8, ls=":",
                    label=PREF_LABEL)
    sup = trace.get("supply_pressure_bar")
    if sup is not None and np.isfinite(sup).any():
        ax.plot(t, sup, lw=0.8, label="supply P_s")
        for key, name in (("pressure_cap_bar", "cap"), ("pressure_annulus_bar", "annulus")):
            if key in trace and np.isfinite(trace[key]).any():
                ax.plot(t, trace[key], lw=0.6, label=f"{name} chamber")
    ax.set(xlabel="time [s]", ylabel="pressure [bar]", title="pressures")
    ax.legend(fontsize=8)
    for a in axs.flat:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig


def plot_trace(trace: dict[str, np.ndarray], path: str | Path, title: str = "",
               relief_offset_bar: float | None = None) -> None:
    """Write :func:`trace_figure` as a PNG."""
    trace_figure(trace, title, relief_offset_bar).savefig(str(path), format="png")
