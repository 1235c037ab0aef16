"""PNG of one simulated or measured run: Mref and M against angle for both runs, torque against
time, valve angle and setpoint, controlled pressure and its reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure


def plot_trace(trace: dict[str, np.ndarray], path: str | Path, title: str = "") -> None:
    """Write the four-panel figure; uses matplotlib's object API (no pyplot, no display)."""
    fig = Figure(figsize=(12, 8), dpi=100, layout="constrained")
    axs = fig.subplots(2, 2)
    t = trace["time_s"]
    ang = trace["angle_deg"]
    sp = trace["setpoint_deg"]
    ref = trace["torque_ref_nm"]
    meas = trace["torque_nm"]
    moving = np.r_[False, np.abs(np.diff(sp)) > 1e-9]
    opening = moving & (np.r_[0.0, np.diff(sp)] > 0)
    closing = moving & (np.r_[0.0, np.diff(sp)] < 0)
    ax = axs[0, 0]
    for mask, name, c in ((opening, "opening", "tab:blue"), (closing, "closing", "tab:red")):
        if mask.any():
            ax.plot(ang[mask], ref[mask], color=c, lw=2, alpha=0.5, label=f"Mref {name}")
            ax.plot(ang[mask], meas[mask], color=c, lw=0.8, label=f"M {name}")
    ax.set(xlabel="valve opening angle [deg]", ylabel="resisting torque [N·m]",
           title="torque against angle")
    ax.legend(fontsize=8)
    ax = axs[0, 1]
    ax.plot(t, ref, lw=2, alpha=0.5, label="Mref")
    ax.plot(t, meas, lw=0.8, label="M (measured)")
    ax.set(xlabel="time [s]", ylabel="torque [N·m]", title="torque against time")
    ax.legend(fontsize=8)
    ax = axs[1, 0]
    ax.plot(t, sp, lw=1.5, label="setpoint")
    ax.plot(t, ang, lw=0.8, label="valve angle")
    ax.set(xlabel="time [s]", ylabel="opening angle [deg]", title="angle and setpoint")
    ax.legend(fontsize=8)
    ax = axs[1, 1]
    ax.plot(t, trace["pressure_bar"], lw=0.8, label="controlled chamber")
    pref = trace.get("pressure_ref_bar")
    if pref is not None and np.isfinite(pref).any():
        ax.plot(t, pref, lw=1.2, ls="--", label="Pref (target of P_n)")
    sup = trace.get("supply_pressure_bar")
    if sup is not None and np.isfinite(sup).any():
        ax.plot(t, sup, lw=0.8, label="supply")
    ax.set(xlabel="time [s]", ylabel="pressure [bar]", title="pressure and reference")
    ax.legend(fontsize=8)
    for a in axs.flat:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.savefig(str(path), format="png")
