"""The paper's Fig. 12 and Fig. 13 from the full model: the torque the rig emulates for rig
joint friction x0 / x1 / x2 and for the scaled profiles, and the pressure that compensates the
rig's friction.

The rig is a brake (physics.md sec. 2.3): its joint and seal friction resist the motion beside
the hydraulic torque, so the chamber needs less pressure, by

    ΔP_f(α) = T_f,rig(α) / (τ(α) A),   T_f,rig = μk r_j |F| w(α) + τ F_seal,k,  |F| ≈ Mref/τ

(sec. 8.3, kinetic values at the nominal speed; A the active chamber). The paper's point
(Fig. 13): this is a small part of the actuator pressure, which is why friction hardly moves
the tracking. The simulated ΔP is P(x0) - P(xf) at the same angle, binned; beside it the
quasi-static estimate above. Pure numerics; the figure is :mod:`valverig.reports.friction_plot`.
"""

from __future__ import annotations

import math

import numpy as np

from .default_actuator import default_positioner
from .kinematics import opening_to_alpha_rad, psi_rate, tau_m
from .parameters import RigParameters
from .profiles import TorqueProfile, builtin_profile, pressure_needs
from .record import SimOptions
from .simulate import RunSpec, SimResult, simulate_batch
from .units import BAR

FACTORS = (0.0, 1.0, 2.0)
PROFILES = ("table1-min", "paper-nominal", "table1-max")
BIN_DEG = 2.0


def _rig(rig: RigParameters, factor: float) -> RigParameters:
    return rig.model_copy(update={"joint_friction_static": rig.joint_friction_static * factor,
                                  "joint_friction_kinetic": rig.joint_friction_kinetic * factor})


def _ramps(res: SimResult) -> dict[str, np.ndarray]:
    tr = res.trace or {}
    sp = np.asarray(tr["setpoint_deg"])
    dsp = np.r_[0.0, np.diff(sp)]
    return {"opening": dsp > 1e-9, "closing": dsp < -1e-9}


def _binned(angle: np.ndarray, value: np.ndarray, run_deg: float) -> tuple[np.ndarray, ...]:
    edges = np.arange(0.0, run_deg + BIN_DEG, BIN_DEG)
    idx = np.digitize(angle, edges) - 1
    centres, means = [], []
    for i in range(len(edges) - 1):
        m = idx == i
        if m.any():
            centres.append(0.5 * (edges[i] + edges[i + 1]))
            means.append(float(np.mean(value[m])))
    return np.array(centres), np.array(means)


def quasi_static_compensation_bar(profile: TorqueProfile, rig: RigParameters, direction: int,
                                  angle_deg: np.ndarray) -> np.ndarray:
    """ΔP_f [bar] of the module doc at the opening angles ``angle_deg`` on one run."""
    alpha = opening_to_alpha_rad(angle_deg, profile.run_deg)
    R, xp, yc = rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m
    tau = tau_m(alpha, R, xp, yc)
    w = 1.0 + np.abs(psi_rate(alpha, R, xp, yc) - 1.0) + np.abs(psi_rate(alpha, R, xp, yc))
    M = profile.torque_nm(angle_deg, direction)
    t_f = rig.joint_friction_kinetic * rig.joint_radius_m * M / tau * w \
        + tau * rig.seal_friction_kinetic_n
    A = rig.annulus_area_m2 if direction > 0 else rig.cap_area_m2
    return t_f / (tau * A) / BAR


def friction_study(strategy: str = "pressure_limitation", seed: int = 1,
                   factors: tuple[float, ...] = FACTORS,
                   profiles: tuple[str, ...] = PROFILES) -> dict:
    """Fig. 12 / Fig. 13 data: nominal runs with the rig's joint friction x ``factors``, the
    scaled ``profiles`` at x1 (on the 400-bar rig where the profile needs it, sec. 8.6), and
    the friction-compensating pressure. JSON-serialisable (lists of floats)."""
    nominal = builtin_profile("paper-nominal")
    rig0 = RigParameters()
    specs = [RunSpec(strategy=strategy, profile=nominal, rig=_rig(rig0, f),
                     positioner=default_positioner(nominal, rig0),
                     options=SimOptions(seed=seed)) for f in factors]
    for name in profiles:
        prof = builtin_profile(name)
        need = max(n.pressure_bar for n in pressure_needs(prof, rig0))
        rig = rig0 if need <= rig0.pressure_limit_bar else rig0.model_copy(update={
            "pressure_limit_bar": 400.0, "supply_set_bar": 400.0})
        specs.append(RunSpec(strategy=strategy, profile=prof, rig=rig,
                             positioner=default_positioner(prof, rig),
                             options=SimOptions(seed=seed)))
    results = simulate_batch(specs, record=True)
    out: dict = {"strategy": strategy, "seed": seed, "friction": [], "profiles": []}
    run_deg = nominal.run_deg
    p_by_factor: dict[float, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for f, res in zip(factors, results[:len(factors)], strict=True):
        tr = res.trace or {}
        entry = {"factor": f, "torque_rms_error_pct": res.metrics.torque_rms_error_pct}
        p_by_factor[f] = {}
        for run, mask in _ramps(res).items():
            ang = np.asarray(tr["angle_deg"])[mask]
            entry[run] = {"angle_deg": ang.tolist(),
                          "torque_ref_nm": np.asarray(tr["torque_ref_nm"])[mask].tolist(),
                          "torque_nm": np.asarray(tr["torque_nm"])[mask].tolist(),
                          "pressure_bar": np.asarray(tr["pressure_bar"])[mask].tolist()}
            p_by_factor[f][run] = _binned(ang, np.asarray(tr["pressure_bar"])[mask], run_deg)
        out["friction"].append(entry)
    for name, res in zip(profiles, results[len(factors):], strict=True):
        tr = res.trace or {}
        entry = {"profile": name, "max_torque_nm": res.spec.profile.max_torque_nm,
                 "torque_rms_error_pct": res.metrics.torque_rms_error_pct}
        for run, mask in _ramps(res).items():
            entry[run] = {"angle_deg": np.asarray(tr["angle_deg"])[mask].tolist(),
                          "torque_ref_nm": np.asarray(tr["torque_ref_nm"])[mask].tolist(),
                          "torque_nm": np.asarray(tr["torque_nm"])[mask].tolist()}
        out["profiles"].append(entry)
    # the pressure the rig's friction saves: P(x0) - P(xf), binned by angle, beside ΔP_f
    comp = []
    base = min(factors)
    for f in factors:
        if f == base:
            continue
        for run, d in (("opening", 1), ("closing", -1)):
            c0, p0 = p_by_factor[base][run]
            c1, p1 = p_by_factor[f][run]
            centres = np.intersect1d(c0, c1)
            dp = p0[np.isin(c0, centres)] - p1[np.isin(c1, centres)]
            est = quasi_static_compensation_bar(nominal, _rig(rig0, f), d, centres) \
                - quasi_static_compensation_bar(nominal, _rig(rig0, base), d, centres)
            p_mean = float(np.mean(p0[np.isin(c0, centres)]))
            comp.append({"factor": f, "run": run, "angle_deg": centres.tolist(),
                         "simulated_bar": dp.tolist(), "quasi_static_bar": est.tolist(),
                         "mean_simulated_bar": float(np.mean(dp)),
                         "mean_quasi_static_bar": float(np.mean(est)),
                         "mean_pressure_bar": p_mean,
                         "share_of_pressure_pct": 100.0 * float(np.mean(dp)) / p_mean
                         if p_mean > 0 else math.nan})
    out["compensation"] = comp
    return out
