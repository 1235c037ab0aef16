"""The robustness study (Tables IV and V): what physics.md sec. 8.6 says the model must
reproduce, and the report's structure."""

from __future__ import annotations

from valverig.physics.robustness import ROWS, VERDICTS, run_study, total_runs, verdict


def test_no_unstable_strategy_b_sample_in_the_gain_and_compliance_rows():
    rows = tuple(r for r in ROWS if "compliance" in r.parameter or "gains" in r.parameter)
    assert len(rows) == 3
    study = run_study(samples=3, seed=11, strategies=("pressure_limitation",), rows=rows)
    for row in study["rows"]:
        b = row["pressure_limitation"]
        assert b["unstable_count"] == 0, row["parameter"]
        assert not any(e["unstable"] for e in b["extremes"]), row["parameter"]
        assert b["verdict"] in VERDICTS
        assert b["samples"] == 3


def test_verdict_bands():
    assert verdict(0.10, 5.0, False) == "robust"
    assert verdict(3.0, 0.1, False) == "robust"  # below 0.25 % of max torque
    assert verdict(0.3, 1.0, False) == "less_sensitive"
    assert verdict(1.5, 1.0, False) == "sensitive"
    assert verdict(2.5, 1.0, False) == "very_sensitive"
    assert verdict(0.0, 0.0, True) == "very_sensitive"


def test_total_runs_counts_nominal_extremes_and_samples():
    assert total_runs(0) == 2 * (3 + 8 * 6)
    assert total_runs(10) == 2 * (3 + 8 * 16)
