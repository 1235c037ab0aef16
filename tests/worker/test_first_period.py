"""A real-time run's first period may find no sample newer than the arming one (a loaded
host, a slow node): it takes the arming sample, counted late, instead of failing the run
with an empty ``worker error: AssertionError``."""

from __future__ import annotations

import threading
import uuid

import can

from valverig.bus.codec import Codec
from valverig.worker.rig import CanRig


def test_the_first_real_time_period_without_a_new_sample_takes_the_arming_sample():
    channel = f"first-period-{uuid.uuid4().hex}"
    node = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    rig = CanRig(can.Bus(interface="virtual", channel=channel, receive_own_messages=False),
                 pacing="realtime", direct_read=False)
    codec = Codec()
    try:
        # the node answers the arming with its sample 0, then says nothing more
        def answer():
            while (m := node.recv(2.0)) is not None:
                if m.arbitration_id == codec.arm(run_id=0, seed=0, counter=0).arbitration_id:
                    node.send(codec.motion(angle_deg=1.5, torque_nm=100.0, sample=0))
                    node.send(codec.pressures(cap_bar=2.0, annulus_bar=1.0, source_bar=6.0,
                                              sample=0))
                    return

        t = threading.Thread(target=answer, daemon=True)
        t.start()
        first = rig.arm(7)
        t.join(5)
        assert first.counter == 0
        s = rig.sample()  # nothing newer came: the arming sample, late
        assert s.counter == 0 and abs(s.angle_deg - 1.5) < 0.01
        assert rig.stats.late_samples == 1
    finally:
        rig.close()
        node.shutdown()
