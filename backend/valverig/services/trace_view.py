"""A run's trace as the API plots it: a time window of the channels asked for, at full
resolution when it is small enough, else min/max-decimated so that no peak is lost
(:mod:`valverig.reports.decimate`). The samples come from :mod:`valverig.db.rundata`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sqlalchemy.orm import Session

from valverig.db import rundata
from valverig.db.errors import InvalidError
from valverig.errors import Issue
from valverig.reports.decimate import minmax_decimate


@dataclass(frozen=True)
class TraceWindow:
    channels: dict[str, np.ndarray]
    units: dict[str, str]
    decimated: bool
    samples: int  # in the window, at full resolution
    t0_s: float | None
    t1_s: float | None


def trace_window(session: Session, run_id: int, *, channels: list[str] | None,
                 max_points: int, t0_s: float | None = None, t1_s: float | None = None
                 ) -> TraceWindow:
    """A window of the trace for plotting: at full resolution when it holds at most
    ``max_points`` samples, else min/max-decimated (:mod:`valverig.reports.decimate`)."""
    if t0_s is not None and t1_s is not None and t1_s < t0_s:
        raise InvalidError([Issue(("t1_s",), f"t1_s ({t1_s}) is before t0_s ({t0_s})")],
                           where="query")
    info = rundata.trace_info(session, run_id)
    names = rundata.pick_channels(info, channels)
    data = (rundata.read_window(session, run_id, channels=names, t0_s=t0_s, t1_s=t1_s)
            if names else {})
    n = len(data[rundata.TIME]) if data else 0
    out, decimated = minmax_decimate(data, max_points) if data else ({}, False)
    return TraceWindow(channels=out, units={c: info.units.get(c, "") for c in names},
                       decimated=decimated, samples=n,
                       t0_s=float(data[rundata.TIME][0]) if n else None,
                       t1_s=float(data[rundata.TIME][-1]) if n else None)
