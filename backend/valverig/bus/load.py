"""Worst-case CAN bus load of the rig protocol, bit stuffing included.

Worst-case length of a standard (11-bit) data frame with n data bytes (Tindell/Nolte):
    bits(n) = 8n + 47 + floor((34 + 8n - 1) / 4)
(44 bits of frame overhead plus 3 interframe bits, and one stuff bit per 4 bits of the
34 + 8n bits that are subject to stuffing, in the worst case.)
"""

from __future__ import annotations

from dataclasses import dataclass

from .codec import database

HEARTBEAT_HZ = 10.0
STATUS_MAX_HZ = 100.0


def worst_case_bits(n_bytes: int, extended: bool = False) -> int:
    if extended:
        return 8 * n_bytes + 67 + (54 + 8 * n_bytes - 1) // 4
    return 8 * n_bytes + 47 + (34 + 8 * n_bytes - 1) // 4


@dataclass(frozen=True)
class FrameLoad:
    name: str
    frame_id: int
    length: int
    rate_hz: float
    bits: int

    @property
    def bits_per_s(self) -> float:
        return self.bits * self.rate_hz


def message_rates(rate_hz: float) -> dict[str, float]:
    """How often each frame is sent at control rate ``rate_hz``."""
    return {
        "RigCommand": rate_hz, "RigMeasureMotion": rate_hz, "RigMeasurePressure": rate_hz,
        "RigStatus": min(rate_hz, STATUS_MAX_HZ), "WorkerHeartbeat": HEARTBEAT_HZ,
        "RigHeartbeat": HEARTBEAT_HZ,
        # once per run; counted at its ceiling (a run a second) so the worst case holds
        "RigArm": 1.0,
    }


def bus_load(rate_hz: float = 500.0, bitrate: int = 1_000_000) -> tuple[list[FrameLoad], float]:
    """Per-frame loads and the total load as a fraction of ``bitrate``."""
    if rate_hz <= 0 or bitrate <= 0:
        raise ValueError("rate and bitrate must be positive")
    rows = []
    for name, hz in message_rates(rate_hz).items():
        m = database().get_message_by_name(name)
        rows.append(FrameLoad(name, m.frame_id, m.length, hz,
                              worst_case_bits(m.length, m.is_extended_frame)))
    return rows, sum(r.bits_per_s for r in rows) / bitrate
