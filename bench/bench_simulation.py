"""Speed of one nominal open+close run of the full model (24.97 s simulated, RK4 at 0.1 ms,
compiled plant and controllers), after warm-up, on one core. Goal: >= 150x real time
(DESIGN.md sec. 6). Also the same run with the earlier fine-step scheme (a fixed band of 32
fine steps below 10 v_St), which gives the numbers of the code before the adaptive scheme
bit for bit (tests/physics/test_integrator.py), and the CPU time of the run's thread, which
another process on the machine cannot inflate as it does the wall time.

    .venv/bin/python bench/bench_simulation.py
"""

from __future__ import annotations

import os
import statistics
import time

from _common import peak_rss_mb, write
from valverig.physics import RunSpec, simulate
from valverig.physics.record import SimOptions
from valverig.physics.simulate import warm_up

GOAL_X = 150.0


def _time(spec: RunSpec, n: int = 5) -> tuple[float, float, float]:
    walls, cpus = [], []
    sim = 0.0
    for _ in range(n):
        c0 = time.thread_time()
        r = simulate(spec, record=True)
        cpus.append(time.thread_time() - c0)
        walls.append(r.wall_s)
        sim = r.simulated_s
    return statistics.median(walls), statistics.median(cpus), sim


def main() -> None:
    t0 = time.perf_counter()
    warm_up()
    startup = time.perf_counter() - t0
    load = os.getloadavg()[0]
    rows = []
    for strategy in ("pressure_limitation", "flow_control"):
        for label, opts in (("", SimOptions()),
                            (", earlier fine-step scheme",
                             SimOptions(adaptive_fine_steps=False))):
            w, c, sim = _time(RunSpec(strategy=strategy, options=opts))
            rows.append({"figure": f"single nominal run, {strategy}{label} (median of 5)",
                         "value": f"{w:.3f} s = {sim / w:.0f}x real time (CPU {sim / c:.0f}x)",
                         "goal": f">= {GOAL_X:.0f}x" if not label else "reported",
                         "met": sim / w >= GOAL_X if not label else True,
                         "wall_s": w, "cpu_s": c, "simulated_s": sim})
    rows.append({"figure": "start-up (import, compile or load the cache)",
                 "value": f"{startup:.1f} s", "goal": "-", "met": True})
    rows.append({"figure": "load average when the runs started (1 min)",
                 "value": f"{load:.2f} on {os.cpu_count()} cores", "goal": "-", "met": True})
    rows.append({"figure": "peak RSS of the simulation process", "value": f"{peak_rss_mb():.0f} MB",
                 "goal": "-", "met": True})
    write("simulation", rows)


if __name__ == "__main__":
    main()
