"""Issue 20 item 6: the plant's fine steps through a Stribeck break-away (physics.md sec. 8.3,
8.5). The adaptive scheme takes fewer RK4 steps; the earlier scheme (a band of 32 fine steps
below 10 v_St, the positioner's clock in phase with the rig's) still gives the earlier numbers
bit for bit. Speed itself is measured in bench/bench_simulation.py, never here."""

from __future__ import annotations

import numpy as np
import pytest

from valverig.physics import RunSpec, simulate
from valverig.physics.metrics import MT_MMAX, MT_STABLE, NMT
from valverig.physics.plant import derivatives, plant_advance
from valverig.physics.record import SimOptions
from valverig.physics.safe_state import float_residual_torque_nm
from valverig.physics.sensors import new_rng
from valverig.physics.simulate import NL, initial_state, prepare, run_periods, run_start
from valverig.physics.state import D_MC, D_RK_STEPS, NU, U_DIST, U_PREF, U_SAFE, U_THREF, X_ALPHA

EARLIER = {"adaptive_fine_steps": False, "clock_phase": False}


@pytest.mark.parametrize(("strategy", "e_rms_pct"), [
    ("pressure_limitation", 1.4724459875396747), ("flow_control", 3.4060253279557293)])
def test_the_earlier_scheme_gives_the_earlier_numbers_bit_for_bit(strategy, e_rms_pct):
    # the nominal run's e_rms of the code before issue 20 (its speed-up is in how the loop is
    # compiled, which changes no operation)
    r = simulate(RunSpec(strategy=strategy, options=SimOptions(**EARLIER)), record=False)
    assert r.metrics.torque_rms_error_pct == e_rms_pct


def _rk_steps_per_plant_step(options: SimOptions, strategy: str) -> float:
    """RK4 steps per plant step over a whole nominal run (the loop of ``simulate``)."""
    prep = prepare(RunSpec(strategy=strategy, options=options))
    p = prep.rec
    metrics = np.zeros(NMT)
    metrics[MT_MMAX] = prep.max_torque_nm
    metrics[MT_STABLE] = 1.0
    x, d = np.zeros(16), np.zeros(24)
    m, u, pending, cs, o = np.zeros(7), np.zeros(NU), np.zeros(NU), np.zeros(20), np.zeros(8)
    loop, scratch = np.zeros(NL), np.zeros((6, 16))
    rng = new_rng(options.seed)
    run_start(p, *prep.prof, rng, x, d, m, u, pending, cs, loop, scratch)
    run_periods(0, prep.n_seq, p, *prep.prof, *prep.seg, rng, np.zeros((1, 17)), 0, False,
                metrics, np.full(prep.seq.n, np.nan), x, d, m, u, pending, cs, o, loop, scratch)
    return d[D_RK_STEPS] / (prep.n_seq * p["n_sub"])


@pytest.mark.parametrize("strategy", ["pressure_limitation", "flow_control"])
def test_the_adaptive_scheme_takes_fewer_fine_steps(strategy):
    adaptive = _rk_steps_per_plant_step(SimOptions(), strategy)
    band = _rk_steps_per_plant_step(SimOptions(**EARLIER), strategy)
    assert 1.0 < adaptive < 0.85 * band, (adaptive, band)


def _float_residual_mean_nm(options: SimOptions) -> tuple[float, float]:
    """The floated rig driven by the positioner at 0.143 rad/s for 5 s (the actuator
    stick/slips): mean M_c after the first second, and the quasi-static residual law."""
    prep = prepare(RunSpec(options=options))
    p = prep.rec
    x, d = np.zeros(16), np.zeros(24)
    initial_state(x, d, p, *prep.prof)
    u = np.zeros(NU)
    u[U_DIST] = 1.0
    u[U_PREF] = x[9] - p["Q_pump"] / p["k_rv"]
    u[U_THREF] = p["alpha_c"]
    scratch = np.zeros((6, 16))
    derivatives(x, p, u, d, scratch[0], scratch[5])
    u[U_SAFE] = 1.0
    plant_advance(x, d, p, u, 20000, scratch)
    mc, alpha = [], []
    for k in range(2500):
        u[U_THREF] = p["alpha_c"] + 0.143 * k * 0.002
        plant_advance(x, d, p, u, 20, scratch)
        mc.append(d[D_MC])
        alpha.append(x[X_ALPHA])
    from valverig.physics import RigParameters

    return (float(np.mean(mc[500:])),
            float(float_residual_torque_nm(np.array(alpha[500:]), 0.143, RigParameters()).mean()))


def test_the_adaptive_scheme_resolves_stick_slip_as_the_finer_band_does():
    # a deterministic stick/slip measure (no tracking loop, no noise): mean torque the floated
    # rig takes while the actuator stick/slips. Bands of 32 / 128 / 256 fine steps give 88.0 /
    # 86.1 / 85.4 N·m, the adaptive scheme 88-89 N·m (with at most 1 fine step below 10 v_St
    # it gave 92: hence its floor of 4, SimOptions.fine_steps_min)
    ref, _ = _float_residual_mean_nm(SimOptions(adaptive_fine_steps=False, fine_steps=256,
                                                clock_phase=False))
    band, _ = _float_residual_mean_nm(SimOptions(**EARLIER))
    adaptive, quasi_static = _float_residual_mean_nm(SimOptions(clock_phase=False))
    coarse, _ = _float_residual_mean_nm(SimOptions(clock_phase=False, fine_steps_min=1))
    assert abs(band - ref) < 0.04 * ref
    assert abs(adaptive - ref) < 0.05 * ref < abs(coarse - ref)
    assert adaptive == pytest.approx(quasi_static, rel=0.10)
