"""Issue 20 item 2: the plots draw what an engineer reads. These tests read the drawn lines
back from the figures (matplotlib's object API) instead of looking at pixels."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from valverig.cli import app
from valverig.physics import RunSpec, simulate
from valverig.physics import linear as lin
from valverig.physics.analysis import KPOS_LABEL, analysis_figure, analysis_report
from valverig.reports.run_plot import (
    PREF_LABEL,
    PSTAR_LABEL,
    TRANSDUCER_LABEL,
    shaft_torque_nm,
    trace_figure,
)

RAMP_S = np.pi / 2 / 0.143


@pytest.fixture(scope="module")
def nominal_b():
    return simulate(RunSpec(), record=True)


def _line(ax, label):
    lines = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(lines) == 1, [ln.get_label() for ln in ax.get_lines()]
    return lines[0]


def test_the_torque_panel_draws_the_transducer_reading_without_a_sign_flip(nominal_b):
    tr = nominal_b.trace
    fig = trace_figure(tr, relief_offset_bar=8.0)
    ax = fig.axes[1]
    y = np.asarray(_line(ax, TRANSDUCER_LABEL).get_ydata())
    t = tr["time_s"]
    np.testing.assert_array_equal(y, tr["direction"] * tr["torque_nm"])
    opening = (t > 2.0) & (t < 1.0 + RAMP_S)
    closing = (t > 4.0 + RAMP_S) & (t < 3.0 + 2 * RAMP_S)
    assert (y[opening] > 0).all() and (y[closing] < 0).all()  # + opening, as the meter reads
    hold = (t > 1.0 + RAMP_S) & (t < 3.0 + RAMP_S)
    # Mfeed = dir · M_meas flips sign with dir at the reversal (a spike of -1500 N·m that no
    # transducer saw); the drawn reading is continuous through the 17.5 Hz filter
    assert np.abs(np.diff(tr["torque_nm"][hold])).max() > 2000.0
    assert np.abs(np.diff(y[hold])).max() < 1000.0
    # the reversal is marked where the controller's direction changes
    marks = [ln for ln in ax.get_lines() if ln.get_label() == "reversal (controller's direction)"]
    assert len(marks) == 1
    t_flip = t[np.flatnonzero(np.diff(tr["direction"]) != 0)[0] + 1]
    assert marks[0].get_xdata()[0] == pytest.approx(t_flip)


def test_the_pressure_panel_names_p_star_and_the_relief_reference(nominal_b):
    tr = nominal_b.trace
    ax = trace_figure(tr, relief_offset_bar=8.0).axes[3]
    pstar = np.asarray(_line(ax, PSTAR_LABEL).get_ydata())
    pref = np.asarray(_line(ax, PREF_LABEL).get_ydata())
    np.testing.assert_array_equal(pstar, tr["pressure_ref_bar"])
    np.testing.assert_allclose(pref, np.maximum(pstar - 8.0, 0.0))
    assert not any("Pref (target" in ln.get_label() for ln in ax.get_lines())


def test_holds_and_the_travel_stop_contact_are_shaded(nominal_b):
    tr = nominal_b.trace
    assert tr["on_stop"].max() == 1.0  # the open-end reversal pushes the actuator onto it
    for ax in (trace_figure(tr).axes[i] for i in (1, 2, 3)):
        labels = [p.get_label() for p in ax.patches]
        assert "hold" in labels and "actuator on its travel stop" in labels


@pytest.fixture(scope="module")
def report():
    return analysis_report()


def test_the_small_gain_panel_draws_k_pos_at_each_angle_of_the_stroke(report):
    fig = analysis_figure(report)
    ax = fig.axes[3]  # B along the stroke
    curves = lin.small_gain_curves()
    ratios = []
    for run in ("opening", "closing"):
        k_pos = np.asarray(_line(ax, f"{KPOS_LABEL}, {run}").get_ydata())
        peak = np.asarray(_line(ax, f"peak |Krig|, {run}").get_ydata())
        np.testing.assert_allclose(k_pos, curves[run]["k_pos"])
        np.testing.assert_allclose(peak, curves[run]["peak_krig_rot"])
        assert (peak < k_pos).all()  # the condition holds at every angle, as the JSON says
        ratios.append((peak / k_pos).max())
    assert max(ratios) == pytest.approx(report["small_gain"]["max_ratio"], rel=1e-12)
    assert max(ratios) == pytest.approx(0.435, abs=0.005) and report["small_gain"]["satisfied"]
    # the picture that misled: the global minimum K_pos lies below the largest |Krig| peak
    kmin = min(float(np.min(curves[r]["k_pos_supply"])) for r in curves)
    assert kmin < max(float(np.max(curves[r]["peak_krig_rot"])) for r in curves)


def test_each_krig_curve_is_drawn_with_the_k_pos_of_its_own_operating_point(report):
    fig = analysis_figure(report)
    ax = fig.axes[2]  # |Krig_rot,B(jω)|
    kr = report["krig_rot_response"]
    dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == len(kr["curves"]) >= 3
    for cur, ln in zip(kr["curves"], dashed, strict=True):
        assert ln.get_ydata()[0] == pytest.approx(cur["k_pos_nm_rad"])
        assert max(cur["magnitude_nm_rad"]) < cur["k_pos_nm_rad"]


def test_krig_a_is_tau2_kx_above_the_loop_and_valve_bandwidths(report):
    for cur in report["krig_a_rot_response"]["curves"]:
        mag = np.asarray(cur["magnitude_nm_rad"])
        assert mag[-1] == pytest.approx(cur["high_freq_nm_rad"], rel=0.05)  # 1 kHz
        assert mag[0] < 1e-3 * cur["high_freq_nm_rad"]  # 0.01 Hz: the feed-forward cancels it
    # against the actuator the small-gain condition fails for A (it tracks all the same)
    assert report["strategy_a"]["along_stroke"]["closing"]["max_ratio"] > 1.0


def test_analyze_writes_the_fig12_13_friction_figure(tmp_path):
    png = tmp_path / "friction.png"
    res = CliRunner().invoke(app, ["analyze", "--json", "--friction-plot", str(png)])
    assert res.exit_code == 0, res.output
    fs = json.loads(res.stdout)["friction_study"]
    assert [e["factor"] for e in fs["friction"]] == [0.0, 1.0, 2.0]
    assert [e["profile"] for e in fs["profiles"]] == ["table1-min", "paper-nominal",
                                                      "table1-max"]
    opening = {c["factor"]: c for c in fs["compensation"] if c["run"] == "opening"}
    # the rig's friction is a brake: it saves a little pressure, about what T_f/(τA) says,
    # a few per cent of the actuator pressure (the paper's Fig. 13 point)
    for f in (1.0, 2.0):
        c = opening[f]
        assert 0.0 < c["mean_simulated_bar"] < 0.05 * c["mean_pressure_bar"]
        assert c["mean_simulated_bar"] == pytest.approx(c["mean_quasi_static_bar"], rel=0.35)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_shaft_torque_of_a_measured_trace_follows_the_setpoint_direction():
    # a worker's trace has no direction channel: the setpoint's last motion gives it
    sp = np.r_[np.zeros(3), np.linspace(0, 90, 5), np.full(3, 90.0), np.linspace(90, 0, 5)]
    tr = {"setpoint_deg": sp, "torque_nm": np.full(len(sp), 100.0)}
    d = shaft_torque_nm(tr)
    assert (d[:8] == 100.0).all() and (d[-4:] == -100.0).all()
