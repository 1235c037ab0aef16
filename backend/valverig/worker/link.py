"""The worker's end of the rig's CAN link: a python-can bus with a Notifier, decoded
measurements paired by sample counter, the latest status, the worker heartbeat at 10 Hz, and a
per-run BLF recording of all traffic (both directions).
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import can

from ..bus.codec import Codec, Heartbeat, Motion, Pressures, ProtocolError, Status
from ..bus.load import HEARTBEAT_HZ


@dataclass(frozen=True)
class Sample:
    counter: int
    angle_deg: float
    torque_nm: float
    cap_bar: float
    annulus_bar: float
    source_bar: float
    received_s: float


class _Listener(can.Listener):
    def __init__(self, link: RigLink) -> None:
        self.link = link
        self.codec = Codec()
        self._motion: dict[int, Motion] = {}
        self._press: dict[int, Pressures] = {}

    def on_message_received(self, msg: can.Message) -> None:
        try:
            f = self.codec.decode(msg)
        except ProtocolError:
            self.link.protocol_errors += 1
            return
        if isinstance(f, Motion):
            self._motion[f.sample] = f
            self._pair(f.sample)
        elif isinstance(f, Pressures):
            self._press[f.sample] = f
            self._pair(f.sample)
        elif isinstance(f, Status):
            self.link.status = f
            self.link.status_at = time.monotonic()
            self.link.interlock = f.interlock
        elif isinstance(f, Heartbeat) and f.sender == "rig":
            self.link.rig_heartbeat_at = time.monotonic()

    def _pair(self, n: int) -> None:
        m = self._motion.get(n)
        p = self._press.get(n)
        if m is None or p is None:
            if len(self._motion) > 64:
                self._motion.clear()
            if len(self._press) > 64:
                self._press.clear()
            return
        del self._motion[n]
        del self._press[n]
        now = time.monotonic()
        self.link.last_sample_s = now
        self.link.samples.put(Sample(n, m.angle_deg, m.torque_nm, p.cap_bar, p.annulus_bar,
                                     p.source_bar, now))

    def on_error(self, exc: Exception) -> None:
        self.link.bus_error = exc


class _Recorder(can.Listener):
    """BLF recording of both directions, written by its own thread in batches: BLF compresses
    in blocks of many frames, which must never land on the control loop's period, and one
    wake-up per frame would cost the loop more than the writing."""

    BATCH_S = 0.05

    def __init__(self, path: Path) -> None:
        self._writer = can.BLFWriter(str(path))
        self._pending: list[can.Message] = []
        self._lock = threading.Lock()
        self._done = threading.Event()
        self.frames = 0
        self._thread = threading.Thread(target=self._run, name="blf-recorder", daemon=True)
        self._thread.start()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self._pending.append(msg)

    def _flush(self) -> None:
        with self._lock:
            batch, self._pending = self._pending, []
        for msg in batch:
            self._writer.on_message_received(msg)
        self.frames += len(batch)

    def _run(self) -> None:
        while not self._done.wait(self.BATCH_S):
            self._flush()
        self._flush()
        self._writer.stop()

    def stop(self) -> None:
        self._done.set()
        self._thread.join(timeout=30.0)


class RigLink:
    """Owns the bus for one rig; thread-safe to send from the control loop."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.codec = Codec()
        self.samples: queue.SimpleQueue[Sample] = queue.SimpleQueue()
        self.status: Status | None = None
        self.interlock: str | None = None  # the latest status frame's interlock, in words
        self.status_at = 0.0
        self.rig_heartbeat_at = 0.0
        self.protocol_errors = 0
        self.bus_error: Exception | None = None
        self.last_sample_s = 0.0  # when the newest complete sample arrived (monotonic)
        self._listener = _Listener(self)
        self._notifier = can.Notifier(bus, [self._listener], timeout=0.05)
        self._recorder: _Recorder | None = None
        self._stop = threading.Event()
        self._hb = threading.Thread(target=self._heartbeat, name="worker-heartbeat", daemon=True)
        self.heartbeat_enabled = True
        self._hb.start()

    def send(self, msg: can.Message) -> None:
        msg.timestamp = time.time()
        self.bus.send(msg)
        rec = self._recorder
        if rec is not None:
            rec.on_message_received(msg)

    def _heartbeat(self) -> None:
        n = 0
        while not self._stop.wait(1.0 / HEARTBEAT_HZ):
            if self.heartbeat_enabled:
                n += 1
                try:
                    self.send(self.codec.heartbeat(sender="worker", counter=n))
                except can.CanError as err:
                    self.bus_error = err

    def drain(self) -> None:
        while True:
            try:
                self.samples.get_nowait()
            except queue.Empty:
                return

    # recording -----------------------------------------------------------------------------
    def start_recording(self, path: Path) -> None:
        self._recorder = _Recorder(path)
        self._notifier.add_listener(self._recorder)

    def stop_recording(self) -> int:
        """Close the recording; returns the number of frames it holds."""
        rec, self._recorder = self._recorder, None
        if rec is None:
            return 0
        self._notifier.remove_listener(rec)
        rec.stop()
        return rec.frames

    def close(self) -> None:
        self._stop.set()
        self._hb.join(timeout=1.0)
        self.stop_recording()
        self._notifier.stop()
        self.bus.shutdown()
