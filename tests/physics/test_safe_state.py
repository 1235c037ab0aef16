"""The safe state of physics.md sec. 8.7: pump unloaded, relief vented as an orifice,
distributor in float (both chambers to tank), so nothing is trapped and the actuator moves."""

from __future__ import annotations

import numpy as np

from valverig.physics import RunSpec
from valverig.physics.plant import derivatives, plant_advance
from valverig.physics.simulate import initial_state, prepare
from valverig.physics.state import (
    D_DIST,
    D_MC,
    NU,
    U_DIST,
    U_PREF,
    U_SAFE,
    U_THREF,
    X_PN,
    X_PS,
)


def _start(strategy: str):
    prep = prepare(RunSpec(strategy=strategy))
    p = prep.rec
    x = np.zeros(16)
    d = np.zeros(24)
    initial_state(x, d, p, *prep.prof)
    u = np.zeros(NU)
    u[U_DIST] = 1.0
    u[U_PREF] = x[X_PN] - p["Q_pump"] / p["k_rv"]
    u[U_THREF] = p["alpha_c"]
    scratch = np.zeros((6, 16))
    derivatives(x, p, u, d, scratch[0], scratch[5])
    return prep, p, x, d, u, scratch


def test_safe_state_depressurises_the_b_node_like_the_vented_relief():
    _, p, x, d, u, scratch = _start("pressure_limitation")
    assert 150e5 < x[X_PN] < 155e5
    u[U_SAFE] = 1.0
    t = 0.0
    while x[X_PN] > 1e5 and t < 5.0:
        plant_advance(x, d, p, u, 10, scratch)
        t += 10 * p["h"]
    # sec. 8.7: 152.5 -> 1 bar in 1.33 s through Q_rv,max sqrt(P/10 bar)
    assert 1.1 < t < 1.6
    assert d[D_DIST] == 0.0  # float centre


def test_in_the_safe_state_the_actuator_moves_freely_against_a_small_residual_torque():
    _, p, x, d, u, scratch = _start("pressure_limitation")
    u[U_SAFE] = 1.0
    plant_advance(x, d, p, u, 20000, scratch)  # 2 s: the node is vented
    u[U_THREF] = p["alpha_o"]  # the positioner opens the valve against the floated rig
    torques = []
    for _ in range(300):
        plant_advance(x, d, p, u, 100, scratch)
        torques.append(abs(d[D_MC]))
    # float residual <= 71 N·m at 0.143 rad/s, a little more at the faster free stroke,
    # breakaway 106 N·m (sec. 8.7): nothing near the 5000 N·m the rig held before
    assert np.median(torques) < 400.0
    assert x[0] > p["alpha_c"] + 0.5  # the valve moved by more than half a radian


def test_safe_state_vents_strategy_a_supply():
    _, p, x, d, u, scratch = _start("flow_control")
    assert abs(x[X_PS] - p["P_set"]) < 1e3
    u[U_SAFE] = 1.0
    plant_advance(x, d, p, u, 30000, scratch)
    assert x[X_PS] < 5e5
