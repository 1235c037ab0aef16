"""A run's trace as CSV: one header row ``name [unit]`` per column, then one row per sample.

Numbers are written in the shortest form that reads back to the stored value (float64
channels as Python's ``repr``, float32 channels at float32 precision); NaN as ``nan``.

A channel that the rig never measured in this run (every sample NaN) is **omitted**, not
written as a column of ``nan``: strategy B has no supply pressure of its own (the supply
circuit is strategy A's), so its ``supply_pressure_bar`` column is left out of a strategy-B
trace, and the header lists only channels with data (:func:`measured`). ``time_s`` is
always written. A NaN among measured samples (one lost sample) stays ``nan`` in its row.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

TIME = "time_s"


def measured(channels: Sequence[str], blocks: Iterable[Mapping[str, np.ndarray]]) -> list[str]:
    """``channels`` (in their order) without those that hold no number in any block; the
    time always stays. Reads the blocks once, and stops as soon as every channel has a
    number."""
    missing = {c for c in channels if c != TIME}
    for block in blocks:
        if not missing:
            break
        for c in list(missing):
            v = block.get(c)
            if v is not None and len(v) and not np.isnan(np.asarray(v, dtype=np.float64)).all():
                missing.discard(c)
    return [c for c in channels if c not in missing]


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
