"""Robustness campaigns: the Monte Carlo study of the paper's Tables IV and V (physics.md
sec. 8.6) as a definition that can be stored, split into chunks and run anywhere.

A :class:`CampaignDefinition` is plain JSON (the stored snapshot of a campaign): the nominal
set-up (profile, rig, positioner, controller, sequence), the strategies, the perturbation
rows (the paper's eight by default, or custom parameters, ranges and distributions), the
samples per row and the seed. Its plan (:func:`robustness.plan_jobs`) is a fixed list of
units (nominal runs, paired extremes, Monte Carlo samples); each unit's factor and noise seed
depend only on (seed, row, index), so any split into chunks, on any number of workers or
machines, gives the same numbers.

    run_chunk(definition, start, stop)   -> [[index, e_rms_pct, e_max_pct, stable], ...]
    summarise(definition, results)       -> per row and strategy: verdict band, degradation
                                            distribution (median, p95, worst), instability
                                            count, the paper's verdict beside it

Nothing here knows of SQL, HTTP or Dask: :func:`run_chunk` is a pure function of JSON.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from . import robustness as rb
from .parameters import ControllerSettings, PositionerParameters, RigParameters
from .profiles import TorqueProfile, profile_from_dict
from .robustness_tables import UnitResult, finite_or_none, verdict_tables
from .sequence import dump_sequence, parse_sequence
from .simulate import simulate, simulate_batch

VERDICTS = rb.VERDICTS
Distribution = Literal["uniform", "log_uniform"]

# the perturbable parameters: name -> (apply, what it perturbs)
_APPLY: dict[str, tuple[rb.Apply, str]] = {
    "yoke_friction": (rb._yoke_friction, "μs, μk of the yoke joints x factor (seals unchanged)"),
    "coupling_compliance": (rb._coupling, "k_c -> k_c / λ (null factor: rigid)"),
    "profile_scale": (rb._scaled, "s_M: profile and actuator scaled (sec. 8.6)"),
    "positioner_gains": (rb._gains, "Kp_pos, Ki_pos x factor"),
    "rig_friction": (rb._rig_friction, "μs, μk of the rig joints x factor (seals unchanged)"),
    "joint_compliance": (rb._joints, "k_j -> k_j / λ (null factor: rigid)"),
    "valve_bandwidth": (rb._valve_bw, "ωn x factor (B: relief valve, A: proportional valve)"),
    "feedback_bandwidth": (rb._feedback_bw, "f_fb x factor"),
}
PARAMETERS: tuple[str, ...] = tuple(_APPLY)
# any numeric field of the rig or the positioner, multiplied by the factor
GENERIC_PREFIXES = ("rig.", "positioner.")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class PerturbationRow(_Strict):
    """One row of Table IV or V: a perturbed parameter, its paired extremes (which set the
    verdict) and the distribution of its Monte Carlo factor."""

    key: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.\-]+$",
                     description="identifier of the row, unique in the campaign")
    table: Literal["IV", "V"] = Field(description="IV: tested positioner; V: rig")
    parameter: str = Field(min_length=1, max_length=100, description=(
        "one of " + ", ".join(PARAMETERS) + ", or rig.FIELD / positioner.FIELD (a numeric "
        "field multiplied by the factor)"))
    label: str = Field("", max_length=200, description="what the table shows")
    perturbation: str = Field("", max_length=200, description="the extremes, as the table shows")
    extremes: tuple[float | None, float | None] = Field(description=(
        "the paired extreme factors; null = rigid (compliance rows only)"))
    distribution: Distribution = "uniform"
    low: float = Field(description="lower end of the factor's distribution")
    high: float = Field(description="upper end of the factor's distribution")
    paper: dict[str, str] | None = Field(None, description="the paper's verdict per strategy")

    @model_validator(mode="after")
    def _check(self) -> PerturbationRow:
        if self.parameter not in _APPLY:
            prefix = next((p for p in GENERIC_PREFIXES if self.parameter.startswith(p)), None)
            if prefix is None:
                raise ValueError(f"parameter {self.parameter!r} is unknown: choose one of "
                                 + ", ".join(PARAMETERS) + ", or rig.FIELD / positioner.FIELD")
            model = RigParameters if prefix == "rig." else PositionerParameters
            name = self.parameter[len(prefix):]
            fld = model.model_fields.get(name)
            if fld is None or fld.annotation not in (float, int):
                numeric = [k for k, f in model.model_fields.items()
                           if f.annotation in (float, int)]
                raise ValueError(f"parameter {self.parameter!r}: {prefix}{name} is not a "
                                 f"numeric field; choose one of {', '.join(numeric)}")
        if not self.high >= self.low:
            raise ValueError(f"high ({self.high}) must not be below low ({self.low})")
        if self.distribution == "log_uniform" and not self.low > 0:
            raise ValueError("a log_uniform distribution needs low > 0")
        if self.low < 0:
            raise ValueError("factors must be >= 0 (low is negative)")
        rigid_ok = self.parameter in ("coupling_compliance", "joint_compliance")
        for f in self.extremes:
            if f is None and not rigid_ok:
                raise ValueError("a null extreme (rigid) is allowed only for the compliance "
                                 "parameters")
            if f is not None and not f >= 0:
                raise ValueError(f"extreme factors must be >= 0, got {f}")
        if self.parameter == "profile_scale":
            for f in (*self.extremes, self.low):
                if f is not None and not f > 0:
                    raise ValueError("profile_scale factors must be > 0")
        if self.paper is not None:
            for s, v in self.paper.items():
                if s not in rb_strategies():
                    raise ValueError(f"paper: unknown strategy {s!r}")
                if v not in VERDICTS:
                    raise ValueError(f"paper: {v!r} is not one of " + ", ".join(VERDICTS))
        return self


def rb_strategies() -> tuple[str, ...]:
    return ("flow_control", "pressure_limitation")


def _default_rows() -> tuple[PerturbationRow, ...]:
    keys = ("IV-friction", "IV-compliance", "IV-scaled-profile", "IV-positioner-gains",
            "V-friction", "V-compliance", "V-valve-bandwidth", "V-feedback-bandwidth")
    params = ("yoke_friction", "coupling_compliance", "profile_scale", "positioner_gains",
              "rig_friction", "joint_compliance", "valve_bandwidth", "feedback_bandwidth")
    dists: tuple[tuple[Distribution, float, float], ...] = (
        ("uniform", 0.0, 2.0), ("log_uniform", 0.1, 10.0), ("log_uniform", 0.2, 2.0),
        ("log_uniform", 0.5, 10.0), ("uniform", 0.0, 2.0), ("log_uniform", 0.1, 10.0),
        ("uniform", 0.8, 1.2), ("uniform", 0.8, 1.2))
    out = []
    for key, param, (dist, lo, hi), row in zip(keys, params, dists, rb.ROWS, strict=True):
        out.append(PerturbationRow(key=key, table=row.table, parameter=param, label=row.parameter,
                                   perturbation=row.perturbation, extremes=row.extremes,
                                   distribution=dist, low=lo, high=hi, paper=dict(row.paper)))
    return tuple(out)


DEFAULT_ROWS: tuple[PerturbationRow, ...] = _default_rows()
DEFAULT_ROW_KEYS: tuple[str, ...] = tuple(r.key for r in DEFAULT_ROWS)
# physics.md sec. 8.6 "must reproduce": no unstable B sample in these rows
MUST_REPRODUCE_KEYS: tuple[str, ...] = ("IV-compliance", "IV-positioner-gains", "V-compliance")


def _generic(parameter: str) -> rb.Apply:
    prefix, name = parameter.split(".", 1)

    def apply(b: rb.Base, s: str, f: float | None) -> rb.RunSpec:
        assert f is not None
        if prefix == "rig":
            v = getattr(b.rig, name)
            return rb._spec(b, s, rig=RigParameters(**{**b.rig.model_dump(),
                                                       name: type(v)(v * f)}))
        v = getattr(b.positioner, name)
        return rb._spec(b, s, positioner=PositionerParameters(
            **{**b.positioner.model_dump(), name: type(v)(v * f)}))
    return apply


def _sampler(dist: str, lo: float, hi: float) -> Callable[[np.random.Generator], float]:
    return rb._logu(lo, hi) if dist == "log_uniform" else rb._u(lo, hi)


def study_row(row: PerturbationRow) -> rb.Row:
    """The row as the robustness module runs it."""
    apply = _APPLY[row.parameter][0] if row.parameter in _APPLY else _generic(row.parameter)
    return rb.Row(row.table, row.label or row.parameter, row.perturbation or
                  f"x{row.extremes[0]} / x{row.extremes[1]}", row.extremes,
                  _sampler(row.distribution, row.low, row.high), apply, dict(row.paper or {}))


class CampaignDefinition(_Strict):
    """Everything a campaign runs with (stored as its snapshot; JSON in, JSON out)."""

    profile: dict[str, Any] = Field(description="the torque profile (TorqueProfile.to_dict)")
    rig: RigParameters = Field(default_factory=RigParameters)
    positioner: PositionerParameters = Field(default_factory=PositionerParameters)
    controller: ControllerSettings = Field(default_factory=ControllerSettings)
    sequence: list[dict[str, Any]] = Field(default_factory=lambda: [{"type": "stroke"}])
    strategies: tuple[Annotated[str, Field(pattern="^(flow_control|pressure_limitation)$")],
                      ...] = ("flow_control", "pressure_limitation")
    rows: tuple[PerturbationRow, ...] = DEFAULT_ROWS
    samples_per_row: int = Field(20, ge=0, le=100_000)
    seed: int = Field(1, ge=0, le=2**31 - 1)

    @cached_property
    def torque_profile(self) -> TorqueProfile:
        return profile_from_dict(self.profile)

    @cached_property
    def study_rows(self) -> tuple[rb.Row, ...]:
        return tuple(study_row(r) for r in self.rows)

    @cached_property
    def base(self) -> rb.Base:
        return rb.Base(profile=self.torque_profile, rig=self.rig, positioner=self.positioner,
                       controller=self.controller,
                       sequence=tuple(parse_sequence(self.sequence)))

    @cached_property
    def jobs(self) -> list[rb.Job]:
        return rb.plan_jobs(self.samples_per_row, self.seed, tuple(self.strategies),
                            self.study_rows)

    @property
    def total_units(self) -> int:
        return len(self.jobs)


def normalise_sequence(steps: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The sequence validated (SequenceError on a bad one) and written out in full."""
    return dump_sequence(parse_sequence(list(steps)))


def run_chunk(definition: Mapping[str, Any], start: int, stop: int, *,
              threads: int = 1) -> list[UnitResult]:
    """Simulate units ``start`` .. ``stop - 1`` of the campaign's plan (metrics only, no
    trace). A pure function of JSON: it runs the same in the service, a compute worker or a
    Dask worker process."""
    d = CampaignDefinition.model_validate(definition)
    jobs = d.jobs
    if not 0 <= start <= stop <= len(jobs):
        raise ValueError(f"chunk [{start}, {stop}) is outside the plan of {len(jobs)} units")
    specs = [rb.job_spec(j, d.base, d.study_rows) for j in jobs[start:stop]]
    results = simulate_batch(specs, record=False, workers=threads)
    out: list[UnitResult] = []
    for i, res in zip(range(start, stop), results, strict=True):
        m = res.metrics
        out.append([i, finite_or_none(m.torque_rms_error_pct),
                    finite_or_none(m.torque_peak_error_pct),
                    bool(m.stable)])
    return out


NOMINAL_TRACE_CHANNELS = ("time_s", "setpoint_deg", "angle_deg", "torque_ref_nm", "torque_nm")


def nominal_traces(definition: Mapping[str, Any]) -> dict[str, dict[str, np.ndarray]]:
    """The nominal run of each strategy (the first noise seed of the nominal runs), with its
    trace: Mref and the measured torque against time, for the campaign's plot."""
    d = CampaignDefinition.model_validate(definition)
    out: dict[str, dict[str, np.ndarray]] = {}
    for s in d.strategies:
        job = rb.Job(-1, s, "nominal", 0, 1.0, rb.EXTREME_SEEDS[0])
        res = simulate(rb.job_spec(job, d.base, d.study_rows), record=True)
        tr = res.trace or {}
        out[s] = {k: np.asarray(tr[k]) for k in NOMINAL_TRACE_CHANNELS if k in tr}
    return out


def summarise(definition: CampaignDefinition, results: Mapping[int, UnitResult]) -> dict:
    """The campaign's tables (:func:`~valverig.physics.robustness_tables.verdict_tables`)
    from the unit results available so far (``results`` by unit index), each row with its
    key, distribution and extreme factors. With every unit present, the numbers are those of
    :func:`robustness.summarise` for the same study; rows whose nominal or extremes are
    still missing have no verdict yet."""
    strategies = tuple(definition.strategies)
    tables = verdict_tables(definition.jobs, results, strategies, definition.study_rows,
                            samples_planned=definition.samples_per_row)
    rows = []
    for row, entry in zip(definition.rows, tables["rows"], strict=True):
        rows.append({"key": row.key, "table": entry["table"], "parameter": entry["parameter"],
                     "perturbation": entry["perturbation"], "paper": entry["paper"],
                     "distribution": {"kind": row.distribution, "low": row.low,
                                      "high": row.high},
                     "extreme_factors": list(row.extremes),
                     **{s: entry[s] for s in strategies}})
    return {**tables, "rows": rows, "units_done": len(results),
            "units_total": len(definition.jobs)}


@dataclass(frozen=True)
class ChunkPlan:
    index: int
    start: int
    stop: int


def chunk_plan(total_units: int, chunk_size: int) -> list[ChunkPlan]:
    """Contiguous ranges of the plan, ``chunk_size`` units each (the last may be shorter)."""
    if chunk_size < 1:
        raise ValueError("chunk_size must be >= 1")
    return [ChunkPlan(k, a, min(a + chunk_size, total_units))
            for k, a in enumerate(range(0, total_units, chunk_size))]
