"""How valid the measurement behind a verdict is (issue 18): ``valid``, ``degraded`` or
``invalid``, with its reasons in words.

A verdict says whether the device met its criteria; validity says whether the rig measured
it as it should have: the control loop's timing (real time only: a lockstep run advances
the simulated rig one period per command, so wall-clock timing cannot spoil it), samples
lost or late on the bus, the sensors' calibration when the run was queued, and values
pinned at the end of their CAN signal's range (saturation: the true value is unknown). The
limits are the rig's (``PUT /rigs/{name} {validity_limits}``), copied into each run's
snapshot when it is queued, so a run is judged by the limits it was queued under.
Criteria and verdicts are not changed by it: a degraded PASS stays a PASS, said with its
validity ("PASS — degraded: ...").
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Validity = Literal["valid", "degraded", "invalid"]
Policy = Literal["degraded", "invalid"]
_ORDER = {"valid": 0, "degraded": 1, "invalid": 2}


class ValidityLimits(BaseModel):
    """A rig's limits; each pair: above the first the run is degraded, above the second
    invalid."""

    model_config = ConfigDict(extra="forbid")

    overrun_fraction_degraded: float = Field(
        0.001, ge=0.0, le=1.0, description="periods longer than 1.5 × the control period, "
        "as a fraction of all (real time)")
    overrun_fraction_invalid: float = Field(0.05, ge=0.0, le=1.0)
    worst_period_degraded_ms: float = Field(
        20.0, gt=0.0, le=10_000.0, description="the longest control period (real time)")
    worst_period_invalid_ms: float = Field(150.0, gt=0.0, le=10_000.0)
    period_error_p99_degraded_ms: float = Field(
        0.5, gt=0.0, le=10_000.0, description="99th percentile of |period - control "
        "period| (real time)")
    period_error_p99_invalid_ms: float = Field(5.0, gt=0.0, le=10_000.0)
    lost_sample_fraction_degraded: float = Field(
        0.001, ge=0.0, le=1.0, description="periods that found no new sample or whose "
        "samples were lost on the bus, as a fraction of all")
    lost_sample_fraction_invalid: float = Field(0.02, ge=0.0, le=1.0)
    saturated_sample_fraction_degraded: float = Field(
        0.0, ge=0.0, le=1.0, description="samples of a measured channel at the end of its "
        "CAN signal's range (0: any such sample degrades the run)")
    saturated_sample_fraction_invalid: float = Field(0.01, ge=0.0, le=1.0)
    calibration_missing: Policy = Field(
        "degraded", description="the lab's policy for a run queued with a sensor that has "
        "no calibration record")
    calibration_expired: Policy = Field(
        "degraded", description="the lab's policy for a run queued with an expired "
        "sensor calibration")

    @model_validator(mode="after")
    def _ordered(self) -> ValidityLimits:
        for lo, hi in (("overrun_fraction_degraded", "overrun_fraction_invalid"),
                       ("worst_period_degraded_ms", "worst_period_invalid_ms"),
                       ("period_error_p99_degraded_ms", "period_error_p99_invalid_ms"),
                       ("lost_sample_fraction_degraded", "lost_sample_fraction_invalid"),
                       ("saturated_sample_fraction_degraded",
                        "saturated_sample_fraction_invalid")):
            if getattr(self, lo) > getattr(self, hi):
                raise ValueError(f"{lo} ({getattr(self, lo)}) is above {hi} "
                                 f"({getattr(self, hi)})")
        return self


def _pct(x: float) -> str:
    return f"{100.0 * x:.2g} %"


def judge(loop_stats: Mapping[str, Any] | None, calibration: Mapping[str, Any] | None,
          limits: ValidityLimits | None = None, *, simulated_rig: bool = False
          ) -> tuple[Validity, list[str]]:
    """The run's validity and its reasons (worst first). ``loop_stats`` as runs store them
    (``runs.loop_timing``: the loop's period statistics, ``pacing``, ``link``,
    ``saturated``, ``samples``); ``calibration`` the snapshot's calibration state, which a
    simulated rig does not need (its sensors are models, exact by construction)."""
    lim = limits or ValidityLimits()
    found: list[tuple[Validity, str]] = []

    def grade(value: float, degraded: float, invalid: float, text: str,
              strict_zero: bool = False) -> None:
        if value > invalid:
            found.append(("invalid", text))
        elif value > degraded or (strict_zero and degraded == 0.0 and value > 0.0):
            found.append(("degraded", text))

    st = dict(loop_stats or {})
    periods = int(st.get("periods") or 0)
    realtime = st.get("pacing", "realtime") == "realtime"
    if realtime and periods > 0:
        overruns = int(st.get("overruns") or 0)
        frac = overruns / periods
        grade(frac, lim.overrun_fraction_degraded, lim.overrun_fraction_invalid,
              f"{overruns} control-loop overruns ({_pct(frac)} of {periods} periods)")
        worst = float(st.get("max_ms") or 0.0)
        grade(worst, lim.worst_period_degraded_ms, lim.worst_period_invalid_ms,
              f"worst control period {worst:.1f} ms")
        p99 = float(st.get("error_p99_ms") or 0.0)
        grade(p99, lim.period_error_p99_degraded_ms, lim.period_error_p99_invalid_ms,
              f"p99 period error {p99:.2f} ms")
    link = st.get("link") or {}
    lost = int(link.get("late_samples") or 0) + int(link.get("jumped_samples") or 0)
    base = max(periods, int(st.get("samples") or 0), 1)
    if lost:
        frac = lost / base
        grade(frac, lim.lost_sample_fraction_degraded, lim.lost_sample_fraction_invalid,
              f"{lost} samples lost or late ({_pct(frac)})")
    samples = int(st.get("samples") or 0)
    for channel, n in sorted((st.get("saturated") or {}).items()):
        if n and samples:
            frac = int(n) / samples
            grade(frac, lim.saturated_sample_fraction_degraded,
                  lim.saturated_sample_fraction_invalid,
                  f"{channel} saturated in {int(n)} samples ({_pct(frac)}): at the end of "
                  "its CAN signal's range", strict_zero=True)
    cal = {} if simulated_rig else dict(calibration or {})
    state = cal.get("state")
    if state in ("none", "incomplete"):
        missing = ", ".join(cal.get("missing_sensors") or []) or "some sensors"
        found.append((lim.calibration_missing, f"no calibration record for {missing}"
                      if state == "incomplete" else "no sensor calibration records"))
    if state == "expired" or cal.get("expired"):
        expired = ", ".join(cal.get("expired_sensors") or []) or "a sensor"
        found.append((lim.calibration_expired, f"calibration expired for {expired}"))
    if not found:
        return "valid", []
    found.sort(key=lambda f: -_ORDER[f[0]])
    return max((f[0] for f in found), key=_ORDER.__getitem__), [t for _, t in found]


def verdict_label(verdict: str | None, validity: str | None, reasons: list[str] | None
                  ) -> str | None:
    """The verdict as people read it: ``PASS``, or ``PASS — degraded: <reasons>``; never a
    bare PASS for a run whose measurement was not valid. None without a verdict."""
    if verdict is None:
        return None
    word = verdict.upper()
    if validity in (None, "valid"):
        return word
    return f"{word} — {validity}: {'; '.join(reasons or [])}".rstrip(": ")
