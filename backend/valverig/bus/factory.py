"""Opening a CAN bus through python-can: ``virtual`` (the simulated rig, in-process) or any
python-can interface by name and channel (``socketcan``, ``pcan``, ``kvaser``, ...)."""

from __future__ import annotations

import can

from .codec import BusConfigError


def open_bus(interface: str = "virtual", channel: str = "valverig", bitrate: int = 1_000_000,
             *, receive_own_messages: bool = False, **kwargs) -> can.BusABC:
    """A python-can bus; interface drivers are imported lazily by python-can, so a missing
    vendor library only breaks that interface, with a clear message."""
    try:
        if interface == "virtual":
            return can.Bus(interface="virtual", channel=channel,
                           receive_own_messages=receive_own_messages, **kwargs)
        return can.Bus(interface=interface, channel=channel, bitrate=bitrate,
                       receive_own_messages=receive_own_messages, **kwargs)
    except (can.CanError, OSError, ImportError, ValueError, TypeError) as err:
        raise BusConfigError(
            f"cannot open CAN interface {interface!r} channel {channel!r}: {err}") from err
