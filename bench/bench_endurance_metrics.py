"""After-run metrics of an endurance job: the time the test-type metrics take on a long
trace, and what the worker holds for them while the run runs.

A synthetic trace of ``--hours`` of open/close cycles at 500 Hz (the six channels the metrics
read; a first-order valve following the setpoint) goes through the worker's metric buffer
(on disk) and :func:`valverig.physics.trace_metrics.trace_metrics`, as a worker does after a
run. Reports the compute time, the buffer's size on disk and the growth of the process's
memory while the trace was buffered and evaluated.

    .venv/bin/python bench/bench_endurance_metrics.py [--hours 8]
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time

import numpy as np
from scipy.signal import lfilter

from _common import write
from valverig.physics.sequence import expand, parse_sequence
from valverig.physics.trace_metrics import trace_metrics
from valverig.worker.metric_buffer import MetricBuffer

RATE_HZ = 500.0
SPAN_DEG = 90.0


def _rss_mb() -> float:
    """Resident anonymous memory (resident minus file-backed pages: the mapped scratch file
    is the page cache's, not the process's)."""
    with open("/proc/self/statm") as f:
        fields = f.read().split()
    return (int(fields[1]) - int(fields[2])) * resource.getpagesize() / 2**20


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=8.0)
    args = ap.parse_args()
    one = expand(parse_sequence([{"type": "stroke"}]), SPAN_DEG).duration_s
    count = max(2, int(args.hours * 3600.0 / one))
    seq = expand(parse_sequence([{"type": "cycles", "count": count}]), SPAN_DEG)
    n = int((seq.duration_s + 2.0) * RATE_HZ)  # the run ends after its last stroke settles
    rss0 = _rss_mb()
    t_fill = time.perf_counter()
    block = int(0.1 * RATE_HZ)
    alpha = 1.0 - np.exp(-1.0 / (RATE_HZ * 0.3))  # a valve with a 0.3 s lag
    lag = ([alpha], [1.0, alpha - 1.0])
    state = np.zeros(1)
    with tempfile.TemporaryDirectory() as scratch, MetricBuffer(6, scratch) as buf:
        for k0 in range(0, n, block):
            t = np.arange(k0, min(n, k0 + block)) / RATE_HZ
            sp = np.asarray(seq.setpoint_deg(t), dtype=float)
            xs, state = lfilter(*lag, sp, zi=state)
            mref = 1500.0 + 30.0 * np.abs(xs - 45.0)
            rows = np.column_stack([t, sp, xs, mref, mref * 0.98, np.full(len(t), 5000.0)])
            buf.append(rows)
        fill_s = time.perf_counter() - t_fill
        rss_filled = _rss_mb()
        disk_mb = buf.disk_bytes / 2**20
        t0 = time.perf_counter()
        cols = buf.array()
        names = ("time_s", "setpoint_deg", "angle_deg", "torque_ref_nm", "torque_nm",
                 "available_torque_nm")
        met = trace_metrics({c: cols[:, j] for j, c in enumerate(names)}, seq)
        dt = time.perf_counter() - t0
        rss_peak = _rss_mb()
        del cols
    cycles = met.get("cycles_completed")
    write("endurance_metrics", [
        {"figure": f"trace metrics of a {args.hours:g} h endurance run ({count} cycles, "
                   f"{n:,} samples at 500 Hz)",
         "value": f"{dt:.1f} s ({cycles} cycles evaluated)", "goal": "reported",
         "met": cycles == count},
        {"figure": "its samples on disk while it ran (metric buffer)",
         "value": f"{disk_mb:.0f} MB", "goal": "reported", "met": True},
        {"figure": "worker memory growth: buffering / evaluating",
         "value": f"+{rss_filled - rss0:.0f} MB / +{rss_peak - rss0:.0f} MB resident "
                  f"(buffering took {fill_s:.0f} s)",
         "goal": "bounded (not the trace's size)",
         "met": rss_peak - rss0 < 0.1 * disk_mb + 50},
    ])


if __name__ == "__main__":
    main()
