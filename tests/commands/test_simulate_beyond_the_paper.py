"""``valverig simulate`` on profiles and runs beyond the paper's: JSON of an unstable run, the
default actuator sized to the whole curve, the last stroke timed after the sequence's end
(the settle tail), memory, the control rate, the progress bar, wide tables, one line per
error. Each test names the defect of the audit it guards (items 1-8)."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner

from valverig.cli import app
from valverig.commands import simulation as cli_sim
from valverig.config import get_settings
from valverig.physics import (
    PositionerParameters,
    RigParameters,
    RunSpec,
    SimOptions,
    builtin_profile,
    default_actuator,
    load_profile,
    simulate,
)
from valverig.physics.errors import Issue, ProfileError
from valverig.physics.metrics import (
    MT_EMAX,
    MT_MMAX,
    MT_N,
    MT_STABLE,
    MT_SUM_E2,
    NMT,
    metrics_from_arrays,
)
from valverig.physics.sequence import Cycles, Hold, Ramp, expand
from valverig.physics.simulate import METRIC_CHANNELS, SETTLE_MAX_S, prepare
from valverig.worker.metric_buffer import MetricBuffer

runner = CliRunner()
HEADER = "angle_deg,opening_torque_nm,closing_torque_nm\n"
SHORT = [{"type": "hold", "duration_s": 0.5},
         {"type": "ramp", "target_deg": 30.0, "speed_deg_s": 8.0}]


def _csv(tmp_path, name: str, rows: str):
    f = tmp_path / f"{name}.csv"
    f.write_text(HEADER + rows)
    return f


@pytest.fixture
def flat(tmp_path):
    """The audit's mid-heavy profile: 3000 N·m flat over an 80-deg run."""
    return _csv(tmp_path, "flat", "0,3000,3000\n80,3000,3000\n")


@pytest.fixture
def short_seq(tmp_path):
    f = tmp_path / "short.json"
    f.write_text(json.dumps(SHORT))
    return f


@pytest.fixture
def fresh_settings():
    """``get_settings`` reads the environment once per process: read it again here, and
    again after the test (the monkeypatched variables are undone by then)."""
    get_settings.cache_clear()
    yield
    get_settings.cache_clear()


# item 1: an unstable run's metrics are JSON ---------------------------------------------------

def test_metrics_of_an_unstable_run_are_plain_json_values():
    seq = expand([Ramp(target_deg=90.0)], 90.0)
    mt = np.zeros(NMT)
    mt[MT_MMAX], mt[MT_STABLE], mt[MT_N], mt[MT_SUM_E2], mt[MT_EMAX] = 5000.0, 1.0, 10, 5.0, 1.5
    m = metrics_from_arrays(mt, np.array([np.nan]), seq)
    assert m.stable is False  # e_max >= 100 %: a plain bool, not numpy.bool_
    json.dumps(m.to_dict(), allow_nan=False)
    # a diverged run: the sums are not finite; the stored dict says null, never NaN
    mt[MT_STABLE], mt[MT_SUM_E2], mt[MT_EMAX] = 0.0, np.inf, np.nan
    d = metrics_from_arrays(mt, np.array([np.nan]), seq).to_dict()
    assert d["stable"] is False and d["torque_rms_error_pct"] is None
    assert d["stroke_times_s"] == [None]
    json.dumps(d, allow_nan=False)


def test_simulate_json_of_an_unstable_run(tmp_path):
    """10 N·m, far below the rig's friction: the run is unstable (e_max >= 100 %)."""
    f = _csv(tmp_path, "ten", "0,10,10\n90,10,10\n")
    res = runner.invoke(app, ["simulate", "--profile", str(f), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["metrics"]["stable"] is False
    json.dumps(out, allow_nan=False)
    # item 2: one warning line, the floor from the rig's seal friction and lever arm
    floor = default_actuator.rig_friction_floor_nm(RigParameters(), 90.0)
    rig = RigParameters()
    assert floor == pytest.approx(250.0 * 0.1714, rel=2e-3)  # τ(+45 deg), physics.md sec. 10
    assert rig.seal_friction_kinetic_n == 250.0
    warning = [ln for ln in res.output.splitlines() if ln.startswith("warning:")]
    # one line per reason: the rig's friction, and strategy B's oil-only node at s_M 0.002
    assert len(warning) == 2 and "friction floor of 43 N·m" in warning[0]
    assert "cannot emulate" in warning[0] and "nearly oil-only" in warning[1]


# item 2: the default actuator sized to the whole curve ----------------------------------------

def test_paper_shapes_keep_the_actuator_scaled_by_max_torque_exactly():
    rig = RigParameters()
    for name in ("paper-nominal", "table1-nominal", "table1-min", "table1-max"):
        prof = builtin_profile(name)
        assert default_actuator.actuator_scale(prof, rig) == prof.max_torque_nm / 5000.0
    spec, warnings = cli_sim.cli_run_spec(profile="table1-min", strategy="pressure_limitation",
                                          cycles=1, seed=1, pressure_limit_bar=250.0)
    assert spec.positioner == PositionerParameters().scaled(0.2) and warnings == []


def test_a_flat_profile_gets_an_actuator_with_the_paper_nominal_margins(flat):
    prof = load_profile(str(flat))
    rig = RigParameters()
    s = default_actuator.actuator_scale(prof, rig)
    assert s == pytest.approx(1.148, abs=0.002)  # max/5000 would be 0.6: 0.82x the torque
    m_o, m_c = default_actuator.torque_margins(prof, PositionerParameters().scaled(s))
    ref_o, ref_c = default_actuator.paper_nominal_margins()
    assert (ref_o, ref_c) == pytest.approx((1.560, 1.680), abs=1e-3)
    assert m_o == pytest.approx(ref_o, rel=1e-9) and m_c >= ref_c
    res = runner.invoke(app, ["simulate", "--profile", str(flat), "--json"])
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)["metrics"]
    # with max/5000 the valve stuck at 9 deg: strokes null, 159 % peak error, unstable
    assert m["stable"] is True
    assert all(t is not None and 9.0 < t < 10.5 for t in m["stroke_times_s"])
    assert m["torque_peak_error_pct"] < 25.0 and m["torque_rms_error_pct"] < 4.0
    assert m["torque_margin_min"] >= 1.5


def test_a_profile_without_torque_is_refused_naming_it(tmp_path):
    f = _csv(tmp_path, "zero", "0,0,0\n90,0,0\n")
    res = runner.invoke(app, ["simulate", "--profile", str(f)])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and str(f) in lines[0] and "no torque" in lines[0]
    assert "s_m" not in res.output and "Traceback" not in res.output


# item 3: the last stroke is timed when the valve arrives --------------------------------------

def test_the_last_stroke_is_timed_after_the_sequence_ends():
    # the positioner valve of physics.md sec. 6.3 without its volume booster (C_max = 6e-8):
    # the actuator lags the setpoint, so its closing stroke ends after the sequence does
    # (the default actuator's closing stroke may end before it, issue 20)
    lagging = PositionerParameters(valve_conductance_m3_s_pa=6e-8)
    r = simulate(RunSpec(positioner=lagging, options=SimOptions(seed=2)), record=True)
    ramp_s = 90.0 / (0.143 * 180.0 / math.pi)
    times = r.metrics.stroke_times_s
    assert len(times) == 2 and all(t is not None for t in times)  # was [10.93, null]
    assert ramp_s < times[1] < ramp_s + SETTLE_MAX_S  # the valve arrived after the setpoint
    # the sequence, its duration and simulated_s are physics.md's; the tail is reported apart
    assert r.sequence.duration_s == pytest.approx(24.96918, abs=1e-5)
    assert r.simulated_s == pytest.approx(24.97, abs=1e-9)
    assert 0.0 < r.settle_s <= times[1] - ramp_s + 0.002
    assert r.trace["time_s"][-1] == pytest.approx(r.simulated_s + r.settle_s - 0.002)
    # the trace metrics see the same arrival; the final error is the sequence's end
    assert [s["stroke_time_s"] for s in r.test_metrics["strokes"]] == pytest.approx(times)
    n_seq = prepare(r.spec).n_seq
    tr = r.trace
    assert r.metrics.final_position_error_deg == pytest.approx(
        abs(tr["setpoint_deg"][n_seq - 1] - tr["angle_deg"][n_seq - 1]), abs=1e-9)


def test_every_cycle_completes_when_the_last_close_lags():
    r = simulate(RunSpec(sequence=[Cycles(count=2)], options=SimOptions(seed=3)), record=True)
    assert all(t is not None for t in r.metrics.stroke_times_s)  # was [..., null]
    assert r.test_metrics["cycles_completed"] == 2  # was 1
    assert r.simulated_s == pytest.approx(expand([Cycles(count=2)], 90.0).duration_s, abs=2e-3)


def test_a_valve_that_never_arrives_still_has_no_stroke_time(flat):
    prof = load_profile(str(flat))  # the actuator of max/5000: the valve sticks at 9 deg
    r = simulate(RunSpec(profile=prof, positioner=PositionerParameters().scaled(0.6)),
                 record=False)
    assert r.metrics.stroke_times_s == [None, None]
    assert r.settle_s == pytest.approx(SETTLE_MAX_S)  # the whole tail, then given up


def test_a_sequence_ending_with_a_hold_has_no_settle_tail():
    prep = prepare(RunSpec(sequence=[Hold(duration_s=1.0), Ramp(target_deg=10.0),
                                     Hold(duration_s=1.0)]))
    assert prep.n_ctrl == prep.n_seq
    r = simulate(prep.spec, record=False)
    assert r.settle_s == 0.0


# item 4: memory ------------------------------------------------------------------------------

def test_streamed_trace_metrics_equal_those_of_the_recorded_trace(tmp_path):
    spec = RunSpec(strategy="flow_control", options=SimOptions(seed=2))
    full = simulate(spec, record=True)
    with MetricBuffer(len(METRIC_CHANNELS), tmp_path) as rows:
        streamed = simulate(spec, record=False, metric_rows=rows)
        assert rows.on_disk and rows.rows == len(full.trace["time_s"])
    assert streamed.trace is None
    assert streamed.test_metrics == full.test_metrics
    assert streamed.metrics == full.metrics


def test_simulate_keeps_the_trace_only_for_a_plot():
    kw = dict(profile="paper-nominal", strategy="pressure_limitation", cycles=1, seed=1,
              pressure_limit_bar=250.0, sequence=SHORT)
    r = cli_sim.run_cli_simulation(**kw)
    assert r.trace is None and r.test_metrics is not None  # metrics without the trace
    assert cli_sim.run_cli_simulation(**kw, record=True).trace is not None


def test_a_plot_too_large_for_memory_is_refused_up_front(tmp_path, monkeypatch):
    monkeypatch.setattr(cli_sim, "_memory_available_bytes", lambda: 2 * 10**9)
    png = tmp_path / "x.png"
    res = runner.invoke(app, ["simulate", "--cycles", "10000", "--plot", str(png)])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "--plot" in lines[0] and "GB" in lines[0]
    assert "127,346,647 samples" in lines[0]  # 10000 cycles at 500 Hz
    assert not png.exists()


def test_running_out_of_memory_is_one_line(monkeypatch):
    def boom(*_a, **_k):
        raise MemoryError

    monkeypatch.setattr(cli_sim, "simulate_cli_spec", boom)
    res = runner.invoke(app, ["simulate", "--json"])
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == ["error: out of memory: the run does not fit"]


# item 5: VALVERIG_CONTROL_RATE_HZ -------------------------------------------------------------

def test_the_control_rate_setting_applies_to_simulate(short_seq, monkeypatch, fresh_settings):
    base = runner.invoke(app, ["simulate", "--sequence", str(short_seq), "--json"])
    assert base.exit_code == 0, base.output
    monkeypatch.setenv("VALVERIG_CONTROL_RATE_HZ", "1000")
    get_settings.cache_clear()
    fast = runner.invoke(app, ["simulate", "--sequence", str(short_seq), "--json"])
    assert fast.exit_code == 0, fast.output
    a, b = json.loads(base.stdout), json.loads(fast.stdout)
    assert a["metrics"]["torque_rms_error_pct"] != b["metrics"]["torque_rms_error_pct"]
    spec, _ = cli_sim.cli_run_spec(profile="paper-nominal", strategy="pressure_limitation",
                                   cycles=1, seed=1, pressure_limit_bar=250.0)
    assert spec.controller.rate_hz == 1000.0


def test_the_control_rate_setting_applies_to_robustness(monkeypatch, fresh_settings):
    seen = {}

    def study(**kw):
        seen["rate"] = kw["base"].controller.rate_hz
        return _STUDY

    monkeypatch.setenv("VALVERIG_CONTROL_RATE_HZ", "1000")
    monkeypatch.setattr("valverig.physics.robustness.run_study", study)
    res = runner.invoke(app, ["robustness", "--samples", "0", "--json"])
    assert res.exit_code == 0, res.output
    assert seen["rate"] == 1000.0


# item 6: a progress bar ----------------------------------------------------------------------

def test_the_simulator_reports_its_progress_without_changing_a_number():
    calls = []
    spec = RunSpec(sequence=[Cycles(count=2)])
    r = simulate(spec, record=False, progress=lambda done, total: calls.append((done, total)))
    assert len(calls) >= 20  # every 2 s of the 50 s
    done = [c[0] for c in calls]
    assert done == sorted(done) and calls[-1] == (r.simulated_s, r.simulated_s)
    assert simulate(spec, record=False).metrics == r.metrics


def test_simulate_draws_a_progress_bar_on_a_terminal(short_seq, monkeypatch):
    buf = io.StringIO()
    monkeypatch.setattr(cli_sim, "err_console", Console(file=buf, force_terminal=True,
                                                        width=120))
    monkeypatch.setattr(cli_sim, "PROGRESS_AFTER_S", 0.0)
    res = runner.invoke(app, ["simulate", "--sequence", str(short_seq), "--json"])
    assert res.exit_code == 0, res.output
    assert "s simulated" in buf.getvalue() and "━" in buf.getvalue()


# item 7: full words in a piped table ---------------------------------------------------------

_VERDICT = {"degradation_pct": 250.0, "unstable_count": 0, "unstable_fraction": 0.0,
            "samples": 0, "verdict": "very_sensitive"}
_STUDY = {
    "rows": [{"table": t, "parameter": "friction (yoke joints, seals unchanged)",
              "perturbation": "mu_s, mu_k x0 / x2 (factor ~ U[0, 2])",
              "flow_control": _VERDICT, "pressure_limitation": _VERDICT,
              "paper": {"flow_control": "very_sensitive", "pressure_limitation": "robust"}}
             for t in ("IV", "V")],
    "nominal": {"flow_control": {"torque_rms_error_pct": 3.4},
                "pressure_limitation": {"torque_rms_error_pct": 1.5}},
    "agreement": {"agree": 1, "of": 4},
}


def test_robustness_prints_whole_words_when_piped(monkeypatch):
    monkeypatch.setattr("valverig.physics.robustness.run_study", lambda **kw: _STUDY)
    res = runner.invoke(app, ["robustness", "--samples", "0"])
    assert res.exit_code == 0, res.output
    assert "…" not in res.stdout
    assert res.stdout.count("very_sensitive") == 2 * 3  # both tables, A, B and the paper's A
    assert "friction (yoke joints, seals unchanged)" in res.stdout


# item 8: one line, each problem once ---------------------------------------------------------

def test_a_csv_angle_error_is_reported_once(tmp_path):
    f = _csv(tmp_path, "dup", "0,100,100\n30,100,100\n45,100,100\n45,100,100\n90,100,100\n")
    res = runner.invoke(app, ["simulate", "--profile", str(f)])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "angle_deg" in lines[0]
    parts = lines[0].removeprefix("error: ").split("; ")
    assert len(parts) == len(set(parts))  # both runs share the angle column: said once


def test_error_line_keeps_distinct_issues_in_order():
    a = Issue(("opening",), "angles must increase strictly (45 then 45)", 5, "angle_deg")
    b = Issue(("closing",), "torque must be finite", 3, "closing_torque_nm")
    err = ProfileError([a, b, a])
    assert cli_sim.error_line(err) == f"{a}; {b}"
    assert cli_sim.error_line(ValueError("x; y; x")) == "x; y"


def test_strategy_b_warns_about_torques_below_its_pressure_floor(tmp_path):
    from valverig.physics.emulation_range import strategy_b_limits

    rig = RigParameters(pressure_limit_bar=400)
    for name in ("paper-nominal", "table1-min", "table1-nominal", "table1-max"):
        assert strategy_b_limits(builtin_profile(name), rig) == []
    light_close = _csv(tmp_path, "c7", "0,5000,714\n45,2000,286\n90,5000,714\n")
    tiny = _csv(tmp_path, "c200", "0,200,200\n45,100,100\n90,200,200\n")
    for f, expected in ((light_close, "pressure floor (11.3 bar g): on the closing run"),
                        (tiny, "nearly oil-only")):
        _, warnings = cli_sim.cli_run_spec(profile=str(f), strategy="pressure_limitation",
                                           cycles=1, seed=1, pressure_limit_bar=250.0)
        assert any(expected in w for w in warnings), warnings
        _, a_warnings = cli_sim.cli_run_spec(profile=str(f), strategy="flow_control",
                                             cycles=1, seed=1, pressure_limit_bar=250.0)
        assert not any("pressure floor" in w for w in a_warnings)


def test_strategy_a_starts_within_the_pressure_limit(tmp_path):
    # 8000 N·m needs 244.5 bar: within the limit, but with A's 10-bar cap back-pressure the
    # start state had put the annulus at 267 bar
    f = _csv(tmp_path, "u8000", "0,8000,8000\n45,3000,3000\n90,6400,5120\n")
    spec, _ = cli_sim.cli_run_spec(profile=str(f), strategy="flow_control", cycles=1, seed=1,
                                   pressure_limit_bar=250.0)
    from dataclasses import replace

    r = simulate(replace(spec, sequence=[Hold(duration_s=0.2)]), record=True)
    for ch in ("pressure_annulus_bar", "pressure_cap_bar", "pressure_bar"):
        assert r.trace[ch][0] <= 250.0 + 1e-9, ch
    assert r.metrics.peak_pressure_bar <= 250.0 + 1e-9
