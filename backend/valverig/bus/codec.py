"""Encoding and decoding of the rig protocol defined once in ``rig.dbc`` (cantools).

Physical values in SI-adjacent units at this boundary (bar, deg, N·m), exactly as the DBC's
signal units say; the frames' scaling is the DBC's.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import can
import cantools

DBC_PATH = Path(__file__).with_name("rig.dbc")


class BusError(RuntimeError):
    """Base of the bus errors."""


class ProtocolError(BusError, ValueError):
    """A frame that does not decode, or a protocol version this code does not know."""


class BusConfigError(BusError):
    """A CAN interface that cannot be opened."""


class Mode(enum.IntEnum):
    RUN = 0
    SAFE = 1
    DEPRESSURISE = 2


class Distributor(enum.IntEnum):
    FLOAT = 0
    ANNULUS = 1
    CAP = 2


@lru_cache(maxsize=1)
def database() -> cantools.database.can.Database:
    return cantools.database.load_file(str(DBC_PATH))


DBC_VERSION: str = str(database().version)
PROTOCOL_MAJOR: int = int(DBC_VERSION.split(".")[0])
PROTOCOL_MINOR: int = int(DBC_VERSION.split(".")[1]) if "." in DBC_VERSION else 0

ID_COMMAND = database().get_message_by_name("RigCommand").frame_id
ID_MOTION = database().get_message_by_name("RigMeasureMotion").frame_id
ID_PRESSURE = database().get_message_by_name("RigMeasurePressure").frame_id
ID_STATUS = database().get_message_by_name("RigStatus").frame_id
ID_WORKER_HB = database().get_message_by_name("WorkerHeartbeat").frame_id
ID_RIG_HB = database().get_message_by_name("RigHeartbeat").frame_id
ID_ARM = database().get_message_by_name("RigArm").frame_id


@dataclass(frozen=True)
class Command:
    pressure_ref_bar: float
    valve_command: float
    positioner_setpoint_deg: float
    distributor: Distributor
    mode: Mode
    counter: int
    resend: bool = False


@dataclass(frozen=True)
class Arm:
    """Arm the rig for run ``run_id`` (the node resets its sample counter)."""

    run_id: int
    seed: int
    counter: int


@dataclass(frozen=True)
class Motion:
    angle_deg: float
    torque_nm: float
    sample: int


@dataclass(frozen=True)
class Pressures:
    cap_bar: float
    annulus_bar: float
    source_bar: float
    sample: int


@dataclass(frozen=True)
class Status:
    mode: Mode
    estop: bool
    guard_door_open: bool
    relief_active: bool
    watchdog_tripped: bool
    sensor_fault: bool
    over_pressure_fault: bool
    counter: int
    protocol_major: int
    protocol_minor: int
    armed: bool = False
    protocol_fault: bool = False
    command_gaps: int = 0
    armed_run: int = 0  # the armed run's id, low 16 bits (0: none)

    @property
    def interlock(self) -> str | None:
        """The first hardware interlock or fault that forbids running, in words."""
        if self.estop:
            return "emergency stop pressed"
        if self.guard_door_open:
            return "guard door open"
        if self.watchdog_tripped:
            return "rig I/O watchdog tripped"
        if self.over_pressure_fault:
            return "rig over-pressure fault"
        if self.sensor_fault:
            return "rig sensor fault"
        return None


@dataclass(frozen=True)
class Heartbeat:
    sender: str  # "worker" | "rig"
    counter: int
    protocol_major: int


Frame = Command | Motion | Pressures | Status | Heartbeat | Arm


def measurement_ranges() -> dict[str, tuple[float, float]]:
    """The range a measured trace channel can carry in its CAN signal, within one quantum
    of the signal's ends: a value beyond is a value pinned there (saturated; issue 18)."""
    db = database()
    out = {}
    for channel, (message, signal) in {
            "angle_deg": ("RigMeasureMotion", "Angle"),
            "torque_nm": ("RigMeasureMotion", "ShaftTorque"),
            "pressure_cap_bar": ("RigMeasurePressure", "PressureCap"),
            "pressure_annulus_bar": ("RigMeasurePressure", "PressureAnnulus")}.items():
        sg = db.get_message_by_name(message).get_signal_by_name(signal)
        out[channel] = (float(sg.minimum) + abs(sg.scale), float(sg.maximum) - abs(sg.scale))
    return out


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


class Codec:
    """Encode and decode rig frames; one instance per thread is cheap."""

    def __init__(self) -> None:
        db = database()
        self._cmd = db.get_message_by_name("RigCommand")
        self._motion = db.get_message_by_name("RigMeasureMotion")
        self._press = db.get_message_by_name("RigMeasurePressure")
        self._status = db.get_message_by_name("RigStatus")
        self._whb = db.get_message_by_name("WorkerHeartbeat")
        self._rhb = db.get_message_by_name("RigHeartbeat")
        self._arm = db.get_message_by_name("RigArm")
        self._scaling = {m.frame_id: {sg.name: (sg.scale, sg.offset) for sg in m.signals}
                         for m in db.messages}

    def _msg(self, m, data: dict, timestamp: float = 0.0) -> can.Message:
        # scale here with the DBC's own factors and let cantools pack raw values: the same
        # rounding as its scaled encode (round half to even), a fraction of the cost
        raw = {}
        for name, (scale, offset) in self._scaling[m.frame_id].items():
            v = data[name]
            raw[name] = round((v - offset) / scale) if scale != 1 or offset != 0 else int(v)
        return can.Message(arbitration_id=m.frame_id,
                           data=m.encode(raw, scaling=False, strict=False),
                           is_extended_id=False, timestamp=timestamp)

    # encoders ------------------------------------------------------------------------------
    def command(self, *, pressure_ref_bar: float, valve_command: float,
                positioner_setpoint_deg: float, distributor: int, mode: int,
                counter: int, resend: bool = False) -> can.Message:
        return self._msg(self._cmd, {
            "PressureRef": _clip(pressure_ref_bar, 0.0, 655.35),
            "ValveCommand": _clip(valve_command, -1.0, 1.0),
            "PositionerSetpoint": _clip(positioner_setpoint_deg, -10.0, 121.07),
            "Distributor": int(distributor), "Mode": int(mode), "Resend": int(resend),
            "CommandCounter": counter & 0xFF})

    def arm(self, *, run_id: int, seed: int, counter: int) -> can.Message:
        return self._msg(self._arm, {"RunId": run_id & 0xFFFFFFFF, "Seed": seed & 0xFFFF,
                                     "ArmCounter": counter & 0xFF})

    def motion(self, *, angle_deg: float, torque_nm: float, sample: int) -> can.Message:
        return self._msg(self._motion, {
            "Angle": _clip(angle_deg, -838.86, 838.86),
            "ShaftTorque": _clip(torque_nm, -83886.0, 83886.0),
            "SampleCounter": sample & 0xFFFF})

    def pressures(self, *, cap_bar: float, annulus_bar: float, source_bar: float,
                  sample: int) -> can.Message:
        return self._msg(self._press, {
            "PressureCap": _clip(cap_bar, -10.0, 645.35),
            "PressureAnnulus": _clip(annulus_bar, -10.0, 645.35),
            "PressureSource": _clip(source_bar, -10.0, 645.35),
            "SampleCounter": sample & 0xFFFF})

    def status(self, *, mode: int, estop: bool = False, guard_door_open: bool = False,
               relief_active: bool = False, watchdog_tripped: bool = False,
               sensor_fault: bool = False, over_pressure_fault: bool = False,
               counter: int = 0, armed: bool = False, protocol_fault: bool = False,
               command_gaps: int = 0, armed_run: int = 0) -> can.Message:
        return self._msg(self._status, {
            "Mode": int(mode), "EStop": int(estop), "GuardDoorOpen": int(guard_door_open),
            "ReliefActive": int(relief_active), "WatchdogTripped": int(watchdog_tripped),
            "SensorFault": int(sensor_fault), "OverPressureFault": int(over_pressure_fault),
            "StatusCounter": counter & 0xFF, "ProtocolMajor": PROTOCOL_MAJOR,
            "ProtocolMinor": PROTOCOL_MINOR, "Armed": int(armed),
            "ProtocolFault": int(protocol_fault), "CommandGaps": min(int(command_gaps), 255),
            "ArmedRun": armed_run & 0xFFFF})

    def heartbeat(self, *, sender: str, counter: int) -> can.Message:
        m = self._whb if sender == "worker" else self._rhb
        return self._msg(m, {"AliveCounter": counter & 0xFF, "ProtocolMajor": PROTOCOL_MAJOR})

    # decoder -------------------------------------------------------------------------------
    def decode(self, msg: can.Message) -> Frame | None:
        """The frame as a typed value; None for frames that are not ours."""
        fid = msg.arbitration_id
        try:
            if fid == ID_MOTION:
                d = self._motion.decode(msg.data, decode_choices=False)
                return Motion(d["Angle"], d["ShaftTorque"], int(d["SampleCounter"]))
            if fid == ID_PRESSURE:
                d = self._press.decode(msg.data, decode_choices=False)
                return Pressures(d["PressureCap"], d["PressureAnnulus"], d["PressureSource"],
                                 int(d["SampleCounter"]))
            if fid == ID_COMMAND:
                d = self._cmd.decode(msg.data, decode_choices=False)
                return Command(d["PressureRef"], d["ValveCommand"], d["PositionerSetpoint"],
                               Distributor(int(d["Distributor"]) % 3), Mode(int(d["Mode"]) % 3),
                               int(d["CommandCounter"]), bool(d["Resend"]))
            if fid == ID_STATUS:
                d = self._status.decode(msg.data, decode_choices=False)
                return Status(Mode(int(d["Mode"]) % 3), bool(d["EStop"]),
                              bool(d["GuardDoorOpen"]), bool(d["ReliefActive"]),
                              bool(d["WatchdogTripped"]), bool(d["SensorFault"]),
                              bool(d["OverPressureFault"]), int(d["StatusCounter"]),
                              int(d["ProtocolMajor"]), int(d["ProtocolMinor"]),
                              bool(d["Armed"]), bool(d["ProtocolFault"]),
                              int(d["CommandGaps"]), int(d["ArmedRun"]))
            if fid == ID_ARM:
                d = self._arm.decode(msg.data, decode_choices=False)
                return Arm(int(d["RunId"]), int(d["Seed"]), int(d["ArmCounter"]))
            if fid in (ID_WORKER_HB, ID_RIG_HB):
                m = self._whb if fid == ID_WORKER_HB else self._rhb
                d = m.decode(msg.data, decode_choices=False)
                return Heartbeat("worker" if fid == ID_WORKER_HB else "rig",
                                 int(d["AliveCounter"]), int(d["ProtocolMajor"]))
        except (ValueError, KeyError, cantools.database.errors.DecodeError) as err:
            raise ProtocolError(f"frame 0x{fid:03X} does not decode: {err}") from err
        return None
