"""A run's trace as ASAM MDF4 (asammdf): one channel group on a common time base, every
channel with its unit, the run's identity in the file header (author = operator, project,
subject, comment)."""

from __future__ import annotations

import io
from collections.abc import Mapping

import numpy as np
from asammdf import MDF, Signal

from .identity import RunIdentity

MDF_VERSION = "4.10"
TIME = "time_s"


def header_comment(ident: RunIdentity) -> str:
    """Plain-text description of the run for the header's comment."""
    parts = [f"valverig run {ident.run_id} ({ident.status}"
             + (f", verdict {ident.verdict}" if ident.verdict else "") + ")",
             f"device {ident.device_serial} ({ident.device_model})",
             f"profile {ident.profile_label}", f"job {ident.job_label}",
             f"rig {ident.rig}", f"strategy {ident.strategy}",
             f"software {ident.software_version}"]
    if ident.started_at:
        parts.append(f"started {ident.started_at.isoformat()}")
    if ident.abort_reason:
        parts.append(f"abort reason: {ident.abort_reason}")
    return "; ".join(parts)


def trace_mf4(channels: Mapping[str, np.ndarray], units: Mapping[str, str],
              ident: RunIdentity) -> bytes:
    """The MDF4 file's bytes. ``channels`` holds ``time_s`` and the other channels, all of
    one length (the full-resolution trace)."""
    t = np.asarray(channels[TIME], dtype=np.float64)
    mdf = MDF(version=MDF_VERSION)
    try:
        signals = [Signal(samples=np.asarray(v), timestamps=t, name=name,
                          unit=units.get(name, ""), comment=f"{name} [{units.get(name, '')}]")
                   for name, v in channels.items() if name != TIME]
        if signals:
            mdf.append(signals, comment=f"run {ident.run_id} trace", common_timebase=True)
        h = mdf.header
        h.author = ident.operator or ""
        h.department = f"rig {ident.rig}"
        h.project = "valverig"
        h.subject = f"run {ident.run_id}: {ident.device_serial}, {ident.profile_label}"
        h.description = header_comment(ident)
        if ident.started_at is not None:
            h.start_time = ident.started_at
        buf = io.BytesIO()
        mdf.save(buf)
        return buf.getvalue()
    finally:
        mdf.close()
