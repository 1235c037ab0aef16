"""Batch equals single calls; determinism; RK4 step halving; the Radau validation variant."""

from __future__ import annotations

import dataclasses

import numpy as np

from valverig.physics import RunSpec, SimOptions, simulate, simulate_batch
from valverig.physics.validation import radau_validation


def test_one_batch_of_n_equals_n_single_calls_bit_for_bit():
    specs = [RunSpec(strategy=s, options=SimOptions(seed=seed))
             for s, seed in (("pressure_limitation", 3), ("flow_control", 4),
                             ("pressure_limitation", 5))]
    batch = simulate_batch(specs, record=True, workers=2)
    for spec, b in zip(specs, batch, strict=True):
        single = simulate(spec, record=True)
        assert b.spec is spec or b.spec == spec
        assert dataclasses.asdict(single.metrics) == dataclasses.asdict(b.metrics)
        for name, arr in single.trace.items():
            np.testing.assert_array_equal(arr, b.trace[name], err_msg=name)


def test_same_seed_same_numbers_other_seed_other_numbers():
    a = simulate(RunSpec(options=SimOptions(seed=7)), record=False).metrics
    b = simulate(RunSpec(options=SimOptions(seed=7)), record=False).metrics
    c = simulate(RunSpec(options=SimOptions(seed=8)), record=False).metrics
    assert a == b
    assert a.torque_rms_error_pct != c.torque_rms_error_pct


def test_step_halving_moves_the_six_seed_mean_by_less_than_ten_percent():
    for strategy in ("pressure_limitation", "flow_control"):
        means = []
        for h in (1e-4, 5e-5):
            specs = [RunSpec(strategy=strategy, options=SimOptions(seed=s, dt_s=h))
                     for s in range(1, 7)]
            res = simulate_batch(specs, workers=2)
            means.append(np.mean([r.metrics.torque_rms_error_pct for r in res]))
        assert abs(means[1] - means[0]) / means[0] < 0.10, (strategy, means)


def test_radau_validation_variant_agrees_within_tolerance():
    # physics.md sec. 8.5: |ΔM_c|, |ΔMfeed| <= 0.1 % of max Mref (5 N·m), |ΔP_n| <= 0.1 bar;
    # the moving phase starts at t = 1 s (the full 1-6 s window is in bench/validation.py)
    r = radau_validation(1.0, 1.25)
    assert len(r.time_s) > 100
    assert r.max_meter_diff_nm <= 5.0
    assert r.max_mfeed_diff_nm <= 5.0
    assert r.max_pn_diff_bar <= 0.1
    # the trajectories really move: the valve is ramping and the torque changes
    assert np.ptp(r.meter_torque_radau_nm) > 50.0
