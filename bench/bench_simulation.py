"""Speed of one nominal open+close run of the full model (24.97 s simulated, RK4 at 0.1 ms,
compiled plant and controllers), after warm-up, on one core. Goal: >= 50x real time.

    .venv/bin/python bench/bench_simulation.py
"""

from __future__ import annotations

import statistics
import time

from _common import peak_rss_mb, write
from valverig.physics import RunSpec, simulate
from valverig.physics.simulate import warm_up


def main() -> None:
    t0 = time.perf_counter()
    warm_up()
    startup = time.perf_counter() - t0
    rows = []
    for strategy in ("pressure_limitation", "flow_control"):
        walls = []
        for seed in range(1, 6):
            r = simulate(RunSpec(strategy=strategy), record=True)
            walls.append(r.wall_s)
            sim = r.simulated_s
            _ = seed
        w = statistics.median(walls)
        rows.append({"figure": f"single nominal run, {strategy} (median of 5)",
                     "value": f"{w:.3f} s = {sim / w:.0f}x real time", "goal": ">= 50x",
                     "met": sim / w >= 50, "wall_s": w, "simulated_s": sim})
    rows.append({"figure": "start-up (import, compile or load the cache)",
                 "value": f"{startup:.1f} s", "goal": "-", "met": True})
    rows.append({"figure": "peak RSS of the simulation process", "value": f"{peak_rss_mb():.0f} MB",
                 "goal": "-", "met": True})
    write("simulation", rows)


if __name__ == "__main__":
    main()
