"""Accuracy check of the plant's fine steps through a Stribeck break-away (physics.md sec. 8.3,
8.5): the adaptive scheme (default) against the earlier fixed band (32 fine steps whenever a
slipping shaft is below 10 v_St) and a reference band of 128 fine steps.

Radau cannot follow the stick/slip switch (sec. 8.5), and the stick/slip events amplify any
difference (two schemes part by 5 N·m within 0.05-0.45 s of the first break-away, as the
32- and 128-step bands do themselves), so the check is statistical: for friction x0 / x0.5 /
x1 / x1.5 / x2 on the rig's joints and noise seeds 1-6, the seed means of e_rms (whole run,
opening and closing stroke) of each scheme beside the reference, and the spread of the
earlier scheme against the same reference as the yardstick.
    .venv/bin/python bench/bench_integrator.py [SEEDS]
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from _common import write
from valverig.physics import RigParameters, RunSpec, builtin_profile, simulate_batch
from valverig.physics.record import SimOptions
from valverig.physics.simulate import warm_up

FACTORS = (0.0, 0.5, 1.0, 1.5, 2.0)
SCHEMES = {
    "adaptive (default)": {},
    "band, 32 fine steps (earlier)": {"adaptive_fine_steps": False},
    "band, 128 fine steps (reference)": {"adaptive_fine_steps": False, "fine_steps": 128},
}
RAMP_S = math.pi / 2 / 0.143  # the nominal ramp [s] (physics.md sec. 8.6)
MAX_TORQUE_NM = builtin_profile("paper-nominal").max_torque_nm


def _stroke_errors(res) -> tuple[float, float, float]:
    tr = res.trace
    t = tr["time_s"]
    e = (tr["torque_ref_nm"] - tr["torque_nm"]) / MAX_TORQUE_NM
    t1 = 1.0 + RAMP_S
    t2 = t1 + 2.0
    op = (t > 1.0) & (t < t1)
    cl = (t > t2) & (t < t2 + RAMP_S)
    return (res.metrics.torque_rms_error_pct, 100 * float(np.sqrt(np.mean(e[op] ** 2))),
            100 * float(np.sqrt(np.mean(e[cl] ** 2))))


def main() -> None:
    seeds = range(1, (int(sys.argv[1]) if len(sys.argv) > 1 else 6) + 1)
    warm_up()
    rows = []
    table: dict[tuple[str, str], np.ndarray] = {}
    for strategy in ("pressure_limitation", "flow_control"):
        for name, opts in SCHEMES.items():
            specs = []
            for f in FACTORS:
                rig = RigParameters().model_copy(update={
                    "joint_friction_static": 0.3 * f, "joint_friction_kinetic": 0.15 * f})
                specs += [RunSpec(strategy=strategy, rig=rig,
                                  options=SimOptions(seed=s, **opts)) for s in seeds]
            t0 = time.perf_counter()
            res = simulate_batch(specs, record=True)
            wall = time.perf_counter() - t0
            errs = np.array([_stroke_errors(r) for r in res]).reshape(len(FACTORS), -1, 3)
            table[strategy, name] = errs.mean(axis=1)  # factor x (run, opening, closing)
            print(f"{strategy:<20} {name:<34} {wall:6.1f} s", file=sys.stderr)
        ref = table[strategy, "band, 128 fine steps (reference)"]
        for name in SCHEMES:
            m = table[strategy, name]
            rows.append({
                "figure": f"{strategy}, {name}: e_rms by friction x{'/'.join(map(str, FACTORS))}"
                          f" (mean of {len(seeds)} seeds) [%]",
                "value": " / ".join(f"{v:.2f}" for v in m[:, 0]),
                "goal": "reported", "met": True,
                "opening_pct": m[:, 1].round(3).tolist(), "closing_pct": m[:, 2].round(3).tolist(),
                "max_abs_diff_to_reference_pct": float(np.max(np.abs(m - ref))),
            })
    write("integrator", rows)


if __name__ == "__main__":
    main()
