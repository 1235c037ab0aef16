"""Campaign definitions (physics.md sec. 8.6): chunked execution gives exactly the numbers of
the CLI's robustness study, whatever the split; custom rows; validation."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from valverig.physics import campaign as pc
from valverig.physics import robustness as rb
from valverig.physics.profiles import builtin_profile

SEQ = [{"type": "ramp", "target_deg": 12.0}]


def _definition(**kw) -> pc.CampaignDefinition:
    rows = tuple(r for r in pc.DEFAULT_ROWS if r.key in ("IV-positioner-gains", "V-friction"))
    args = {"profile": builtin_profile("paper-nominal").to_dict(), "samples_per_row": 3,
            "seed": 4, "sequence": SEQ, "rows": rows}
    args.update(kw)
    return pc.CampaignDefinition(**args)


def _run(d: pc.CampaignDefinition, sizes: list[int]) -> dict[int, list]:
    out: dict[int, list] = {}
    a = 0
    js = d.model_dump(mode="json")
    k = 0
    while a < d.total_units:
        b = min(a + sizes[k % len(sizes)], d.total_units)
        for r in pc.run_chunk(js, a, b):
            assert r[0] not in out
            out[r[0]] = r
        a, k = b, k + 1
    return out


def test_default_rows_are_the_studys_rows():
    assert len(pc.DEFAULT_ROWS) == len(rb.ROWS) == 8
    for mine, theirs in zip(pc.DEFAULT_ROWS, rb.ROWS, strict=True):
        row = pc.study_row(mine)
        assert (row.table, row.parameter, row.perturbation, row.extremes, row.paper) == (
            theirs.table, theirs.parameter, theirs.perturbation, theirs.extremes, theirs.paper)
        # the same draws from the same generator
        import numpy as np
        g1, g2 = np.random.default_rng([3, 1]), np.random.default_rng([3, 1])
        assert [row.sample(g1) for _ in range(5)] == [theirs.sample(g2) for _ in range(5)]


def test_chunked_campaign_reproduces_the_cli_study_exactly():
    d = _definition()
    results = _run(d, [5, 2, 7])
    assert sorted(results) == list(range(d.total_units))
    mine = pc.summarise(d, results)
    ref = rb.run_study(samples=3, seed=4, base=d.base, rows=d.study_rows)
    assert mine["nominal"] == ref["nominal"]
    assert mine["agreement"] == ref["agreement"]
    for a, b in zip(mine["rows"], ref["rows"], strict=True):
        for s in ("flow_control", "pressure_limitation"):
            for k in ("degradation_pct", "verdict", "unstable_count", "samples", "ratio_median",
                      "ratio_p95", "ratio_worst", "extremes"):
                assert a[s][k] == b[s][k], (a["parameter"], s, k)


def test_split_does_not_change_a_number():
    d = _definition(strategies=("pressure_limitation",))
    assert _run(d, [1]) == _run(d, [100]) == _run(d, [3, 4])


def test_partial_results_give_no_verdict_yet():
    d = _definition(strategies=("pressure_limitation",))
    results = pc.run_chunk(d.model_dump(mode="json"), 0, 5)
    s = pc.summarise(d, {r[0]: r for r in results})
    assert s["units_done"] == 5
    assert all(r["pressure_limitation"]["verdict"] is None for r in s["rows"])


def test_custom_generic_row_perturbs_the_named_field():
    row = pc.PerturbationRow(key="pump", table="V", parameter="rig.pump_flow_l_min",
                             extremes=(0.5, 1.5), distribution="uniform", low=0.5, high=1.5)
    d = _definition(rows=(row,), strategies=("pressure_limitation",), samples_per_row=1)
    job = next(j for j in d.jobs if j.kind == "extreme" and j.index == 1)
    spec = rb.job_spec(job, d.base, d.study_rows)
    assert spec.rig.pump_flow_l_min == pytest.approx(1.5 * 12.0)


@pytest.mark.parametrize(("patch", "needle"), [
    ({"parameter": "bogus"}, "unknown"),
    ({"parameter": "rig.adjustable_compliance"}, "not a numeric field"),
    ({"low": 2.0, "high": 1.0}, "must not be below"),
    ({"extremes": (None, 2.0)}, "only for the compliance"),
    ({"distribution": "log_uniform", "low": 0.0}, "low > 0"),
    ({"paper": {"flow_control": "meh"}}, "is not one of"),
])
def test_perturbation_row_validation(patch, needle):
    base = {"key": "k", "table": "V", "parameter": "valve_bandwidth", "extremes": (0.8, 1.2),
            "low": 0.8, "high": 1.2}
    with pytest.raises(ValidationError, match=needle):
        pc.PerturbationRow(**{**base, **patch})


def test_chunk_plan_covers_every_unit_once():
    plan = pc.chunk_plan(19, 4)
    assert [(c.start, c.stop) for c in plan] == [(0, 4), (4, 8), (8, 12), (12, 16), (16, 19)]
    with pytest.raises(ValueError):
        pc.chunk_plan(5, 0)
