"""An in-memory run sink for runner tests that need no database."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np


class MemoryWriter:
    def __init__(self) -> None:
        self.blocks: list[dict[str, np.ndarray]] = []
        self.closed = False

    def put(self, block: dict[str, np.ndarray]) -> None:
        self.blocks.append(block)

    def close(self, timeout: float = 30.0) -> None:
        self.closed = True

    def trace(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate([b[k] for b in self.blocks]) for k in self.blocks[0]}


@dataclass
class Renewal:
    ok: bool = True
    cancel_requested: bool = False


@dataclass
class MemorySink:
    cancel_at: float | None = None  # monotonic time from which cancel is requested
    artifacts: dict[str, bytes] = field(default_factory=dict)
    writer: MemoryWriter | None = None
    renewals: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def renew(self, run_id: int) -> Renewal:
        self.renewals += 1
        return Renewal(True, self.cancel_requested(run_id))

    def cancel_requested(self, run_id: int) -> bool:
        return self.cancel_at is not None and time.monotonic() >= self.cancel_at

    def trace_writer(self, run_id: int, channels: list[str], units: dict[str, str]):
        self.writer = MemoryWriter()
        return self.writer

    def finish(self, run_id: int, **kw) -> None:  # the process records; the runner does not
        raise AssertionError("the runner must not finish runs itself")

    def store_artifact(self, run_id: int, kind: str, data: bytes, media_type: str) -> None:
        self.artifacts[kind] = data
