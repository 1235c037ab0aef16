"""The CAN log records every frame whatever the interface calls its channel: python-can's
BLF writer takes the number a channel name ends in as the BLF channel (16 bits), and a
worker's in-process bus is named after the worker (its pid in the name)."""

from __future__ import annotations

import can

from valverig.worker.link import _Recorder


def test_a_channel_name_ending_in_a_large_number_is_recorded(tmp_path):
    path = tmp_path / "log.blf"
    rec = _Recorder(path)
    for i in range(5):
        rec.on_message_received(can.Message(arbitration_id=0x100 + i, data=bytes([i] * 8),
                                            is_extended_id=False,
                                            channel="valverig-host-1234567"))
    rec.stop()
    assert rec.frames == 5 and rec.unwritable == 0
    got = list(can.BLFReader(str(path)))
    assert [m.arbitration_id for m in got] == [0x100 + i for i in range(5)]
    assert [bytes(m.data) for m in got] == [bytes([i] * 8) for i in range(5)]
