"""Period statistics of the real-time loop, in bounded memory.

The loop used to keep every period's start time in a list to compute percentiles at the end:
32 bytes a period, 1.4 GB a day at 500 Hz for an endurance job. The periods and their
errors now go into histograms of 1 µs bins (up to 100 ms; longer periods count in the last
bin, the maximum is kept exactly), so the memory is fixed (1.6 MB) and the percentiles are
within half a microsecond of the exact ones. Counts, overruns and maxima are exact.
"""

from __future__ import annotations

import numpy as np

BIN_S = 1e-6
RANGE_S = 0.1
_NBINS = round(RANGE_S / BIN_S)


class LoopTiming:
    """Feed :meth:`tick` with the monotonic time each period starts."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._last: float | None = None
        self._per = np.zeros(_NBINS, dtype=np.int64)
        self._err = np.zeros(_NBINS, dtype=np.int64)
        self.periods = 0
        self.overruns = 0
        self.max_s = 0.0
        self.max_err_s = 0.0

    @property
    def started(self) -> bool:
        return self._last is not None

    def pause(self) -> None:
        """The loop stops (an operator prompt): the next tick starts a new period count, so
        the pause is not an overrun."""
        self._last = None

    def tick(self, t: float) -> None:
        last, self._last = self._last, t
        if last is None:
            return
        per = t - last
        err = abs(per - self.period_s)
        self._per[min(int(per / BIN_S), _NBINS - 1) if per > 0.0 else 0] += 1
        self._err[min(int(err / BIN_S), _NBINS - 1)] += 1
        self.periods += 1
        if per > 1.5 * self.period_s:
            self.overruns += 1
        if per > self.max_s:
            self.max_s = per
        if err > self.max_err_s:
            self.max_err_s = err

    @staticmethod
    def _percentile(hist: np.ndarray, q: float) -> float:
        """The q-th percentile (as numpy's default, the order statistic at q/100 (n - 1)),
        at the centre of its bin."""
        n = int(hist.sum())
        rank = q / 100.0 * (n - 1)
        k = int(np.searchsorted(np.cumsum(hist), int(rank) + 1))
        return (k + 0.5) * BIN_S

    def stats(self) -> dict:
        """The loop's statistics (empty below two periods), in the keys runs store."""
        if self.periods < 2:
            return {}
        pc = self._percentile
        return {
            "period_s": self.period_s, "periods": self.periods,
            "p50_ms": pc(self._per, 50) * 1e3, "p99_ms": pc(self._per, 99) * 1e3,
            "p999_ms": pc(self._per, 99.9) * 1e3, "max_ms": self.max_s * 1e3,
            "error_p50_ms": pc(self._err, 50) * 1e3, "error_p99_ms": pc(self._err, 99) * 1e3,
            "error_p999_ms": pc(self._err, 99.9) * 1e3, "error_max_ms": self.max_err_s * 1e3,
            "overruns": self.overruns,
        }
