"""Full-model tracking of the paper's profiles (issue 2 acceptance; physics.md sec. 10)."""

from __future__ import annotations

import numpy as np

from valverig.physics import PositionerParameters, RunSpec, builtin_profile, simulate


def test_strategy_b_tracks_paper_nominal_within_3_percent(nominal_b):
    m = nominal_b.metrics
    assert m.stable
    assert m.torque_rms_error_pct < 3.0
    # the reference model reaches about 1.5 % (physics.md sec. 10)
    assert 0.7 < m.torque_rms_error_pct < 2.5
    assert m.torque_peak_error_pct < 20.0


def test_strategy_a_tracks_paper_nominal_within_5_percent(nominal_a):
    m = nominal_a.metrics
    assert m.stable
    assert m.torque_rms_error_pct < 5.0
    assert m.torque_rms_error_pct > 2.0  # A is the less accurate strategy (about 3.1 %)


def test_both_strategies_stay_off_the_travel_stops_during_the_ramps(nominal_a, nominal_b):
    assert nominal_b.metrics.time_on_stops_s == 0.0
    assert nominal_a.metrics.time_on_stops_s == 0.0


def test_strategy_b_tracks_table1_min_with_adjustable_compliance():
    prof = builtin_profile("table1-min")
    r = simulate(RunSpec(strategy="pressure_limitation", profile=prof,
                         positioner=PositionerParameters().scaled(0.2)), record=False)
    assert r.metrics.stable
    assert r.metrics.torque_rms_error_pct < 3.0


def test_nominal_run_lasts_the_sequence_and_strokes_take_about_eleven_seconds(nominal_b):
    assert abs(nominal_b.simulated_s - 24.97) < 0.01
    strokes = nominal_b.metrics.stroke_times_s
    assert len(strokes) == 2
    assert all(s is not None and 10.9 < s < 12.5 for s in strokes)
    assert nominal_b.metrics.final_position_error_deg < 1.0


def test_measured_torque_follows_the_reference_in_the_trace(nominal_b):
    tr = nominal_b.trace
    moving = np.r_[False, np.abs(np.diff(tr["setpoint_deg"])) > 0]
    err = np.abs(tr["torque_ref_nm"][moving] - tr["torque_nm"][moving])
    assert np.median(err) < 100.0
    # strategy B stays on the annulus at 41.9-152.8 bar while opening (sec. 4.7)
    opening = moving & (np.r_[0, np.diff(tr["setpoint_deg"])] > 0)
    p = tr["pressure_bar"][opening]
    assert 35 < p.min() < 50 and 145 < p.max() < 160


def test_peak_pressure_matches_the_profile_need(nominal_b):
    # Pstat max on the annulus is 152.8 bar at the open end; B adds a bounded correction
    assert 150.0 < nominal_b.metrics.peak_pressure_bar < 175.0
