"""Run data schemas: a trace window for plotting."""

from __future__ import annotations

from pydantic import BaseModel, Field


class TraceWindow(BaseModel):
    channels: dict[str, list[float | None]] = Field(
        description="time_s first, then the channels asked for; NaN is null")
    units: dict[str, str] = Field(description="the unit of each channel")
    decimated: bool = Field(description="min/max-decimated (more samples than max_points)")
    t0_s: float | None = Field(description="time of the first sample in the window")
    t1_s: float | None = Field(description="time of the last sample in the window")
    samples: int = Field(description="samples in the window at full resolution")
