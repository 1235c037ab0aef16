"""The verdict tables of a robustness study (physics.md sec. 8.6, the paper's Tables IV and
V) from the outcomes of its units: the one summary behind ``valverig robustness`` and the
campaigns' results.

A unit's outcome is ``[index, e_rms_pct, e_max_pct, stable]`` (the unit's index in the
plan of :func:`valverig.physics.robustness.plan_jobs`; an error ``None`` when it was not
finite). Per row and strategy:

- the verdict band (:func:`valverig.physics.robustness.verdict`) from the worst of the
  paired extremes, each the mean of its seeds, as degradation ``e_rms / e_rms,nom - 1``;
- the Monte Carlo samples: ratios ``e_rms / e_rms,nom`` of the stable ones (median, p95,
  worst), their degradations in percent (median, p95, worst, a box) and the unstable count.

Outcomes may be missing (a campaign still running): a row whose nominal or extremes are not
all in has no verdict yet. The CLI gives every outcome and keeps non-finite numbers as they
are (``finite_only=False``); a campaign stores its tables as JSON, where a non-finite number
is ``None``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the study imports this module to summarise itself
    from .robustness import Job, Row

VERDICTS = ("robust", "less_sensitive", "sensitive", "very_sensitive")
# the noise seeds of every nominal run and every extreme (their errors are averaged)
EXTREME_SEEDS = (1, 2, 3)

# one unit's outcome: [index, e_rms_pct (None when not finite), e_max_pct, stable]
UnitResult = list[Any]


def verdict(degradation: float, abs_increase_pct: float, unstable: bool) -> str:
    """Verdict band of physics.md sec. 8.6 (degradation as a fraction of the nominal)."""
    if unstable or not math.isfinite(degradation):
        return "very_sensitive"
    if degradation < 0.25 or abs_increase_pct < 0.25:
        return "robust"
    if degradation < 0.5:
        return "less_sensitive"
    if degradation <= 2.0:
        return "sensitive"
    return "very_sensitive"


def finite_or_none(v: float) -> float | None:
    """``v`` as a JSON number: None when it is not finite."""
    return float(v) if math.isfinite(v) else None


def _same(v: float) -> float:
    return v


def _pct(a: np.ndarray, q: float) -> float | None:
    return float(np.percentile(a, q)) if len(a) else None


def _box(deg_pct: np.ndarray) -> dict[str, float | None]:
    if not len(deg_pct):
        return {"min": None, "q1": None, "median": None, "q3": None, "p95": None, "max": None}
    return {"min": float(deg_pct.min()), "q1": _pct(deg_pct, 25), "median": _pct(deg_pct, 50),
            "q3": _pct(deg_pct, 75), "p95": _pct(deg_pct, 95), "max": float(deg_pct.max())}


def _nominal(outcomes: list[UnitResult]) -> dict[str, Any] | None:
    """The nominal e_rms and e_max of a strategy, the means over its seeds; None until every
    seed is in, without numbers when one of them was not finite."""
    if len(outcomes) < len(EXTREME_SEEDS):
        return None
    seeds = list(EXTREME_SEEDS)
    if any(r[1] is None for r in outcomes):
        return {"torque_rms_error_pct": None, "torque_peak_error_pct": None, "seeds": seeds,
                "stable": False}
    return {"torque_rms_error_pct": float(np.mean([r[1] for r in outcomes])),
            "torque_peak_error_pct": float(np.mean([r[2] if r[2] is not None else math.nan
                                                    for r in outcomes])),
            "seeds": seeds, "stable": all(bool(r[3]) for r in outcomes)}


def _cell(row: Row, strategy: str, e_nom: float | None, mine: list[tuple[Job, UnitResult]],
          samples_planned: int | None, finite: Any) -> dict[str, Any]:
    """One row and strategy of the tables."""
    extremes = []
    complete = e_nom is not None
    worst_deg, worst_inc, any_unstable = -math.inf, -math.inf, False
    for e_idx, f in enumerate(row.extremes):
        ev = [r for j, r in mine if j.kind == "extreme" and j.index == e_idx]
        if len(ev) < len(EXTREME_SEEDS):
            complete = False
            extremes.append({"factor": f, "torque_rms_error_pct": None,
                             "degradation_pct": None, "unstable": None})
            continue
        e_mean = float(np.mean([r[1] if r[1] is not None else math.nan for r in ev]))
        unst = any(not r[3] for r in ev)
        any_unstable |= unst
        deg = e_mean / e_nom - 1.0 if e_nom else math.nan
        extremes.append({"factor": f, "torque_rms_error_pct": finite(e_mean),
                         "degradation_pct": finite(100 * deg), "unstable": unst})
        if deg > worst_deg:
            worst_deg, worst_inc = deg, e_mean - e_nom  # type: ignore[operator]
    samples = [r for j, r in mine if j.kind == "sample"]
    ok = [r[1] for r in samples if r[3] and r[1] is not None and math.isfinite(r[1])]
    ratios = np.array([v / e_nom for v in ok]) if e_nom else np.array([])
    n_unst = sum(1 for r in samples if not r[3])
    v = verdict(worst_deg, worst_inc, any_unstable) if complete else None
    deg_pct = 100.0 * (ratios - 1.0)
    paper_v = (row.paper or {}).get(strategy)
    return {
        "degradation_pct": finite(100 * worst_deg) if complete else None,
        "verdict": v,
        "paper_verdict": paper_v,
        "agrees_with_paper": (v == paper_v) if (v and paper_v) else None,
        "extremes": extremes,
        "samples": len(samples),
        "samples_planned": samples_planned,
        "unstable_count": n_unst,
        "unstable_fraction": n_unst / len(samples) if samples else 0.0,
        "ratio_median": float(np.median(ratios)) if len(ratios) else None,
        "ratio_p95": float(np.percentile(ratios, 95)) if len(ratios) else None,
        "ratio_worst": float(ratios.max()) if len(ratios) else None,
        "degradation_median_pct": _pct(deg_pct, 50),
        "degradation_p95_pct": _pct(deg_pct, 95),
        "degradation_worst_pct": float(deg_pct.max()) if len(deg_pct) else None,
        "box_degradation_pct": _box(deg_pct),
    }


def verdict_tables(jobs: Sequence[Job], outcomes: Mapping[int, UnitResult],
                   strategies: Sequence[str], rows: Sequence[Row], *,
                   samples_planned: int | None = None, finite_only: bool = True
                   ) -> dict[str, Any]:
    """The tables of the study planned as ``jobs`` from the ``outcomes`` in so far (by unit
    index): ``{rows: [{table, parameter, perturbation, paper, STRATEGY: cell}], nominal:
    {STRATEGY: ...}, agreement: {agree, of}}``; ``agreement`` counts the cells with both a
    verdict and the paper's."""
    finite = finite_or_none if finite_only else _same
    by_row: dict[tuple[int, str], list[tuple[Job, UnitResult]]] = {}
    for i, j in enumerate(jobs):
        r = outcomes.get(i)
        if r is not None:
            by_row.setdefault((j.row, j.strategy), []).append((j, r))
    nominal = {s: _nominal([r for _, r in by_row.get((-1, s), [])]) for s in strategies}
    rows_out = []
    agree = total = 0
    for ri, row in enumerate(rows):
        entry: dict[str, Any] = {"table": row.table, "parameter": row.parameter,
                                 "perturbation": row.perturbation, "paper": dict(row.paper)}
        for s in strategies:
            nom = nominal.get(s)
            e_nom = nom["torque_rms_error_pct"] if nom else None
            cell = _cell(row, s, e_nom, by_row.get((ri, s), []), samples_planned, finite)
            entry[s] = cell
            if cell["verdict"] is not None and cell["paper_verdict"]:
                total += 1
                agree += int(cell["agrees_with_paper"])
        rows_out.append(entry)
    return {"rows": rows_out, "nominal": nominal, "agreement": {"agree": agree, "of": total}}
