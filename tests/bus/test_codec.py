"""The rig protocol: rig.dbc round trips, units, I/O resolution and bus load."""

from __future__ import annotations

import math

import pytest
from typer.testing import CliRunner

from valverig.bus.codec import (
    DBC_VERSION,
    Codec,
    Command,
    Distributor,
    Heartbeat,
    Mode,
    Motion,
    Pressures,
    Status,
    database,
)
from valverig.bus.load import bus_load, worst_case_bits
from valverig.cli import app
from valverig.physics import sensors

PHYSICAL = {"PressureRef": "bar", "ValveCommand": "1", "PositionerSetpoint": "deg",
            "Angle": "deg", "ShaftTorque": "N.m", "PressureCap": "bar",
            "PressureAnnulus": "bar", "PressureSource": "bar"}


def test_dbc_is_versioned_and_every_physical_signal_has_its_unit():
    assert DBC_VERSION == "1.1"
    seen = {}
    for m in database().messages:
        for s in m.signals:
            seen[s.name] = s.unit
    for name, unit in PHYSICAL.items():
        assert seen[name] == unit, name


@pytest.mark.parametrize("p_bar", [0.0, 12.34, 152.5, 655.35])
def test_command_round_trip(p_bar):
    c = Codec()
    msg = c.command(pressure_ref_bar=p_bar, valve_command=-0.25, positioner_setpoint_deg=45.5,
                    distributor=int(Distributor.CAP), mode=int(Mode.DEPRESSURISE), counter=300)
    f = c.decode(msg)
    assert isinstance(f, Command)
    assert f.pressure_ref_bar == pytest.approx(p_bar, abs=0.005)
    assert f.valve_command == pytest.approx(-0.25, abs=2e-5)
    assert f.positioner_setpoint_deg == pytest.approx(45.5, abs=0.001)
    assert f.distributor == Distributor.CAP and f.mode == Mode.DEPRESSURISE
    assert f.counter == 300 & 0xFF


def test_measurement_status_and_heartbeat_round_trips():
    c = Codec()
    m = c.decode(c.motion(angle_deg=-3.2109, torque_nm=-4999.99, sample=70000))
    assert isinstance(m, Motion)
    assert m.angle_deg == pytest.approx(-3.2109, abs=1e-4)
    assert m.torque_nm == pytest.approx(-4999.99, abs=0.006)
    assert m.sample == 70000 & 0xFFFF
    p = c.decode(c.pressures(cap_bar=-0.9, annulus_bar=191.0, source_bar=400.0, sample=5))
    assert isinstance(p, Pressures)
    assert (p.cap_bar, p.annulus_bar, p.source_bar) == pytest.approx((-0.9, 191.0, 400.0),
                                                                     abs=0.006)
    s = c.decode(c.status(mode=int(Mode.SAFE), estop=True, watchdog_tripped=True, counter=9))
    assert isinstance(s, Status)
    assert s.estop and s.watchdog_tripped and not s.guard_door_open
    assert s.interlock == "emergency stop pressed"
    h = c.decode(c.heartbeat(sender="worker", counter=257))
    assert isinstance(h, Heartbeat) and h.sender == "worker" and h.counter == 1


def test_out_of_range_values_are_clipped_not_wrapped():
    c = Codec()
    f = c.decode(c.command(pressure_ref_bar=900.0, valve_command=3.0, positioner_setpoint_deg=500,
                           distributor=1, mode=0, counter=1))
    assert f.pressure_ref_bar == pytest.approx(655.35)
    assert f.valve_command == pytest.approx(1.0, abs=1e-4)


def test_physics_io_resolution_equals_the_dbc():
    """The offline simulator rounds as the rig I/O does; rig.dbc defines that I/O."""
    db = database()

    def sig(msg, name):
        return next(s for s in db.get_message_by_name(msg).signals if s.name == name)

    for (msg, name), (scale, offset, lo, hi) in {
        ("RigMeasureMotion", "Angle"): sensors.IO_ANGLE,
        ("RigMeasureMotion", "ShaftTorque"): sensors.IO_TORQUE,
        ("RigMeasurePressure", "PressureCap"): sensors.IO_PRESSURE,
        ("RigCommand", "PressureRef"): sensors.IO_PREF,
        ("RigCommand", "ValveCommand"): sensors.IO_VALVE,
        ("RigCommand", "PositionerSetpoint"): sensors.IO_SETPOINT,
    }.items():
        s = sig(msg, name)
        assert s.scale == scale and s.offset == offset, name
        assert math.isclose(s.minimum, lo) and math.isclose(s.maximum, hi), name


def test_worst_case_frame_length_and_bus_load_budget():
    assert worst_case_bits(8) == 135
    assert worst_case_bits(0) == 55
    rows, load = bus_load(500, 1_000_000)
    assert load <= 0.5
    assert {r.name for r in rows} >= {"RigCommand", "RigMeasureMotion", "RigStatus"}
    _, load_1k = bus_load(1000, 1_000_000)
    assert load < load_1k <= 0.5


def test_bus_check_cli_prints_the_load():
    res = CliRunner().invoke(app, ["bus", "check", "--rate-hz", "500", "--bitrate", "1000000"])
    assert res.exit_code == 0, res.output
    # protocol 1.1: an 8-byte status (armed run, command gaps) and RigArm at 1 Hz (21.3 % in 1.0)
    assert "worst-case bus load: 21.8 %" in res.output
    res = CliRunner().invoke(app, ["bus", "check", "--rate-hz", "1000", "--bitrate", "125000"])
    assert res.exit_code == 1 and "ABOVE" in res.output
