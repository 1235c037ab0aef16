"""Issue 7: the metric functions against hand-built signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from valverig.criteria import Criteria, evaluate, verdict
from valverig.physics.hysteresis import loop_metrics
from valverig.physics.sequence import (
    ROLE_LOOP,
    ROLE_STEP,
    SequenceError,
    expand,
    parse_sequence,
)
from valverig.physics.step_response import step_metrics

SPAN = 90.0
T = np.arange(0.0, 10.0, 0.002)


def test_first_order_step_gives_its_t63_t86_and_time_constant():
    tau = 0.8
    x = 40.0 + 4.5 * (1.0 - np.exp(-T / tau))
    m = step_metrics(T, x, t_step_s=0.0, setpoint_from_deg=40.0, commanded_deg=44.5,
                     span_deg=SPAN)
    assert m.t63_s == pytest.approx(tau, abs=0.005)
    assert m.t86_s == pytest.approx(2 * tau, abs=0.005)
    assert m.time_constant_s == pytest.approx(tau, rel=1e-3)
    assert m.travel_gain == pytest.approx(1.0, abs=1e-3)
    assert m.overshoot_pct == pytest.approx(0.0, abs=0.01)


def test_pure_dead_time_is_measured():
    td = 0.35
    x = np.where(td > T, 10.0, 12.0)
    m = step_metrics(T, x, t_step_s=0.0, setpoint_from_deg=10.0, commanded_deg=13.0,
                     span_deg=SPAN)
    assert m.dead_time_s == pytest.approx(td, abs=0.003)
    assert m.travel_gain == pytest.approx(2.0 / 3.0, rel=1e-3)
    assert m.t63_s == pytest.approx(td, abs=0.003)


def test_second_order_overshoot_is_measured():
    zeta, wn = 0.3, 6.0
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * T) * (np.cos(wd * T) + zeta / math.sqrt(1 - zeta**2)
                                      * np.sin(wd * T))
    x = 20.0 + 2.0 * y
    m = step_metrics(T, x, t_step_s=0.0, setpoint_from_deg=20.0, commanded_deg=22.0,
                     span_deg=SPAN)
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))  # 37.2 %
    assert m.overshoot_pct == pytest.approx(expected, rel=0.01)
    assert m.settling_time_s is not None and m.settling_time_s > 4.0 / (zeta * wn) * 0.5


def test_hysteresis_loop_of_known_width():
    width = 0.9  # deg: x lags the setpoint by width/2 on the way up and leads on the way down
    s_up = np.linspace(30.0, 60.0, 3000)
    s_dn = s_up[::-1]
    m = loop_metrics(s_up, s_up - width / 2, s_dn, s_dn + width / 2, span_deg=SPAN)
    assert m.dead_band_hysteresis_pct == pytest.approx(100.0 * width / SPAN, rel=1e-6)
    assert m.dynamic_error_band_pct == pytest.approx(100.0 * width / SPAN, rel=1e-6)


def test_loop_ignores_the_first_and_last_ten_percent():
    s_up = np.linspace(30.0, 60.0, 3001)
    s_dn = s_up[::-1]
    x_up = s_up - 0.2
    x_up[s_up < 32.0] = 25.0  # a start transient inside the ignored 10 %
    m = loop_metrics(s_up, x_up, s_dn, s_dn + 0.2, span_deg=SPAN)
    assert m.dead_band_hysteresis_pct == pytest.approx(100.0 * 0.4 / SPAN, rel=1e-3)


def test_step_series_expands_with_known_duration_and_roles():
    steps = parse_sequence([{"type": "step_series", "positions_deg": [45.0],
                             "step_sizes_pct": [1.0, 2.0], "directions": ["up", "down"],
                             "settle_s": 4.0, "reversal_s": 2.0}])
    seq = expand(steps, 90.0)
    n_steps = int(np.sum((seq.roles() == ROLE_STEP) & (seq.t1_s == seq.t0_s)))
    assert n_steps == 8
    assert seq.duration_s == pytest.approx(45.0 / 8.1933 + 4.0 + 8 * 6.0, rel=1e-3)
    loop = expand(parse_sequence([{"type": "ramp_loop", "from_deg": 40, "to_deg": 50,
                                   "speed_deg_s": 0.5}]), 90.0)
    assert int(np.sum(loop.roles() == ROLE_LOOP)) == 2
    assert loop.duration_s == pytest.approx(40 / 8.1933 + 3 * 2.0 + 2 * 20.0, rel=1e-3)


def test_sequence_templates_refuse_bad_input_naming_the_field():
    with pytest.raises(SequenceError) as err:
        expand(parse_sequence([{"type": "step_series", "positions_deg": [88.0],
                                "step_sizes_pct": [5.0]}]), 90.0)
    assert "step_sizes_pct" in str(err.value.issues[0].loc)
    with pytest.raises(SequenceError):
        parse_sequence([{"type": "ramp_loop", "from_deg": 50, "to_deg": 40}])
    with pytest.raises(SequenceError):
        parse_sequence([{"type": "step", "target_deg": 120}])


def test_generic_metric_limits_min_max_nominal_and_marginal():
    c = Criteria.model_validate({"metrics": {
        "torque_margin_min": {"min": 1.25, "marginal": 0.25},
        "step_t63_max_s": {"nominal": 0.5, "tolerance": 0.1, "marginal": 0.02},
    }})
    outcomes = {r["name"]: r["outcome"] for r in evaluate(c, {"torque_margin_min": 1.6,
                                                              "step_t63_max_s": 0.59})}
    assert outcomes == {"torque_margin_min": "pass", "step_t63_max_s": "marginal"}
    res = evaluate(c, {"torque_margin_min": 1.2, "step_t63_max_s": 0.5})
    assert verdict(res) == "fail"
    assert verdict(evaluate(c, {"torque_margin_min": 1.4, "step_t63_max_s": 0.5})) == "marginal"
    with pytest.raises(ValueError, match="unknown metric"):
        Criteria.model_validate({"metrics": {"nonsense": {"max": 1}}})
    with pytest.raises(ValueError, match="min"):
        Criteria.model_validate({"metrics": {"torque_margin_min": {"min": 3, "max": 2}}})


def test_trace_metrics_of_a_simulated_step_series_are_json_safe_and_complete():
    import json

    from valverig.physics import RunSpec, simulate

    seq = parse_sequence([{"type": "step_series", "positions_deg": [45.0],
                           "step_sizes_pct": [5.0], "directions": ["up"], "settle_s": 2.0,
                           "reversal_s": 1.5}])
    res = simulate(RunSpec(sequence=seq))
    tm = res.test_metrics
    json.dumps(tm, allow_nan=False)
    assert len(tm["steps"]) == 2 and tm["strokes"] == [] and tm["loops"] == []
    up = tm["steps"][0]
    assert up["commanded_step_pct"] == pytest.approx(5.0)
    assert 0.5 < up["travel_gain"] < 1.5 and up["t63_s"] < up["t86_s"]
    assert up["window_s"] == pytest.approx(2.0, abs=0.01)
    assert res.trace is not None and np.all(np.isfinite(res.trace["available_torque_nm"]))


def test_available_torque_and_margin_of_a_nominal_stroke():
    from valverig.physics import RunSpec, simulate

    tm = simulate(RunSpec()).test_metrics
    assert [s["direction"] for s in tm["strokes"]] == ["open", "close"]
    # physics.md sec. 9: 9.7 kN·m at breakaway against 5 kN·m, spring ≥ 7.5 kN·m at the ends
    assert 1.2 < tm["torque_margin_min"] < 3.0
    assert tm["stroke_time_max_s"] == pytest.approx(11.0, abs=1.5)
    assert tm["break_away_delay_max_s"] < 2.0


def test_trace_windows_select_exactly_what_the_masks_did():
    """Windows are slices found by bisection on the sorted time (an endurance trace has
    thousands of strokes): the same samples as ``t0 - 1 ns <= t <= t1 + 1 ns``."""
    from valverig.physics.trace_metrics import _Windows

    rng = np.random.default_rng(3)
    t = np.sort(np.round(rng.uniform(0.0, 100.0, 5000), 2))  # sorted, with repeats
    edges = [(float(t[10]), float(t[200])), (float(t[10]) + 5e-10, float(t[200]) - 5e-10),
             (-5.0, 3.0), (99.0, 150.0), (40.0, 39.0), (200.0, 300.0), (-3.0, -1.0)]
    edges += [tuple(sorted(rng.uniform(-1.0, 101.0, 2))) for _ in range(50)]
    for t_sorted in (t, t[::-1].copy()):  # the reversed trace takes the mask path
        w = _Windows(t_sorted)
        assert w.sorted == (t_sorted is t)
        for t0, t1 in edges:
            mask = (t_sorted >= t0 - 1e-9) & (t_sorted <= t1 + 1e-9)
            np.testing.assert_array_equal(t_sorted[w(t0, t1)], t_sorted[mask])


def test_endurance_metrics_of_a_disk_backed_trace_equal_those_in_memory(tmp_path):
    """The worker keeps the metrics' samples in a scratch file and evaluates its map."""
    from scipy.signal import lfilter

    from valverig.physics.trace_metrics import trace_metrics
    from valverig.worker.metric_buffer import MetricBuffer

    seq = expand(parse_sequence([{"type": "cycles", "count": 4}]), SPAN)
    t = np.arange(0.0, seq.duration_s + 2.0, 0.002)
    sp = np.asarray(seq.setpoint_deg(t), dtype=float)
    a = 1.0 - math.exp(-0.002 / 0.3)
    x = lfilter([a], [1.0, a - 1.0], sp)
    mref = 1500.0 + 30.0 * np.abs(x - 45.0)
    rows = np.column_stack([t, sp, x, mref, 0.97 * mref, np.full(len(t), 5000.0)])
    names = ("time_s", "setpoint_deg", "angle_deg", "torque_ref_nm", "torque_nm",
             "available_torque_nm")
    in_memory = trace_metrics({c: rows[:, j] for j, c in enumerate(names)}, seq)
    with MetricBuffer(6, tmp_path) as buf:
        for k in range(0, len(rows), 50):
            buf.append(rows[k:k + 50])
        cols = buf.array()
        assert isinstance(cols, np.memmap)
        on_disk = trace_metrics({c: cols[:, j] for j, c in enumerate(names)}, seq)
        del cols
    assert on_disk == in_memory
    assert in_memory["cycles_completed"] == 4 and len(in_memory["strokes"]) == 8
    # the measured torque is 3 % under the reference: each stroke's RMS error is 3 % of the
    # reference over the stroke relative to the run's maximum
    assert all(0.0 < s["torque_rms_error_pct"] <= 3.0 + 1e-9 for s in in_memory["strokes"])
