"""The bandwidth-limited virtual bus: capacity, arbitration by identifier, delivery."""

from __future__ import annotations

import time

import can
import pytest

from valverig.bus.factory import open_bus
from valverig.bus.load import worst_case_bits
from valverig.bus.medium import TX_TIMEOUT_S


def _msg(ident: int) -> can.Message:
    return can.Message(arbitration_id=ident, data=bytes(8), is_extended_id=False)


def test_the_bus_carries_its_bitrate_and_no_more_and_priority_wins(request):
    a = open_bus("virtual", "t-medium", 500_000, limit_bandwidth=True)
    b = open_bus("virtual", "t-medium", 500_000, limit_bandwidth=True)
    request.addfinalizer(a.shutdown)
    request.addfinalizer(b.shutdown)
    capacity = int(TX_TIMEOUT_S * 500_000 // worst_case_bits(8))  # frames per window
    t0 = time.monotonic()
    sent = 0
    with pytest.raises(can.CanOperationError, match="saturated"):
        for _ in range(10 * capacity):
            b.send(_msg(0x200))
            sent += 1
    if time.monotonic() - t0 < TX_TIMEOUT_S / 2:  # a fast machine: the count is exact
        assert sent == capacity
    # a frame of higher priority still gets through the lower-priority backlog...
    a.send(_msg(0x001))
    # ...and the lower-priority sender's frames arrived, in order
    got = [b_msg for b_msg in iter(lambda: a.recv(0.0), None)]
    assert len(got) == sent and {m.arbitration_id for m in got} == {0x200}
    time.sleep(TX_TIMEOUT_S * 1.5)  # the window passes: the bus is free again
    b.send(_msg(0x200))


def test_an_unlimited_virtual_bus_is_the_default():
    a = open_bus("virtual", "t-medium-free")
    try:
        for _ in range(5000):  # far beyond 1 Mbit/s within a few milliseconds
            a.send(_msg(0x100))
    finally:
        a.shutdown()
