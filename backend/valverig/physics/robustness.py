"""The Monte Carlo robustness study of the paper's Tables IV and V (physics.md sec. 8.6).

Per row (one perturbed parameter) and strategy:

- verdict from the paired extremes, 3 seeds each, worst of the pair, relative to the nominal
  e_rms: robust if the degradation is < 25 % or < 0.25 % of max torque; less_sensitive 25-50 %;
  sensitive 50-200 %; very_sensitive > 200 % or unstable (divergence or e_max >= 100 %);
- a seeded Monte Carlo of N samples with the row's distribution: median and p95 of
  e_rms/e_rms,nom and the fraction unstable.

Nothing here is tuned towards the paper's verdicts: they are reported beside ours.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .parameters import ControllerSettings, PositionerParameters, RigParameters
from .profiles import TorqueProfile, builtin_profile, pressure_needs
from .record import SimOptions
from .robustness_tables import EXTREME_SEEDS, VERDICTS, verdict, verdict_tables
from .sequence import Step, default_sequence
from .simulate import RunSpec, SimResult, simulate_batch

__all__ = ["EXTREME_SEEDS", "ROWS", "VERDICTS", "Base", "Job", "Row", "plan", "plan_jobs",
           "run_study", "summarise", "total_runs", "verdict"]


@dataclass(frozen=True)
class Base:
    """The nominal set-up every perturbation starts from."""

    profile: TorqueProfile = field(default_factory=lambda: builtin_profile("paper-nominal"))
    rig: RigParameters = field(default_factory=RigParameters)
    positioner: PositionerParameters = field(default_factory=PositionerParameters)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    # the test sequence of every run (default: the nominal open+close stroke, sec. 8.6)
    sequence: tuple[Step, ...] = field(default_factory=lambda: tuple(default_sequence()))


Apply = Callable[[Base, str, float | None], RunSpec]


@dataclass(frozen=True)
class Row:
    table: str
    parameter: str
    perturbation: str
    extremes: tuple[float | None, float | None]
    sample: Callable[[np.random.Generator], float]
    apply: Apply
    paper: dict[str, str]


def _spec(base: Base, strategy: str, **kw) -> RunSpec:
    return RunSpec(
        strategy=strategy,
        profile=kw.get("profile", base.profile),
        rig=kw.get("rig", base.rig),
        positioner=kw.get("positioner", base.positioner),
        controller=kw.get("controller", base.controller),
        sequence=list(base.sequence),
    )


def _yoke_friction(b: Base, s: str, f: float | None) -> RunSpec:
    pp = b.positioner
    return _spec(b, s, positioner=pp.model_copy(update={
        "joint_friction_static": pp.joint_friction_static * f,
        "joint_friction_kinetic": pp.joint_friction_kinetic * f}))


def _rig_friction(b: Base, s: str, f: float | None) -> RunSpec:
    rg = b.rig
    return _spec(b, s, rig=rg.model_copy(update={
        "joint_friction_static": rg.joint_friction_static * f,
        "joint_friction_kinetic": rg.joint_friction_kinetic * f}))


def _coupling(b: Base, s: str, lam: float | None) -> RunSpec:
    k = b.positioner.coupling_stiffness_nm_rad
    new = None if (lam is None or k is None) else k / lam
    return _spec(b, s, positioner=b.positioner.model_copy(
        update={"coupling_stiffness_nm_rad": new}))


def _joints(b: Base, s: str, lam: float | None) -> RunSpec:
    k = b.rig.joint_stiffness_n_m
    new = None if (lam is None or k is None) else k / lam
    return _spec(b, s, rig=b.rig.model_copy(update={"joint_stiffness_n_m": new}))


def _scaled(b: Base, s: str, s_m: float | None) -> RunSpec:
    assert s_m is not None
    prof = b.profile.scaled(s_m)
    rig = b.rig
    # the scaled valve needs the 400-bar rig above the 250-bar limit (sec. 8.6)
    need = max(n.pressure_bar for n in pressure_needs(prof, rig))
    if need > rig.pressure_limit_bar:
        rig = rig.model_copy(update={"pressure_limit_bar": 400.0 if s == "pressure_limitation"
                                     else 450.0, "supply_set_bar": 400.0})
    return _spec(b, s, profile=prof, rig=rig, positioner=b.positioner.scaled(s_m))


def _gains(b: Base, s: str, f: float | None) -> RunSpec:
    pp = b.positioner
    return _spec(b, s, positioner=pp.model_copy(update={
        "kp_per_rad": pp.kp_per_rad * f, "ki_per_rad_s": pp.ki_per_rad_s * f}))


def _valve_bw(b: Base, s: str, f: float | None) -> RunSpec:
    rg = b.rig
    key = "relief_natural_freq_hz" if s == "pressure_limitation" else "valve_natural_freq_hz"
    return _spec(b, s, rig=rg.model_copy(update={key: getattr(rg, key) * f}))


def _feedback_bw(b: Base, s: str, f: float | None) -> RunSpec:
    rg = b.rig
    return _spec(b, s, rig=rg.model_copy(update={"torque_filter_hz": rg.torque_filter_hz * f}))


def _u(lo: float, hi: float) -> Callable[[np.random.Generator], float]:
    return lambda g: float(g.uniform(lo, hi))


def _logu(lo: float, hi: float) -> Callable[[np.random.Generator], float]:
    return lambda g: float(math.exp(g.uniform(math.log(lo), math.log(hi))))


def _paper(a: str, b: str) -> dict[str, str]:
    return {"flow_control": a, "pressure_limitation": b}


ROWS: tuple[Row, ...] = (
    Row("IV", "friction on joints", "none / doubled", (0.0, 2.0), _u(0, 2), _yoke_friction,
        _paper("robust", "robust")),
    Row("IV", "compliance on joints", "none / 10x", (None, 10.0), _logu(0.1, 10), _coupling,
        _paper("sensitive", "robust")),
    Row("IV", "scaled ref. torque profile", "max-torque / min-torque profile", (2.0, 0.2),
        _logu(0.2, 2), _scaled, _paper("very_sensitive", "sensitive")),
    Row("IV", "positioner loop gains", "x0.5 / x10", (0.5, 10.0), _logu(0.5, 10), _gains,
        _paper("very_sensitive", "robust")),
    Row("V", "friction on joints", "none / doubled", (0.0, 2.0), _u(0, 2), _rig_friction,
        _paper("robust", "robust")),
    Row("V", "compliance on joints", "none / 10x", (None, 10.0), _logu(0.1, 10), _joints,
        _paper("sensitive", "robust")),
    Row("V", "valve bandwidth", "-20 % / +20 %", (0.8, 1.2), _u(0.8, 1.2), _valve_bw,
        _paper("sensitive", "less_sensitive")),
    Row("V", "torque-feedback bandwidth", "-20 % / +20 %", (0.8, 1.2), _u(0.8, 1.2),
        _feedback_bw, _paper("very_sensitive", "robust")),
)


def _with_seed(spec: RunSpec, seed: int) -> RunSpec:
    return RunSpec(strategy=spec.strategy, profile=spec.profile, rig=spec.rig,
                   positioner=spec.positioner, controller=spec.controller,
                   sequence=spec.sequence, options=SimOptions(seed=seed))


@dataclass(frozen=True)
class Job:
    """One run of the study: nominal (row -1), a paired extreme or a Monte Carlo sample.
    Its factor and noise seed depend only on (study seed, row, index), never on the order
    in which runs are executed or on how they are split into chunks."""


    row: int  # -1 = nominal
    strategy: str
    kind: str  # "nominal" | "extreme" | "sample"
    index: int
    factor: float | None
    seed: int



def plan_jobs(samples: int, seed: int, strategies: tuple[str, ...],
              rows: tuple[Row, ...] = ROWS) -> list[Job]:
    """Every run of the study, in a fixed order: the numbers depend only on (samples, seed).
    Sample i of row r draws its factor as the i-th draw of a generator seeded (seed, r) and
    its noise seed from (seed, r, i)."""
    jobs: list[Job] = []
    for s in strategies:
        for sd in EXTREME_SEEDS:
            jobs.append(Job(-1, s, "nominal", 0, 1.0, sd))
    for r, row in enumerate(rows):
        gen = np.random.default_rng([seed, r])
        factors = [row.sample(gen) for _ in range(samples)]
        for s in strategies:
            for e, f in enumerate(row.extremes):
                for sd in EXTREME_SEEDS:
                    jobs.append(Job(r, s, "extreme", e, f, sd))
            for i, f in enumerate(factors):
                sd = seed * 100_003 + r * 10_007 + i + 1
                jobs.append(Job(r, s, "sample", i, f, sd))
    return jobs


def job_spec(job: Job, base: Base, rows: tuple[Row, ...] = ROWS) -> RunSpec:
    """The simulated run of one job of the plan."""
    if job.row < 0:
        return _with_seed(_spec(base, job.strategy), job.seed)
    return _with_seed(rows[job.row].apply(base, job.strategy, job.factor), job.seed)


def plan(samples: int, seed: int, strategies: tuple[str, ...], base: Base,
         rows: tuple[Row, ...] = ROWS) -> tuple[list[Job], list[RunSpec]]:
    """Every run of the study and its spec, in the order of :func:`plan_jobs`."""
    jobs = plan_jobs(samples, seed, strategies, rows)
    return jobs, [job_spec(j, base, rows) for j in jobs]


# the CLI's tables: each row's and each cell's keys, in this order
_CLI_ROW = ("table", "parameter", "perturbation", "paper")
_CLI_CELL = ("degradation_pct", "verdict", "extremes", "samples", "unstable_count",
             "unstable_fraction", "ratio_median", "ratio_p95", "ratio_worst")


def summarise(jobs: list[Job], results: list[SimResult], strategies: tuple[str, ...],
              rows: tuple[Row, ...] = ROWS) -> dict:
    """The study's tables (:func:`~valverig.physics.robustness_tables.verdict_tables`) from
    every run's result, as ``valverig robustness`` prints them: the numbers as computed
    (not finite ones too), each cell with the verdict, the extremes and the samples."""
    outcomes = {i: [i, r.metrics.torque_rms_error_pct, r.metrics.torque_peak_error_pct,
                    bool(r.metrics.stable)] for i, r in enumerate(results)}
    if len(outcomes) != len(jobs):
        raise ValueError(f"{len(results)} results for a plan of {len(jobs)} runs")
    tables = verdict_tables(jobs, outcomes, strategies, rows, finite_only=False)
    tables["rows"] = [{**{k: e[k] for k in _CLI_ROW},
                       **{s: {k: e[s][k] for k in _CLI_CELL} for s in strategies}}
                      for e in tables["rows"]]
    return tables


def run_study(samples: int = 20, seed: int = 1,
              strategies: tuple[str, ...] = ("flow_control", "pressure_limitation"),
              base: Base | None = None, rows: tuple[Row, ...] = ROWS,
              progress: Callable[[int, int], None] | None = None,
              workers: int | None = None) -> dict:
    """Run the whole study; ``progress(done, total)`` as runs finish. Metrics are streamed:
    no trace is kept, so memory stays flat whatever ``samples`` is."""
    if samples < 0:
        raise ValueError("samples must be >= 0")
    base = base or Base()
    jobs, specs = plan(samples, seed, strategies, base, rows)
    total = len(specs)
    results = simulate_batch(specs, record=False, workers=workers,
                             progress=(lambda n: progress(n, total)) if progress else None)
    out = summarise(jobs, results, strategies, rows)
    out["samples_per_row"] = samples
    out["seed"] = seed
    out["runs"] = total
    return out


def total_runs(samples: int, n_strategies: int = 2, n_rows: int = len(ROWS)) -> int:
    return n_strategies * (len(EXTREME_SEEDS) + n_rows * (2 * len(EXTREME_SEEDS) + samples))
