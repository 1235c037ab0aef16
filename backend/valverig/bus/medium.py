"""A virtual CAN bus with a finite bandwidth, so that it can saturate as a real one does.

python-can's ``virtual`` interface delivers every frame at once, however many are sent. A
real bus carries ``bitrate`` bits per second: each frame occupies the medium for its
worst-case length (:func:`valverig.bus.load.worst_case_bits`) and a controller whose frame
cannot get onto the bus within its transmit timeout reports an error. That is what a
babbling node does to the others, and what the worker must notice ("bus fault").

The medium is shared by every :class:`LimitedBus` on the same channel in the process. Frames
are still delivered at once (their bus time is only accounted over a sliding window of the
transmit timeout), which is faithful for load, arbitration and saturation, not for
microsecond latencies.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any

import can

from .load import worst_case_bits

TX_TIMEOUT_S = 0.010  # a controller's transmit buffer gives up after this wait


class _Medium:
    """The bus time booked by recent frames: (time, arbitration id, bits) of the last
    ``TX_TIMEOUT_S``."""

    def __init__(self, bitrate: int) -> None:
        self.bitrate = bitrate
        self.lock = threading.Lock()
        self.recent: collections.deque[tuple[float, int, int]] = collections.deque()
        self.bits_sent = 0


_MEDIA: dict[str, _Medium] = {}
_MEDIA_LOCK = threading.Lock()


def _medium(channel: str, bitrate: int) -> _Medium:
    with _MEDIA_LOCK:
        m = _MEDIA.get(channel)
        if m is None or m.bitrate != bitrate:
            m = _MEDIA[channel] = _Medium(bitrate)
        return m


class LimitedBus(can.BusABC):
    """A python-can bus (``virtual``, in-process) on a medium of ``bitrate`` bit/s.

    Arbitration: a frame gets onto the bus within the transmit timeout unless the frames of
    its own or higher priority (an equal or lower identifier) already fill that time; frames
    of lower priority never delay it, as on a real bus. So a device sending identifier 0
    back to back silences every other node, and their controllers report it.
    """

    def __init__(self, channel: str, bitrate: int = 1_000_000, *,
                 tx_timeout_s: float = TX_TIMEOUT_S, **kwargs: Any) -> None:
        self._inner = can.Bus(interface="virtual", channel=channel, **kwargs)
        self._medium = _medium(channel, int(bitrate))
        self._tx_timeout = float(tx_timeout_s)
        self.channel_info = f"virtual {channel} limited to {bitrate} bit/s"
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        bits = worst_case_bits(len(msg.data), msg.is_extended_id)
        m = self._medium
        ident = msg.arbitration_id
        now = time.monotonic()
        capacity = self._tx_timeout * m.bitrate
        with m.lock:
            recent = m.recent
            while recent and recent[0][0] < now - self._tx_timeout:
                recent.popleft()
            ahead = sum(b for _, i, b in recent if i <= ident)
            if ahead + bits > capacity:
                raise can.CanOperationError(
                    f"CAN bus saturated: frame 0x{ident:03X} found no slot on the bus within "
                    f"{self._tx_timeout * 1e3:.0f} ms (frames of higher priority fill it)")
            recent.append((now, ident, bits))
            m.bits_sent += bits
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._inner.recv(timeout), False

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()
