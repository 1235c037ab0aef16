"""The worker's end of the rig's CAN link: a python-can bus, decoded measurements paired by
sample counter, the latest status, the worker heartbeat at 10 Hz, and a per-run BLF
recording of all traffic (both directions).

Who reads the bus: on a transport between processes (udp_multicast, socketcan), while a
run's loop holds the link (:meth:`RigLink.hold`), the loop's own thread does, in
:meth:`RigLink.poll`: a frame reaches the loop without passing through another thread (each
hand-off between threads costs tens of microseconds a frame here). The rest of the time,
and always on python-can's in-process ``virtual`` bus (whose receive queue is cheap to read
only from a thread that blocks on it), a background reader does, so that the rig's status
stays current and nothing piles up in the bus between runs.
"""

from __future__ import annotations

import logging
import queue
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import can

from ..bus.codec import Codec, Heartbeat, Motion, Pressures, ProtocolError, Status
from ..bus.load import HEARTBEAT_HZ

log = logging.getLogger("valverig.worker")


@dataclass(frozen=True)
class Sample:
    counter: int
    angle_deg: float
    torque_nm: float
    cap_bar: float
    annulus_bar: float
    source_bar: float
    received_s: float


class _Listener:
    """Decodes the rig's frames into the link's state; a completed sample is returned."""

    def __init__(self, link: RigLink) -> None:
        self.link = link
        self.codec = Codec()
        self._motion: dict[int, Motion] = {}
        self._press: dict[int, Pressures] = {}

    def on_message_received(self, msg: can.Message) -> Sample | None:
        try:
            f = self.codec.decode(msg)
        except ProtocolError:
            self.link.protocol_errors += 1
            return None
        if isinstance(f, Motion | Pressures | Status) or (
                isinstance(f, Heartbeat) and f.sender == "rig"):
            self.link.last_frame_at = time.monotonic()
        if isinstance(f, Motion):
            self._motion[f.sample] = f
            return self._pair(f.sample)
        if isinstance(f, Pressures):
            self._press[f.sample] = f
            return self._pair(f.sample)
        elif isinstance(f, Status):
            link = self.link
            link.status = f
            link.status_at = time.monotonic()
            link.status_wall = time.time()
            link.interlock = f.interlock
            if f.armed and f.armed_run == link.armed_run:
                link.status_since_arm = True
        elif isinstance(f, Heartbeat) and f.sender == "rig":
            link = self.link
            link.rig_heartbeat_at = time.monotonic()
            prev, link.rig_alive = link.rig_alive, f.counter
            # a node starts counting at 1: a counter that falls back to its start (and is not
            # the wrap 255 -> 0 -> 1) is a node that restarted
            if prev is not None and f.counter <= 1 and prev not in (254, 255, 0) and \
                    f.counter != (prev + 1) & 0xFF:
                link.restarted_at = link.rig_heartbeat_at
        return None

    def _pair(self, n: int) -> Sample | None:
        m = self._motion.get(n)
        p = self._press.get(n)
        if m is None or p is None:
            if len(self._motion) > 64:
                self._motion.clear()
            if len(self._press) > 64:
                self._press.clear()
            return None
        del self._motion[n]
        del self._press[n]
        now = time.monotonic()
        self.link.last_sample_s = now
        return Sample(n, m.angle_deg, m.torque_nm, p.cap_bar, p.annulus_bar, p.source_bar,
                      now)


class _Recorder:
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
        self.unwritable = 0
        self._thread = threading.Thread(target=self._run, name="blf-recorder", daemon=True)
        self._thread.start()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self._pending.append(msg)

    def _flush(self) -> None:
        with self._lock:
            batch, self._pending = self._pending, []
        for msg in batch:
            # one rig, one bus: BLF channel 1 whatever the interface calls its channel (a
            # channel name ending in a number above 65534, such as a worker's pid, would
            # not fit BLF's 16-bit channel field and stop the recording)
            msg.channel = None
            try:
                self._writer.on_message_received(msg)
            except (struct.error, ValueError, OverflowError) as err:
                self.unwritable += 1
                if self.unwritable == 1:
                    log.warning("CAN log: a frame that BLF cannot hold is left out: %s", err)
                continue
            self.frames += 1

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

    def __init__(self, bus: can.BusABC, *, direct_read: bool = True) -> None:
        self.bus = bus
        self.direct_read = direct_read
        self.codec = Codec()
        self.samples: queue.SimpleQueue[Sample] = queue.SimpleQueue()
        self.status: Status | None = None
        self.interlock: str | None = None  # the latest status frame's interlock, in words
        self.status_at = 0.0
        self.status_wall: float | None = None  # when the latest status came (wall clock)
        self.rig_heartbeat_at = 0.0
        self.protocol_errors = 0
        self.bus_error: Exception | None = None
        self.last_sample_s = 0.0  # when the newest complete sample arrived (monotonic)
        self.last_frame_at = time.monotonic()  # any frame of the rig (monotonic)
        self.rig_alive: int | None = None  # the rig heartbeat's last alive counter
        # the run this link armed the rig for (low 16 bits), whether a status has shown it
        # armed since, and when the rig restarted under it (None: it did not)
        self.armed_run = 0
        self.status_since_arm = False
        self.restarted_at: float | None = None
        self._listener = _Listener(self)
        self._recorder: _Recorder | None = None
        self._stop = threading.Event()
        self._read_lock = threading.Lock()  # one reader of the bus at a time
        self._held = threading.Event()  # set: a run's loop reads the bus itself
        self._reader = threading.Thread(target=self._background_read, name="rig-link-reader",
                                        daemon=True)
        self._reader.start()
        self._hb = threading.Thread(target=self._heartbeat, name="worker-heartbeat", daemon=True)
        self.heartbeat_enabled = True
        self._hb.start()

    # reading ------------------------------------------------------------------------------
    def _take(self, msg: can.Message) -> Sample | None:
        rec = self._recorder
        if rec is not None:
            rec.on_message_received(msg)
        return self._listener.on_message_received(msg)

    def _recv(self, timeout: float) -> can.Message | None:
        try:
            return self.bus.recv(timeout)
        except (can.CanError, OSError, ValueError) as err:  # the bus failed under us
            if self._stop.is_set():
                return None
            self.bus_error = err
            return None

    def _background_read(self) -> None:
        while not self._stop.is_set():
            if self._held.is_set():
                self._stop.wait(0.02)
                continue
            with self._read_lock:
                if self._held.is_set():
                    continue
                msg = self._recv(0.02)
                if msg is not None:
                    s = self._take(msg)
                    if s is not None:
                        self.samples.put(s)

    def hold(self) -> None:
        """The caller's thread reads the bus from now on (:meth:`poll`), until
        :meth:`release` (with ``direct_read``; else the background reader goes on)."""
        if self.direct_read:
            self._held.set()

    def release(self) -> None:
        self._held.clear()

    def poll(self, timeout: float) -> Sample | None:
        """The next complete sample, read in the calling thread (samples the background
        reader completed come first); None after ``timeout`` (0: what has arrived)."""
        if not self._held.is_set():  # the background reader reads: wait for its samples
            try:
                return (self.samples.get(timeout=timeout) if timeout > 0
                        else self.samples.get_nowait())
            except queue.Empty:
                return None
        try:
            return self.samples.get_nowait()
        except queue.Empty:
            pass
        end = time.monotonic() + timeout
        with self._read_lock:
            while True:
                left = end - time.monotonic()
                msg = self._recv(left if left > 0 else 0.0)
                if msg is None:
                    return None
                s = self._take(msg)
                if s is not None:
                    return s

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

    def expect_arming(self, run_id: int) -> None:
        """A new arming: forget the status of before it (a tripped watchdog of the previous
        run must not abort this one) and watch for a restart of the rig from now on."""
        self.armed_run = run_id & 0xFFFF
        self.status_since_arm = False
        self.restarted_at = None
        self.status = None
        self.interlock = None

    def drain(self) -> None:
        """Forget the samples that have arrived (their frames are read: the status stays
        current)."""
        if self._held.is_set():
            while self.poll(0.0) is not None:
                pass
            return
        with self._read_lock:  # the background reader is between frames
            while True:
                try:
                    self.samples.get_nowait()
                except queue.Empty:
                    return

    # recording -----------------------------------------------------------------------------
    def start_recording(self, path: Path) -> None:
        self._recorder = _Recorder(path)

    def stop_recording(self) -> int:
        """Close the recording; returns the number of frames it holds."""
        rec, self._recorder = self._recorder, None
        if rec is None:
            return 0
        rec.stop()
        return rec.frames

    def close(self) -> None:
        self._stop.set()
        self._hb.join(timeout=1.0)
        self.stop_recording()
        self._reader.join(timeout=1.0)
        self.bus.shutdown()
