"""Pass/fail criteria of a test job and their evaluation against a run's metrics.

Shared by the simulator, the worker and the API; it knows nothing of HTTP or SQL. Each
criterion is a small validated object with a readable ``__str__``; every one is optional and
may carry a marginal band inside its limit::

    Criteria(torque_rms_error_pct={"max": 5, "marginal_above": 4})
    # 3.9 -> pass, 4.5 -> marginal, 5.1 -> fail

The metric names are those of the simulator's JSON: ``torque_rms_error_pct``,
``torque_peak_error_pct``, ``stroke_times_s`` (a list: the window applies to each entry),
``final_position_error_deg`` (compared as an absolute value), ``overshoot_deg``,
``peak_pressure_bar``.

Any scalar metric of the test types (issue 7: ``step_t63_max_s``, ``dead_band_hysteresis_pct``,
``torque_margin_min``, ... listed in :data:`valverig.physics.trace_metrics.SCALAR_METRICS`)
takes a generic limit under ``metrics``: a minimum, a maximum, or a tolerance around a
nominal value, each with an optional marginal band inside the limit::

    Criteria(metrics={"torque_margin_min": {"min": 1.25, "marginal": 0.25},
                      "step_t63_max_s": {"nominal": 0.5, "tolerance": 0.1}})
    # margin 1.6 -> pass, 1.4 -> marginal (within 0.25 of the minimum), 1.2 -> fail

``signature_deviation_pct`` (the run's torque-angle signature against its job's golden run,
:mod:`valverig.physics.signature`) is limited the same way:
``Criteria(metrics={"signature_deviation_pct": {"max": 5}})``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from enum import StrEnum
from typing import Any, ClassVar, TypedDict

from pydantic import BaseModel, ConfigDict, Field, model_validator


class Outcome(StrEnum):
    PASS = "pass"
    MARGINAL = "marginal"
    FAIL = "fail"


_RANK = {Outcome.PASS: 0, Outcome.MARGINAL: 1, Outcome.FAIL: 2}


class CriterionResult(TypedDict):
    name: str
    limit: Any
    value: float | None
    outcome: str
    description: str


class _Criterion(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _fmt(x: float) -> str:
    return f"{x:g}"


class UpperLimit(_Criterion):
    """``value ≤ max`` passes; with ``marginal_above``, ``marginal_above < value ≤ max`` is
    marginal."""

    metric: ClassVar[str]
    label: ClassVar[str]
    unit: ClassVar[str]
    absolute: ClassVar[bool] = False

    max: float = Field(ge=0.0, description="the limit; above it the criterion fails")
    marginal_above: float | None = Field(
        None, ge=0.0, description="values above this (and up to max) are marginal"
    )

    @model_validator(mode="after")
    def _check_band(self) -> UpperLimit:
        if self.marginal_above is not None and self.marginal_above > self.max:
            raise ValueError(
                f"marginal_above ({_fmt(self.marginal_above)}) must not exceed max "
                f"({_fmt(self.max)})"
            )
        return self

    def __str__(self) -> str:
        s = f"{self.label} ≤ {_fmt(self.max)} {self.unit}"
        if self.marginal_above is not None:
            s += f" (marginal above {_fmt(self.marginal_above)} {self.unit.split(' ')[0]})"
        return s

    def limit(self) -> dict[str, float | None]:
        return {"max": self.max, "marginal_above": self.marginal_above}

    def judge(self, value: float) -> Outcome:
        v = abs(value) if self.absolute else value
        if v > self.max:
            return Outcome.FAIL
        if self.marginal_above is not None and v > self.marginal_above:
            return Outcome.MARGINAL
        return Outcome.PASS

    def evaluate(self, metrics: Mapping[str, Any]) -> list[CriterionResult]:
        value = _number(metrics.get(self.metric))
        outcome = Outcome.FAIL if value is None else self.judge(value)
        return [_result(self.metric, self.limit(), value, outcome, str(self))]


class TorqueRmsErrorLimit(UpperLimit):
    metric = "torque_rms_error_pct"
    label = "torque RMS error"
    unit = "% of max"


class TorquePeakErrorLimit(UpperLimit):
    metric = "torque_peak_error_pct"
    label = "torque peak error"
    unit = "% of max"


class FinalPositionTolerance(UpperLimit):
    metric = "final_position_error_deg"
    label = "final position error"
    unit = "deg"
    absolute = True

    def __str__(self) -> str:
        s = f"final position within ±{_fmt(self.max)} deg"
        if self.marginal_above is not None:
            s += f" (marginal beyond ±{_fmt(self.marginal_above)} deg)"
        return s


class OvershootLimit(UpperLimit):
    metric = "overshoot_deg"
    label = "overshoot"
    unit = "deg"


class PeakPressureLimit(UpperLimit):
    metric = "peak_pressure_bar"
    label = "peak pressure"
    unit = "bar"


class StrokeTimeWindow(_Criterion):
    """Each stroke time in ``[min, max]`` passes; ``marginal_below``/``marginal_above`` mark
    the edges of the window as marginal."""

    metric: ClassVar[str] = "stroke_times_s"

    min: float | None = Field(None, ge=0.0, description="shortest acceptable stroke [s]")
    max: float | None = Field(None, gt=0.0, description="longest acceptable stroke [s]")
    marginal_below: float | None = Field(None, ge=0.0, description="marginal below this [s]")
    marginal_above: float | None = Field(None, ge=0.0, description="marginal above this [s]")

    @model_validator(mode="after")
    def _check_window(self) -> StrokeTimeWindow:
        if self.min is None and self.max is None:
            raise ValueError("a stroke time window needs min, max or both")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"min ({_fmt(self.min)} s) is above max ({_fmt(self.max)} s)")
        if self.marginal_below is not None:
            if self.min is None:
                raise ValueError("marginal_below needs min")
            if self.marginal_below < self.min:
                raise ValueError("marginal_below must not be below min")
            if self.max is not None and self.marginal_below > self.max:
                raise ValueError("marginal_below must not exceed max")
        if self.marginal_above is not None:
            if self.max is None:
                raise ValueError("marginal_above needs max")
            if self.marginal_above > self.max:
                raise ValueError("marginal_above must not exceed max")
            if self.min is not None and self.marginal_above < self.min:
                raise ValueError("marginal_above must not be below min")
        if (
            self.marginal_below is not None
            and self.marginal_above is not None
            and self.marginal_below > self.marginal_above
        ):
            raise ValueError("marginal_below must not exceed marginal_above")
        return self

    def __str__(self) -> str:
        if self.min is not None and self.max is not None:
            s = f"each stroke {_fmt(self.min)}–{_fmt(self.max)} s"
        elif self.min is not None:
            s = f"each stroke ≥ {_fmt(self.min)} s"
        else:
            assert self.max is not None
            s = f"each stroke ≤ {_fmt(self.max)} s"
        bands = []
        if self.marginal_below is not None:
            bands.append(f"below {_fmt(self.marginal_below)} s")
        if self.marginal_above is not None:
            bands.append(f"above {_fmt(self.marginal_above)} s")
        if bands:
            s += " (marginal " + " or ".join(bands) + ")"
        return s

    def limit(self) -> dict[str, float | None]:
        return {"min": self.min, "max": self.max, "marginal_below": self.marginal_below,
                "marginal_above": self.marginal_above}

    def judge(self, value: float) -> Outcome:
        if (self.min is not None and value < self.min) or (
            self.max is not None and value > self.max
        ):
            return Outcome.FAIL
        if (self.marginal_below is not None and value < self.marginal_below) or (
            self.marginal_above is not None and value > self.marginal_above
        ):
            return Outcome.MARGINAL
        return Outcome.PASS

    def evaluate(self, metrics: Mapping[str, Any]) -> list[CriterionResult]:
        raw = metrics.get(self.metric)
        times = list(raw) if isinstance(raw, list | tuple) else []
        if not times:
            # no stroke measured: the run did not show what the criterion asks for
            return [_result(self.metric, self.limit(), None, Outcome.FAIL, str(self))]
        out = []
        for i, t in enumerate(times):
            value = _number(t)
            outcome = Outcome.FAIL if value is None else self.judge(value)
            out.append(_result(f"{self.metric}[{i}]", self.limit(), value, outcome, str(self)))
        return out


_EXTRA_SCALARS = {
    "torque_rms_error_pct": "torque RMS error [% of max]",
    "torque_peak_error_pct": "torque peak error [% of max]",
    "final_position_error_deg": "final position error [deg]",
    "overshoot_deg": "overshoot [deg]",
    "peak_pressure_bar": "peak pressure [bar]",
    # issue 17, item 5: against the job's golden run (valverig.physics.signature); null
    # (the criterion fails, as for any metric not measured) without a golden run's trace
    "signature_deviation_pct": "torque-angle signature's RMS deviation from the job's golden "
                               "run [% of max]",
}


def known_metrics() -> dict[str, str]:
    """Scalar metrics a generic limit may name, with their descriptions."""
    from valverig.physics.trace_metrics import SCALAR_METRICS

    return {**_EXTRA_SCALARS, **SCALAR_METRICS}


class MetricLimit(_Criterion):
    """A generic limit on one scalar metric: ``min``, ``max``, both, or ``nominal`` ±
    ``tolerance``; ``marginal`` is a band inside the limits (a value within ``marginal`` of a
    limit is marginal)."""

    min: float | None = Field(None, description="smallest value that passes")
    max: float | None = Field(None, description="largest value that passes")
    nominal: float | None = Field(None, description="nominal value (with tolerance)")
    tolerance: float | None = Field(None, gt=0.0, description="allowed |value - nominal|")
    marginal: float | None = Field(None, gt=0.0,
                                   description="band inside each limit that is marginal")

    @model_validator(mode="after")
    def _check(self) -> MetricLimit:
        if (self.nominal is None) != (self.tolerance is None):
            raise ValueError("nominal and tolerance go together")
        if self.nominal is not None and (self.min is not None or self.max is not None):
            raise ValueError("give either nominal ± tolerance or min/max, not both")
        if self.nominal is None and self.min is None and self.max is None:
            raise ValueError("a limit needs min, max or nominal ± tolerance")
        lo, hi = self.bounds()
        if lo is not None and hi is not None and lo > hi:
            raise ValueError(f"min ({_fmt(lo)}) is above max ({_fmt(hi)})")
        if self.marginal is not None and lo is not None and hi is not None \
                and 2 * self.marginal > hi - lo:
            raise ValueError("the marginal band is wider than half the window")
        return self

    def bounds(self) -> tuple[float | None, float | None]:
        if self.nominal is not None and self.tolerance is not None:
            return self.nominal - self.tolerance, self.nominal + self.tolerance
        return self.min, self.max

    def judge(self, value: float) -> Outcome:
        lo, hi = self.bounds()
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            return Outcome.FAIL
        m = self.marginal
        if m is not None and ((lo is not None and value < lo + m)
                              or (hi is not None and value > hi - m)):
            return Outcome.MARGINAL
        return Outcome.PASS

    def describe(self, name: str) -> str:
        if self.nominal is not None:
            s = f"{name} = {_fmt(self.nominal)} ± {_fmt(self.tolerance or 0)}"
        elif self.min is not None and self.max is not None:
            s = f"{name} in {_fmt(self.min)}–{_fmt(self.max)}"
        elif self.min is not None:
            s = f"{name} ≥ {_fmt(self.min)}"
        else:
            s = f"{name} ≤ {_fmt(self.max or 0)}"
        if self.marginal is not None:
            s += f" (marginal within {_fmt(self.marginal)} of the limit)"
        return s


class _NamedLimit:
    """A MetricLimit bound to its metric name (what Criteria.items() yields)."""

    def __init__(self, name: str, limit: MetricLimit) -> None:
        self.name, self.limit_ = name, limit

    def __str__(self) -> str:
        return self.limit_.describe(self.name)

    def evaluate(self, metrics: Mapping[str, Any]) -> list[CriterionResult]:
        value = _number(metrics.get(self.name))
        outcome = Outcome.FAIL if value is None else self.limit_.judge(value)
        return [_result(self.name, self.limit_.model_dump(exclude_none=True), value, outcome,
                        str(self))]


class Criteria(BaseModel):
    """A job's pass/fail criteria; every criterion is optional."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    torque_rms_error_pct: TorqueRmsErrorLimit | None = Field(
        None, description="RMS torque tracking error, % of the profile's max torque"
    )
    torque_peak_error_pct: TorquePeakErrorLimit | None = Field(
        None, description="peak torque tracking error, % of the profile's max torque"
    )
    stroke_time_s: StrokeTimeWindow | None = Field(
        None, description="window applied to each entry of the metric stroke_times_s"
    )
    final_position_error_deg: FinalPositionTolerance | None = Field(
        None, description="absolute final position error"
    )
    overshoot_deg: OvershootLimit | None = None
    peak_pressure_bar: PeakPressureLimit | None = None
    metrics: dict[str, MetricLimit] | None = Field(
        None,
        description="generic limits by metric name (min, max or nominal ± tolerance, optional "
                    "marginal band); names: the scalar metrics of README 'Test types and "
                    "metrics'")

    @model_validator(mode="after")
    def _known(self) -> Criteria:
        known = known_metrics()
        for name in self.metrics or {}:
            if name not in known:
                raise ValueError(f"unknown metric {name!r}; choose one of "
                                 + ", ".join(sorted(known)))
        return self

    def items(self) -> Iterable[UpperLimit | StrokeTimeWindow | _NamedLimit]:
        for name in type(self).model_fields:
            if name == "metrics":
                continue
            c = getattr(self, name)
            if c is not None:
                yield c
        for name, lim in sorted((self.metrics or {}).items()):
            yield _NamedLimit(name, lim)

    def __bool__(self) -> bool:
        return any(True for _ in self.items())

    def __str__(self) -> str:
        return "; ".join(str(c) for c in self.items()) or "no criteria"


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _result(name: str, limit: Any, value: float | None, outcome: Outcome,
            description: str) -> CriterionResult:
    return {"name": name, "limit": limit, "value": value, "outcome": outcome.value,
            "description": description}


def evaluate(criteria: Criteria | Mapping[str, Any] | None,
             metrics: Mapping[str, Any]) -> list[CriterionResult]:
    """One result per criterion (per stroke for the stroke window). A metric that is missing
    or not finite fails its criterion: a run cannot pass on a number it did not produce."""
    if criteria is None:
        return []
    if not isinstance(criteria, Criteria):
        criteria = Criteria.model_validate(criteria)
    out: list[CriterionResult] = []
    for c in criteria.items():
        out.extend(c.evaluate(metrics))
    return out


def verdict(results: Iterable[Mapping[str, Any]]) -> str | None:
    """The worst outcome of the results; None when there are none (no criteria)."""
    worst: Outcome | None = None
    for r in results:
        o = Outcome(r["outcome"])
        if worst is None or _RANK[o] > _RANK[worst]:
            worst = o
    return None if worst is None else worst.value
