"""A run's trace as CSV: one header row ``name [unit]`` per column, then one row per sample.

Numbers are written in the shortest form that reads back to the stored value (float64
channels as Python's ``repr``, float32 channels at float32 precision); NaN as ``nan``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


def header(channels: Sequence[str], units: Mapping[str, str]) -> str:
    """``time_s [s],angle_deg [deg],...`` (a channel without a unit keeps its bare name)."""
    cols = [f"{c} [{units[c]}]" if units.get(c) else c for c in channels]
    return ",".join(cols) + "\r\n"


def _column(a: np.ndarray) -> list[str]:
    if a.dtype == np.float32:
        # numpy's str of a float32 scalar is its shortest exact form
        return [str(v) for v in a]
    return [repr(v) for v in a.astype(np.float64, copy=False).tolist()]


def rows(block: Mapping[str, np.ndarray], channels: Sequence[str]) -> str:
    """The CSV rows of one block of samples (equal-length channels), in ``channels`` order."""
    cols = [_column(np.asarray(block[c])) for c in channels]
    if not cols or not cols[0]:
        return ""
    return "".join(",".join(r) + "\r\n" for r in zip(*cols, strict=True))
