"""A unit's serial in requests: what is refused and how it compares (one place for the
device, run and lot schemas)."""

from __future__ import annotations

from valverig.db import devices

SERIAL_DESCRIPTION = (
    "stored as typed (trimmed); unique ignoring case and Unicode compatibility forms "
    "(\"ABC-1\", \"abc-1\" and fullwidth \"ＡＢＣ-1\" are one serial: 409 naming the device "
    "that has it); control characters and invisible format characters (U+200B, U+FEFF, ...) "
    "are refused")


def check_serial(serial: str) -> str:
    problem = devices.serial_problem(serial)
    if problem:
        raise ValueError(problem)
    return serial
