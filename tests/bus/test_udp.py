"""The udp_multicast transport between processes (issue 15): a bus of this host only. Every
member sees the others' frames, not its own; frames sent together arrive as frames; nothing
joins or leaves through another interface than loopback."""

from __future__ import annotations

import random
import socket
import subprocess
import sys
from pathlib import Path

import can
import pytest

from valverig.bus.codec import BusConfigError
from valverig.bus.factory import open_bus
from valverig.bus.udp import LoopbackMulticastBus, parse_channel


def _channel() -> str:
    r = random.Random()
    return f"239.74.{r.randrange(1, 250)}.{r.randrange(1, 250)}:{r.randrange(20000, 60000)}"


def _frame(ident: int, data: bytes = b"\x01\x02") -> can.Message:
    return can.Message(arbitration_id=ident, data=data, is_extended_id=False)


def test_members_see_each_others_frames_but_not_their_own():
    ch = _channel()
    a, b, c = (open_bus("udp_multicast", ch) for _ in range(3))
    try:
        a.send(_frame(0x100, b"abc"))
        for bus in (b, c):
            m = bus.recv(2.0)
            assert m is not None and m.arbitration_id == 0x100 and bytes(m.data) == b"abc"
        assert a.recv(0.2) is None  # its own frame is not delivered to it
        # frames sent together: one datagram, each still a frame
        b.send_many([_frame(0x180, b"\x00" * 8), _frame(0x181, b"\xff" * 8)])
        got = [a.recv(2.0), a.recv(2.0)]
        assert [m.arbitration_id for m in got] == [0x180, 0x181]
        assert [m.dlc for m in got] == [8, 8]
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_another_group_on_the_same_port_is_another_bus():
    port = random.Random().randrange(20000, 60000)
    a = LoopbackMulticastBus(f"239.74.1.1:{port}")
    b = LoopbackMulticastBus(f"239.74.1.2:{port}")
    try:
        a.send(_frame(0x100))
        assert b.recv(0.3) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_the_group_is_joined_on_loopback_only_and_sent_with_ttl_0():
    bus = LoopbackMulticastBus(_channel())
    try:
        assert bus._tx.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == 0
        assert socket.inet_ntoa(bus._tx.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF,
                                                   4)) == "127.0.0.1"
        igmp = Path("/proc/net/igmp")
        if igmp.exists():  # Linux: the group's membership, per interface
            group_hex = socket.inet_aton(bus.group)[::-1].hex().upper()
            memberships, dev = [], None
            for line in igmp.read_text().splitlines()[1:]:
                if not line.startswith("\t"):
                    dev = line.split()[1]
                elif line.split()[0] == group_hex:
                    memberships.append(dev)
            assert memberships == ["lo"], memberships
    finally:
        bus.shutdown()


@pytest.mark.parametrize("channel", ["can0", "10.0.0.1", "239.1.2.3:99999", "239.1.2.3:x",
                                     "ff15::1"])
def test_a_channel_that_is_no_ipv4_multicast_group_is_refused(channel):
    with pytest.raises(BusConfigError) as e:
        open_bus("udp_multicast", channel)
    assert "udp_multicast channel" in str(e.value)


def test_channel_parsing():
    assert parse_channel("239.74.163.2") == ("239.74.163.2", 43113)
    assert parse_channel("239.74.163.2:50000") == ("239.74.163.2", 50000)


def test_rig_node_refuses_a_bad_interface_in_one_line():
    out = subprocess.run([sys.executable, "-m", "valverig.cli", "rig-node", "--rig", "sim-1",
                          "--interface", "udp_multicast", "--channel", "not-a-group",
                          "--lockstep"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "not-a-group" in lines[0] and "Traceback" not in out.stderr
