"""CAN between processes of one machine: frames as UDP datagrams to an IPv4 multicast group,
kept on the host (python-can's ``udp_multicast`` idea, pinned to loopback).

python-can's own ``udp_multicast`` bus joins the group on the default interface and sends
with a hop limit of 1: its frames, and the group membership reports, leave the machine onto
the local network. A simulated rig needs none of that, and a lab network must not see it.
This bus joins the group on the loopback interface only, sends through it, and with a
time-to-live of 0 (RFC 1112: delivered on this host only). It is what ``--interface
udp_multicast`` opens (:func:`valverig.bus.factory.open_bus`); for CAN across machines use a
real bus (``socketcan``, ``pcan``, ...).

The channel is ``GROUP`` or ``GROUP:PORT`` (default port 43113). Every process (or bus
object) on the same group and port sees the
frames of all the others, as on a CAN bus; its own are dropped (``receive_own_messages``
keeps them). Delivery is datagram delivery: a frame can be lost when a receiver's socket
buffer is full (the rig protocol's counters detect that), ordering between two senders is
not guaranteed. A datagram carries one frame or several sent together (:meth:`send_many`),
each as 16 bytes of header and its data.
"""

from __future__ import annotations

import contextlib
import ipaddress
import select
import socket
import struct
import sys
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

import can

DEFAULT_GROUP = "239.74.163.2"
DEFAULT_PORT = 43113
LOOPBACK = "127.0.0.1"
RCVBUF_BYTES = 4 * 1024 * 1024
MAX_DATAGRAM = 4096  # a few dozen frames
# magic, flags, dlc, arbitration id, timestamp
_HEADER = struct.Struct("<2sBBId")
_MAGIC = b"VR"
_EXTENDED, _REMOTE, _ERROR, _FD = 1, 2, 4, 8


def parse_channel(channel: str | None, port: int | None = None) -> tuple[str, int]:
    """``GROUP`` or ``GROUP:PORT`` (e.g. ``239.74.163.2:43113``) as (group, port)."""
    text = (channel or DEFAULT_GROUP).strip()
    group, sep, port_text = text.partition(":")
    if sep:
        try:
            port = int(port_text)
        except ValueError:
            raise can.CanInitializationError(
                f"udp_multicast channel {text!r}: the port after ':' must be a number") from None
        if not 1 <= port <= 65535:
            raise can.CanInitializationError(
                f"udp_multicast channel {text!r}: the port must be 1-65535")
    return _group(group), DEFAULT_PORT if port is None else int(port)


def _group(channel: str | None) -> str:
    group = channel or DEFAULT_GROUP
    try:
        addr = ipaddress.ip_address(group)
    except ValueError:
        raise can.CanInitializationError(
            f"udp_multicast channel {group!r} is not an IPv4 multicast address "
            "(224.0.0.0/4, e.g. 239.74.163.2)") from None
    if addr.version != 4 or not addr.is_multicast:
        raise can.CanInitializationError(
            f"udp_multicast channel {group!r} is not an IPv4 multicast address "
            "(224.0.0.0/4, e.g. 239.74.163.2)")
    return group


SO_ATTACH_FILTER = 26  # <asm-generic/socket.h>


def _drop_own(rx: socket.socket, own_port: int) -> object | None:
    """Have the kernel drop, before it wakes anybody, the datagrams this bus sent itself
    (the group's loopback delivers every datagram to every member, the sender too): a
    classic BPF socket filter on the UDP source port (a UDP socket's filter sees the
    packet from its UDP header on). Linux only; elsewhere the receive path drops them.
    Returns what must stay alive while the filter is attached."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    # ldh [0] (source port); jeq own, drop; accept
    prog = [(0x28, 0, 0, 0), (0x15, 0, 1, own_port), (0x06, 0, 0, 0), (0x06, 0, 0, 0xFFFF)]
    code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *i) for i in prog))
    try:
        rx.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER,
                      struct.pack("HL", len(prog), ctypes.addressof(code)))
    except OSError:
        return None
    return code


class LoopbackMulticastBus(can.BusABC):
    """A python-can bus on the multicast group ``channel``:``port`` of this host."""

    def __init__(self, channel: str | None = DEFAULT_GROUP, port: int | None = None, *,
                 receive_own_messages: bool = False, **kwargs: Any) -> None:
        self.group, self.port = parse_channel(channel, port)
        self.receive_own_messages = receive_own_messages
        self._closed = False
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "SO_REUSEPORT"):
                rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            with contextlib.suppress(OSError):  # the kernel caps it at net.core.rmem_max
                rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            # bound to the group: datagrams to other groups on the same port are not ours
            rx.bind((self.group, self.port))
            rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                          socket.inet_aton(self.group) + socket.inet_aton(LOOPBACK))
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOOPBACK))
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            tx.bind((LOOPBACK, 0))
        except OSError as err:
            rx.close()
            tx.close()
            raise can.CanInitializationError(
                f"cannot join the multicast group {self.group}:{self.port} on the loopback "
                f"interface: {err}") from err
        self._rx, self._tx = rx, tx
        self._filter = None if receive_own_messages else _drop_own(rx, tx.getsockname()[1])
        self._pending: deque[can.Message] = deque()  # frames of a datagram not yet taken
        self._own = tx.getsockname()
        self._dest = (self.group, self.port)
        self.channel_info = f"udp_multicast {self.group}:{self.port} (this host only)"
        super().__init__(channel=self.group, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_many((msg,))

    def send_many(self, msgs: Sequence[can.Message]) -> None:
        """Several frames in one datagram (each still a frame to every receiver): the frames
        a node sends together (a sample's two measurement frames) cost one send, one wake-up
        of each receiver."""
        if self._closed:
            raise can.CanOperationError("the bus is shut down")
        parts = []
        for msg in msgs:
            flags = ((_EXTENDED if msg.is_extended_id else 0)
                     | (_REMOTE if msg.is_remote_frame else 0)
                     | (_ERROR if msg.is_error_frame else 0) | (_FD if msg.is_fd else 0))
            data = bytes(msg.data)
            parts.append(_HEADER.pack(_MAGIC, flags, len(data), msg.arbitration_id,
                                      msg.timestamp or time.time()) + data)
        try:
            self._tx.sendto(b"".join(parts), self._dest)
        except OSError as err:
            raise can.CanOperationError(f"udp_multicast send failed: {err}") from err

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._pending:
            return self._pending.popleft(), False
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            if self._closed:
                return None, False
            left = None if end is None else max(0.0, end - time.monotonic())
            try:
                ready, _, _ = select.select([self._rx], [], [], left)
            except (OSError, ValueError) as err:  # closed under us
                if self._closed:
                    return None, False
                raise can.CanOperationError(f"udp_multicast receive failed: {err}") from err
            if not ready:
                return None, False
            try:
                packet, sender = self._rx.recvfrom(MAX_DATAGRAM)
            except OSError as err:
                if self._closed:
                    return None, False
                raise can.CanOperationError(f"udp_multicast receive failed: {err}") from err
            if sender == self._own and not self.receive_own_messages:
                continue
            self._unpack(packet)
            if self._pending:
                return self._pending.popleft(), False

    def _unpack(self, packet: bytes) -> None:
        at, size = 0, _HEADER.size
        while at + size <= len(packet):
            magic, flags, dlc, ident, ts = _HEADER.unpack_from(packet, at)
            if magic != _MAGIC or at + size + dlc > len(packet):
                return  # not a frame of this bus
            data = packet[at + size:at + size + dlc]
            at += size + dlc
            self._pending.append(can.Message(
                timestamp=ts, arbitration_id=ident, is_extended_id=bool(flags & _EXTENDED),
                is_remote_frame=bool(flags & _REMOTE), is_error_frame=bool(flags & _ERROR),
                is_fd=bool(flags & _FD), dlc=dlc, data=data, channel=self.group,
                check=False))

    def fileno(self) -> int:
        return self._rx.fileno()

    def shutdown(self) -> None:
        if self._closed:
            return
        self._closed = True
        super().shutdown()
        for s in (self._rx, self._tx):
            with contextlib.suppress(OSError):
                s.close()
