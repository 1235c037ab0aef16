"""Min/max-preserving decimation of a trace for plotting.

The samples are split into equal-count buckets; each bucket gives two points, and every
channel contributes its minimum and its maximum to them in their time order (the earlier of
the two first). ``time_s`` is treated the same way, so, being increasing, it gives each
bucket's first and last time. A one-sample spike in any channel therefore survives, placed
within its bucket's time span; at most ``max_points`` points come out.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


def minmax_decimate(channels: Mapping[str, np.ndarray], max_points: int
                    ) -> tuple[dict[str, np.ndarray], bool]:
    """(the decimated channels, whether they were decimated); unchanged when the channels
    hold at most ``max_points`` samples. ``max_points`` >= 2."""
    if max_points < 2:
        raise ValueError(f"max_points must be at least 2, got {max_points}")
    arrays = {k: np.asarray(v) for k, v in channels.items()}
    n = len(next(iter(arrays.values()))) if arrays else 0
    if n <= max_points:
        return arrays, False
    n_buckets = max_points // 2
    size = -(-n // n_buckets)  # ceil: equal-count buckets, the last one maybe shorter
    n_buckets = -(-n // size)
    pad = n_buckets * size - n
    out: dict[str, np.ndarray] = {}
    for name, a in arrays.items():
        # edge padding repeats the last value, so argmin/argmax (first occurrence) still
        # point at real samples
        grid = (np.pad(a, (0, pad), mode="edge") if pad else a).reshape(n_buckets, size)
        i_min = np.argmin(grid, axis=1)
        i_max = np.argmax(grid, axis=1)
        first = np.minimum(i_min, i_max)
        second = np.maximum(i_min, i_max)
        rows = np.arange(n_buckets)
        pair = np.empty((n_buckets, 2), dtype=a.dtype)
        pair[:, 0] = grid[rows, first]
        pair[:, 1] = grid[rows, second]
        out[name] = pair.reshape(-1)
    return out, True
