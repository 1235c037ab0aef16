"""The real-time loop's period statistics in bounded memory: within a microsecond of the
exact percentiles, exact counts and maxima, however long the run."""

from __future__ import annotations

import numpy as np
import pytest

from valverig.worker.loop_timing import LoopTiming


def _exact(starts: np.ndarray, period_s: float) -> dict:
    per = np.diff(starts)
    err = np.abs(per - period_s)
    return {"p50_ms": np.percentile(per, 50) * 1e3, "p99_ms": np.percentile(per, 99) * 1e3,
            "p999_ms": np.percentile(per, 99.9) * 1e3, "max_ms": per.max() * 1e3,
            "error_p50_ms": np.percentile(err, 50) * 1e3,
            "error_p99_ms": np.percentile(err, 99) * 1e3,
            "error_p999_ms": np.percentile(err, 99.9) * 1e3, "error_max_ms": err.max() * 1e3,
            "overruns": int(np.sum(per > 1.5 * period_s)), "periods": len(per)}


@pytest.mark.parametrize("period_s", [0.002, 0.001])
def test_percentiles_within_a_microsecond_counts_and_maxima_exact(period_s):
    rng = np.random.default_rng(11)
    n = 200_000
    per = period_s + rng.exponential(20e-6, n) * rng.choice([-1, 1], n)
    late = rng.choice(n, 300, replace=False)
    per[late] += rng.uniform(1.2e-3, 30e-3, 300)  # the machine's occasional late wake-ups
    per[17] = 0.25  # beyond the histogram's range: counted, its maximum exact
    per = np.clip(per, 1e-6, None)
    starts = 1000.0 + np.concatenate([[0.0], np.cumsum(per)])
    timing = LoopTiming(period_s)
    for t in starts:
        timing.tick(float(t))
    got, want = timing.stats(), _exact(starts, period_s)
    assert got["periods"] == want["periods"] == n
    assert got["overruns"] == want["overruns"] and got["overruns"] >= 300
    assert got["max_ms"] == pytest.approx(want["max_ms"], abs=1e-9)
    assert got["error_max_ms"] == pytest.approx(want["error_max_ms"], abs=1e-9)
    for k in ("p50_ms", "p99_ms", "p999_ms", "error_p50_ms", "error_p99_ms",
              "error_p999_ms"):
        assert got[k] == pytest.approx(want[k], abs=1e-3), k  # 1 µs
    assert got["period_s"] == period_s


def test_too_few_periods_give_nothing_and_memory_does_not_grow():
    timing = LoopTiming(0.002)
    assert not timing.started and timing.stats() == {}
    timing.tick(0.0)
    timing.tick(0.002)
    assert timing.started and timing.stats() == {}
    size = timing._per.nbytes + timing._err.nbytes
    for k in range(2, 100_000):
        timing.tick(0.002 * k)
    assert timing._per.nbytes + timing._err.nbytes == size == 1_600_000
    assert timing.stats()["error_p99_ms"] < 0.001
