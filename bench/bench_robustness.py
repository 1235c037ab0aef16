"""A ~1000-run robustness batch (Tables IV and V, both strategies, 56 Monte Carlo samples per
row and strategy plus the paired extremes and nominal runs: 998 simulations of the full
model). Goal: under 90 s on this 2-core machine (DESIGN.md sec. 6), peak memory under 2 GB.

    .venv/bin/python bench/bench_robustness.py [SAMPLES]
"""

from __future__ import annotations

import os
import resource
import sys
import time

from _common import peak_rss_mb, write
from valverig.physics.robustness import run_study, total_runs
from valverig.physics.simulate import warm_up


def main() -> None:
    samples = int(sys.argv[1]) if len(sys.argv) > 1 else 56
    warm_up()
    load = os.getloadavg()[0]
    n = total_runs(samples)
    last = [0.0]
    t0 = time.perf_counter()
    ru0 = resource.getrusage(resource.RUSAGE_SELF)

    def progress(done: int, total: int) -> None:
        now = time.perf_counter()
        if now - last[0] > 10 or done == total:
            last[0] = now
            print(f"  {done}/{total} runs, {now - t0:.0f} s", file=sys.stderr)

    study = run_study(samples=samples, seed=1, progress=progress)
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    rss = peak_rss_mb()
    write("robustness", [
        {"figure": f"robustness batch, {n} runs ({samples} samples/row/strategy)",
         "value": f"{wall:.0f} s", "goal": "< 90 s", "met": wall < 90, "wall_s": wall},
        {"figure": "its CPU time, both threads (what two free cores need: half of it)",
         "value": f"{cpu:.0f} s CPU = {cpu / 2:.0f} s on 2 free cores", "goal": "< 90 s",
         "met": cpu / 2 < 90, "cpu_s": cpu},
        {"figure": "load average when the batch started (1 min)",
         "value": f"{load:.2f} on {os.cpu_count()} cores", "goal": "-", "met": True},
        {"figure": "robustness batch peak RSS", "value": f"{rss:.0f} MB", "goal": "< 2048 MB",
         "met": rss < 2048},
        {"figure": "verdicts agreeing with the paper's Tables IV/V",
         "value": f"{study['agreement']['agree']} of {study['agreement']['of']}",
         "goal": "reported", "met": True},
    ])


if __name__ == "__main__":
    main()
