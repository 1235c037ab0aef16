"""The simulation CLI: JSON contract, plots, and one clear line for bad input."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from valverig.cli import app

runner = CliRunner()


def test_simulate_json_has_the_documented_keys(tmp_path):
    png = tmp_path / "run.png"
    res = runner.invoke(app, ["simulate", "--profile", "paper-nominal", "--strategy",
                              "pressure_limitation", "--seed", "2", "--json", "--plot", str(png)])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert set(out) == {"strategy", "profile", "simulated_s", "wall_s", "metrics"}
    assert set(out["metrics"]) >= {
        "torque_rms_error_nm", "torque_rms_error_pct", "torque_peak_error_pct",
        "stroke_times_s", "final_position_error_deg", "overshoot_deg", "peak_pressure_bar",
        "stable"}
    assert out["metrics"]["stable"] is True
    assert out["metrics"]["torque_rms_error_pct"] < 3.0
    # issue 7: the test-type metrics of the one shared module, per stroke and as scalars
    assert len(out["metrics"]["strokes"]) == 2 and out["metrics"]["torque_margin_min"] > 1.2
    assert abs(out["simulated_s"] - 24.97) < 0.01
    assert 0 < out["wall_s"] < out["simulated_s"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_refuses_a_profile_the_rig_cannot_reach():
    res = runner.invoke(app, ["simulate", "--profile", "table1-max", "--json"])
    assert res.exit_code == 2
    assert "305.6 bar" in res.output
    assert "Traceback" not in res.output


def test_simulate_reports_a_bad_csv_with_line_and_column(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("angle_deg,opening_torque_nm,closing_torque_nm\n0,10,10\n90,x,1\n")
    res = runner.invoke(app, ["simulate", "--profile", str(f)])
    assert res.exit_code == 2
    assert "line 3, column opening_torque_nm" in res.output
    assert "Traceback" not in res.output


def test_simulate_refuses_an_unknown_strategy_and_profile():
    res = runner.invoke(app, ["simulate", "--strategy", "magic"])
    assert res.exit_code == 2 and "--strategy" in res.output
    res = runner.invoke(app, ["simulate", "--profile", "no-such-valve"])
    assert res.exit_code == 2 and "neither a built-in profile" in res.output


def test_analyze_json_contract(tmp_path):
    png = tmp_path / "a.png"
    res = runner.invoke(app, ["analyze", "--json", "--plot", str(png)])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert len(out["transmission"]) == 91
    assert {"angle_deg", "alpha_rad", "cylinder_length_m", "tau_m"} <= set(out["transmission"][0])
    assert len(out["pressure_for_torque"]) == 3
    rv = out["relief_valve"]
    assert abs(rv["zeta"] - 0.7965) < 1e-3
    assert {"strategy_b_150bar", "strategy_a_mid_run"} <= set(out["krig_rot_nm_rad"])
    assert "flow_budget" in out
    assert png.stat().st_size > 10_000


def test_robustness_json_reports_every_row_beside_the_paper():
    res = runner.invoke(app, ["robustness", "--samples", "0", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert len(out["rows"]) == 8
    verdicts = {"robust", "less_sensitive", "sensitive", "very_sensitive"}
    for row in out["rows"]:
        assert row["table"] in ("IV", "V")
        for s in ("flow_control", "pressure_limitation"):
            assert row[s]["verdict"] in verdicts
            assert "degradation_pct" in row[s] and "unstable_fraction" in row[s]
            assert row["paper"][s] in verdicts
    assert 0 <= out["agreement"]["agree"] <= 16
    assert set(out["nominal"]) == {"flow_control", "pressure_limitation"}
