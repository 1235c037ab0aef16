"""Reference numbers of physics.md sec. 10 that come from the dynamic model."""

from __future__ import annotations

import numpy as np

from valverig.physics import RunSpec, simulate
from valverig.physics.sequence import Cycles


def test_initial_air_chamber_is_at_the_frictionless_balance(nominal_b):
    # sec. 10: initial air chamber 4.44 bar g
    assert abs(nominal_b.trace["air_pressure_bar"][0] - 4.44) < 0.01


def test_open_end_reversal_lowers_the_torque_then_switches_to_the_cap(nominal_b):
    tr = nominal_b.trace
    t = tr["time_s"]
    t_hold = 1.0 + 10.98459
    m = (t >= t_hold) & (t < t_hold + 2.0)
    dist = tr["valve_command"][m]
    assert dist[0] == 1.0 and dist[-1] == -1.0  # annulus, then cap
    tt = t[m] - t_hold
    switch = tt[np.flatnonzero(dist != 1.0)[0]]
    assert 0.8 < switch < 1.5  # R0 0.3 s + R1 0.5 s ramp + settling (sec. 8.2: 1.30 s)
    # on the old chamber the torque falls to the new run's static pressure: about 1567 N·m
    before = tr["torque_nm"][m][tt < switch - 0.05]
    assert abs(np.abs(before[-10:]).mean() - 1567) < 300
    # after the switch it holds the closing break torque (3200 N·m)
    assert abs(np.abs(tr["torque_nm"][m][-50:]).mean() - 3200) < 200


def test_two_cycles_with_the_default_dwell_track_both_strokes():
    r = simulate(RunSpec(sequence=[Cycles(count=2)]), record=False)
    assert r.metrics.stable
    assert r.simulated_s > 2 * 23
    assert r.metrics.torque_rms_error_pct < 3.0
    assert len(r.metrics.stroke_times_s) == 4
