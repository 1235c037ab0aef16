"""The Fig. 12 / Fig. 13-style figure of :func:`valverig.physics.friction_study.friction_study`:
the emulated torque for rig joint friction x0 / x1 / x2 and for the scaled profiles (Fig. 12),
the chamber pressure of those runs (Fig. 13) and the pressure that compensates the rig's
friction, simulated beside its quasi-static estimate."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

COLORS = ("tab:green", "tab:blue", "tab:red", "tab:purple")


def friction_figure(study: dict) -> Figure:
    """Four panels (module doc); matplotlib's object API, for a test to read what is drawn."""
    fig = Figure(figsize=(14, 9), dpi=100, layout="constrained")
    (ax1, ax2), (ax3, ax4) = fig.subplots(2, 2)
    for i, e in enumerate(study["friction"]):
        c = COLORS[i % len(COLORS)]
        for run, ls in (("opening", "-"), ("closing", "--")):
            r = e[run]
            if i == 0:
                ax1.plot(r["angle_deg"], r["torque_ref_nm"], color="k", lw=2, alpha=0.3, ls=ls,
                         label=f"Mref {run}")
            ax1.plot(r["angle_deg"], r["torque_nm"], color=c, lw=0.7, ls=ls,
                     label=f"M, friction x{e['factor']:g} {run} "
                           f"(e_rms {e['torque_rms_error_pct']:.2f} %)" if run == "opening"
                     else None)
            ax3.plot(r["angle_deg"], r["pressure_bar"], color=c, lw=0.7, ls=ls,
                     label=f"friction x{e['factor']:g}, {'annulus' if run == 'opening' else 'cap'}")
    ax1.set(xlabel="valve opening angle [deg]", ylabel="resisting torque [N·m]",
            title="Fig. 12: nominal profile, rig joint friction x0 / x1 / x2")
    ax3.set(xlabel="valve opening angle [deg]", ylabel="chamber pressure [bar]",
            title="Fig. 13: pressure of the active chamber")
    for i, e in enumerate(study["profiles"]):
        c = COLORS[i % len(COLORS)]
        m = e["max_torque_nm"]
        for run, ls in (("opening", "-"), ("closing", "--")):
            r = e[run]
            ax2.plot(r["angle_deg"], np.asarray(r["torque_ref_nm"]) / m, color=c, lw=2,
                     alpha=0.3, ls=ls)
            ax2.plot(r["angle_deg"], np.asarray(r["torque_nm"]) / m, color=c, lw=0.7, ls=ls,
                     label=f"{e['profile']} (max {m:g} N·m, e_rms "
                           f"{e['torque_rms_error_pct']:.2f} %)" if run == "opening" else None)
    ax2.set(xlabel="valve opening angle [deg]", ylabel="M / max Mref [-]",
            title="Fig. 12: scaled profiles (thick: Mref), friction x1")
    for i, cmp in enumerate(study["compensation"]):
        c = COLORS[(i // 2 + 1) % len(COLORS)]
        ls = "-" if cmp["run"] == "opening" else "--"
        ax4.plot(cmp["angle_deg"], cmp["simulated_bar"], color=c, ls=ls, lw=0.8,
                 label=f"x{cmp['factor']:g} {cmp['run']}: simulated, mean "
                       f"{cmp['mean_simulated_bar']:.2f} bar "
                       f"({cmp['share_of_pressure_pct']:.1f} % of P)")
        ax4.plot(cmp["angle_deg"], cmp["quasi_static_bar"], color=c, ls=ls, lw=2, alpha=0.35,
                 label=f"x{cmp['factor']:g} {cmp['run']}: quasi-static T_f/(τA), mean "
                       f"{cmp['mean_quasi_static_bar']:.2f} bar")
    ax4.axhline(0.0, color="k", lw=0.5)
    ax4.set(xlabel="valve opening angle [deg]", ylabel="P(x0) - P(x f) [bar]",
            title="pressure that compensates the rig's joint friction")
    for a in (ax1, ax2, ax3, ax4):
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(f"rig friction and scaled profiles, {study['strategy']}, seed {study['seed']}")
    return fig


def plot_friction(study: dict, path: str | Path) -> None:
    """Write :func:`friction_figure` as a PNG."""
    friction_figure(study).savefig(str(path), format="png")
