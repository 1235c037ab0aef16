"""Opening a CAN bus through python-can: ``virtual`` (the simulated rig, in-process),
``udp_multicast`` (processes of one machine: :mod:`valverig.bus.udp`, kept on loopback), or
any python-can interface by name and channel (``socketcan`` with ``can0`` or a ``vcan0``,
``pcan``, ``kvaser``, ...)."""

from __future__ import annotations

import can

from .codec import BusConfigError


def open_bus(interface: str = "virtual", channel: str = "valverig", bitrate: int = 1_000_000,
             *, receive_own_messages: bool = False, limit_bandwidth: bool = False,
             **kwargs) -> can.BusABC:
    """A python-can bus; interface drivers are imported lazily by python-can, so a missing
    vendor library only breaks that interface, with a clear message. ``limit_bandwidth``
    (virtual only): the bus carries ``bitrate`` bit/s and saturates like a real one
    (:mod:`valverig.bus.medium`); off by default, because lockstep runs faster than real
    time."""
    try:
        if interface == "udp_multicast":
            from .udp import LoopbackMulticastBus

            return LoopbackMulticastBus(channel, receive_own_messages=receive_own_messages,
                                        **kwargs)
        if interface == "virtual" and limit_bandwidth:
            from .medium import LimitedBus

            return LimitedBus(channel, bitrate, receive_own_messages=receive_own_messages,
                              **kwargs)
        if interface == "virtual":
            return can.Bus(interface="virtual", channel=channel,
                           receive_own_messages=receive_own_messages, **kwargs)
        return can.Bus(interface=interface, channel=channel, bitrate=bitrate,
                       receive_own_messages=receive_own_messages, **kwargs)
    except (can.CanError, OSError, ImportError, ValueError, TypeError) as err:
        raise BusConfigError(
            f"cannot open CAN interface {interface!r} channel {channel!r}: {err}") from err
