"""The sensitivity study against the paper's Tables IV and V (issue 20 item 7; the tables of
docs/physics-study.md are printed by this script).

1. **Base verdicts with their confidence.** Every row of the study (physics.md sec. 8.6) and
   both strategies: the paired extremes and the nominal over SEEDS noise seeds (the model's
   stick/slip makes a single seed a sample, sec. 8.5), the verdict of sec. 8.6 on the seed
   means, and its confidence: the share of bootstrap resamples of the seeds (nominal and each
   extreme resampled independently) that give the same verdict.
2. **The whole sampled distribution.** SAMPLES Monte Carlo samples per row and strategy from
   the row's distribution (not only the paired extremes): the share of samples in each band,
   and the band of the median and of the 95th percentile of e_rms/e_rms,nom.
3. **Which assumption flips a disagreement.** The [A]-marked assumptions of physics.md, each
   moved within a physically plausible range, the whole study re-run (ALT_SEEDS seeds): noise,
   the actuator's friction model, the positioner's parameters, the compliances, the scaling of
   the positioner gains, and the verdict bands themselves (re-evaluated on the base runs).

Nothing here is tuned: every variant is reported, whichever way it moves the agreement.

    .venv/bin/python bench/study_paper.py [--quick]     (writes bench/results/study.json)
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from _common import RESULTS, machine
from valverig.physics import robustness as rb
from valverig.physics.parameters import ControllerSettings, PositionerParameters, RigParameters
from valverig.physics.simulate import simulate_batch, warm_up

SEEDS = (1, 2, 3, 4, 5, 6)
ALT_SEEDS = (1, 2, 3, 4)
SAMPLES = 24
BOOT = 2000
STRATS = ("flow_control", "pressure_limitation")
NAMES = {"flow_control": "A", "pressure_limitation": "B"}


# ---------------------------------------------------------------------------------------------
# verdict rules (sec. 8.6 and the alternatives of part 3)

@dataclass(frozen=True)
class Bands:
    name: str
    robust: float = 0.25  # degradation below this (fraction of nominal) ...
    abs_floor_pct: float = 0.25  # ... or an increase below this many % of max torque
    less: float = 0.5
    sensitive: float = 2.0

    def verdict(self, deg: float, inc_pct: float, unstable: bool) -> str:
        if unstable or not math.isfinite(deg):
            return "very_sensitive"
        if deg < self.robust or inc_pct < self.abs_floor_pct:
            return "robust"
        if deg < self.less:
            return "less_sensitive"
        if deg <= self.sensitive:
            return "sensitive"
        return "very_sensitive"


BASE_BANDS = Bands("physics.md sec. 8.6")
ALT_BANDS = (
    Bands("no absolute floor (relative bands only)", abs_floor_pct=0.0),
    Bands("bands x2 (robust < 50 %, less 50-100 %, sensitive 100-400 %)", robust=0.5, less=1.0,
          sensitive=4.0),
    Bands("bands x0.5 (robust < 12.5 %, less 12.5-25 %, sensitive 25-100 %)", robust=0.125,
          less=0.25, sensitive=1.0),
)


def _check_bands_match_the_model() -> None:
    for deg, inc, unst in ((0.1, 1.0, False), (0.3, 1.0, False), (1.0, 1.0, False),
                           (3.0, 1.0, False), (0.3, 0.1, False), (0.1, 1.0, True)):
        assert BASE_BANDS.verdict(deg, inc, unst) == rb.verdict(deg, inc, unst)


# ---------------------------------------------------------------------------------------------
# running a study

@dataclass(frozen=True)
class Variant:
    name: str
    assumption: str
    base: Callable[[], rb.Base]


def _run(base: rb.Base, seeds: tuple[int, ...], samples: int, seed: int = 1,
         rows: tuple[rb.Row, ...] = rb.ROWS) -> dict:
    """Every run of the study for ``base``: nominal and extremes over ``seeds``, ``samples``
    Monte Carlo samples per row; e_rms [%] and stability of each."""
    jobs = []
    for s in STRATS:
        for sd in seeds:
            jobs.append(rb.Job(-1, s, "nominal", 0, 1.0, sd))
    for r, row in enumerate(rows):
        gen = np.random.default_rng([seed, r])
        factors = [row.sample(gen) for _ in range(samples)]
        for s in STRATS:
            for e, f in enumerate(row.extremes):
                for sd in seeds:
                    jobs.append(rb.Job(r, s, "extreme", e, f, sd))
            for i, f in enumerate(factors):
                jobs.append(rb.Job(r, s, "sample", i, f, seed * 100_003 + r * 10_007 + i + 1))
    specs = [rb.job_spec(j, base, rows) for j in jobs]
    results = simulate_batch(specs, record=False)
    out = []
    for j, res in zip(jobs, results, strict=True):
        m = res.metrics
        out.append({"row": j.row, "strategy": j.strategy, "kind": j.kind, "index": j.index,
                    "factor": j.factor, "seed": j.seed, "e": m.torque_rms_error_pct,
                    "unstable": not m.stable})
    return {"runs": out, "seeds": list(seeds), "samples": samples}


def _e(runs, **kw) -> list[tuple[float, bool]]:
    return [(r["e"], r["unstable"]) for r in runs
            if all(r[k] == v for k, v in kw.items())]


def summarise(study: dict, bands: Bands = BASE_BANDS, boot: int = BOOT) -> dict:
    runs = study["runs"]
    rng = np.random.default_rng(20)
    out: dict = {"nominal": {}, "rows": []}
    nom = {}
    for s in STRATS:
        ev = _e(runs, row=-1, strategy=s)
        nom[s] = np.array([v for v, _ in ev])
        out["nominal"][s] = {"mean_pct": float(nom[s].mean()),
                             "seeds_pct": [round(float(v), 3) for v in nom[s]]}
    agree = 0
    for r, row in enumerate(rb.ROWS):
        entry = {"table": row.table, "parameter": row.parameter,
                 "perturbation": row.perturbation, "paper": row.paper}
        for s in STRATS:
            ext = []
            for e_idx in range(len(row.extremes)):
                ev = _e(runs, row=r, strategy=s, kind="extreme", index=e_idx)
                ext.append((np.array([v for v, _ in ev]), any(u for _, u in ev)))

            def verdict_of(n_mean, e_means, unst=ext):
                worst_deg, worst_inc = -math.inf, -math.inf
                for em in e_means:
                    deg = em / n_mean - 1.0
                    if deg > worst_deg:
                        worst_deg, worst_inc = deg, em - n_mean
                return bands.verdict(worst_deg, worst_inc, any(u for _, u in unst)), worst_deg

            v, deg = verdict_of(nom[s].mean(), [a.mean() for a, _ in ext])
            # bootstrap over seeds: nominal and each extreme resampled independently
            counts: dict[str, int] = {}
            for _ in range(boot):
                n_b = rng.choice(nom[s], len(nom[s])).mean()
                e_b = [rng.choice(a, len(a)).mean() if len(a) else math.nan for a, _ in ext]
                vb, _ = verdict_of(n_b, e_b)
                counts[vb] = counts.get(vb, 0) + 1
            smp = _e(runs, row=r, strategy=s, kind="sample")
            ratios = np.array([v_ / nom[s].mean() for v_, u in smp if not u and math.isfinite(v_)])
            n_unst = sum(1 for _, u in smp if u)
            band_share = {}
            if len(smp):
                for v_, u in smp:
                    b = bands.verdict(v_ / nom[s].mean() - 1.0, v_ - nom[s].mean(), u)
                    band_share[b] = band_share.get(b, 0) + 1
                band_share = {k: c / len(smp) for k, c in band_share.items()}
            med = float(np.median(ratios)) if len(ratios) else math.nan
            p95 = float(np.percentile(ratios, 95)) if len(ratios) else math.nan
            n_mean = nom[s].mean()
            entry[s] = {
                "verdict": v, "degradation_pct": 100 * deg,
                "confidence": counts.get(v, 0) / boot,
                "bootstrap": {k: c / boot for k, c in sorted(counts.items())},
                "extremes_pct": [[round(float(x), 3) for x in a] for a, _ in ext],
                "samples": len(smp), "unstable": n_unst, "band_share": band_share,
                "ratio_median": med, "ratio_p95": p95,
                "verdict_median": bands.verdict(med - 1.0, (med - 1.0) * n_mean, False)
                if len(ratios) else None,
                "verdict_p95": bands.verdict(p95 - 1.0, (p95 - 1.0) * n_mean, n_unst > 0)
                if len(ratios) else None,
            }
            agree += int(v == row.paper[s])
        out["rows"].append(entry)
    out["agree"] = agree
    return out


VARIANTS = (
    Variant("torque noise 10 N·m (sigma; 2 N·m nominal)", "noise",
            lambda: rb.Base(rig=RigParameters(torque_noise_nm=10.0))),
    Variant("actuator seals without stiction (static = kinetic = 1500 N)", "friction model",
            lambda: rb.Base(positioner=PositionerParameters(seal_friction_static_n=1500.0))),
    Variant("actuator joints mu_s/mu_k = 0.2/0.15 (lubricated rollers; paper 0.3/0.15)",
            "friction model",
            lambda: rb.Base(positioner=PositionerParameters(joint_friction_static=0.2))),
    Variant("positioner PI 10/rad, 2/(rad s) (detuned; 20 and 10 nominal)",
            "positioner parameters",
            lambda: rb.Base(positioner=PositionerParameters(kp_per_rad=10.0, ki_per_rad_s=2.0))),
    Variant("positioner valve without booster (C_max 6e-8; 1.8e-7 nominal)",
            "positioner parameters",
            lambda: rb.Base(positioner=PositionerParameters(valve_conductance_m3_s_pa=6e-8))),
    Variant("coupling k_c 3e5 N·m/rad and joints k_j 3e7 N/m (x0.3)", "compliance",
            lambda: rb.Base(rig=RigParameters(joint_stiffness_n_m=3e7),
                            positioner=PositionerParameters(coupling_stiffness_nm_rad=3e5))),
    Variant("torque loops tuned faster: B ω_B 2π·4 Hz (1.5), A ωc 2π·6 Hz (3)",
            "controller gains",
            lambda: rb.Base(controller=ControllerSettings(pressure_bandwidth_hz=4.0,
                                                          flow_crossover_hz=6.0))),
)


def _gains_kp_only(b: rb.Base, s: str, f: float | None) -> rb.RunSpec:
    pp = b.positioner
    return rb._spec(b, s, positioner=pp.model_copy(update={"kp_per_rad": pp.kp_per_rad * f}))


def _variant_entry(var: Variant, alt_seeds: tuple[int, ...]) -> dict:
    s = summarise(_run(var.base(), alt_seeds, 0), boot=200)
    return {"name": var.name, "assumption": var.assumption, "agree": s["agree"],
            "nominal": s["nominal"],
            "rows": [{"table": r["table"], "parameter": r["parameter"],
                      **{NAMES[k]: {"verdict": r[k]["verdict"],
                                    "degradation_pct": r[k]["degradation_pct"],
                                    "confidence": r[k]["confidence"]} for k in STRATS}}
                     for r in s["rows"]]}


def add_variants() -> None:
    """Run the variants study.json does not hold yet and add them (``--add-variants``)."""
    path = RESULTS / "study.json"
    out = json.loads(path.read_text())
    have = {v["name"] for v in out["variants"]}
    warm_up()
    for var in VARIANTS:
        if var.name not in have:
            t1 = time.perf_counter()
            out["variants"].append(_variant_entry(var, tuple(out["alt_seeds"])))
            out["wall_s"] += time.perf_counter() - t1
            print(f"{var.name}: {out['variants'][-1]['agree']} of 16", file=sys.stderr)
    path.write_text(json.dumps(out, indent=1) + "\n")


def main() -> None:
    if "--add-variants" in sys.argv:
        add_variants()
        return
    quick = "--quick" in sys.argv
    global SAMPLES, BOOT
    seeds, alt_seeds = (SEEDS[:3], ALT_SEEDS[:2]) if quick else (SEEDS, ALT_SEEDS)
    if quick:
        SAMPLES, BOOT = 4, 200
    _check_bands_match_the_model()
    warm_up()
    t0 = time.perf_counter()
    out: dict = {"machine": machine(), "seeds": list(seeds), "alt_seeds": list(alt_seeds),
                 "samples": SAMPLES}
    base_runs = _run(rb.Base(), seeds, SAMPLES)
    out["base"] = summarise(base_runs)
    print(f"base: {out['base']['agree']} of 16 agree ({time.perf_counter() - t0:.0f} s)",
          file=sys.stderr)
    out["bands"] = [{"name": b.name, "agree": (s := summarise(base_runs, b, boot=200))["agree"],
                     "verdicts": {f"{row['table']} {row['parameter']}": {
                         NAMES[k]: row[k]["verdict"] for k in STRATS} for row in s["rows"]}}
                    for b in ALT_BANDS]
    out["variants"] = []
    for var in VARIANTS:
        t1 = time.perf_counter()
        out["variants"].append(_variant_entry(var, alt_seeds))
        print(f"{var.name}: {out['variants'][-1]['agree']} of 16 "
              f"({time.perf_counter() - t1:.0f} s)", file=sys.stderr)
    # gain scaling: only Kp scaled in the positioner-gain row (Ki kept)
    rows = tuple(replace(r, apply=_gains_kp_only) if r.parameter == "positioner loop gains"
                 else r for r in rb.ROWS)
    s = summarise(_run(rb.Base(), alt_seeds, 0, rows=rows), boot=200)
    out["variants"].append({"name": "positioner gains row scales Kp only (Ki kept)",
                            "assumption": "gain scaling", "agree": s["agree"],
                            "nominal": s["nominal"],
                            "rows": [{"table": r["table"], "parameter": r["parameter"],
                                      **{NAMES[k]: {"verdict": r[k]["verdict"],
                                                    "degradation_pct": r[k]["degradation_pct"],
                                                    "confidence": r[k]["confidence"]}
                                         for k in STRATS}} for r in s["rows"]]})
    out["wall_s"] = time.perf_counter() - t0
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "study.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"done in {out['wall_s']:.0f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
