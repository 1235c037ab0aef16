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


class SpecBook(dict):
    """The simulated node's loader in tests without a database: run id -> RunSpec (what the
    worker's RigArm frame names; the seed it carries replaces the spec's)."""

    def __call__(self, run_id: int, seed: int):
        from dataclasses import replace

        spec = self[run_id]
        return replace(spec, options=replace(spec.options, seed=seed))


class SimRig:
    """A simulated rig as the worker has one with ``--simulated``: a CAN rig on the
    in-process virtual bus and the simulated node started beside it (no database: the
    node's runs come from :attr:`book`)."""

    def __init__(self, channel: str, pacing: str = "lockstep", *,
                 bitrate: int | None = None, **node_kw) -> None:
        from valverig.bus.factory import open_bus
        from valverig.bus.simnode import SimulatedRigNode
        from valverig.worker.rig import CanRig

        self.book = SpecBook()
        self.node = SimulatedRigNode(channel, pacing=pacing, loader=self.book,
                                     bus_bitrate=bitrate, **node_kw).start()
        self.rig = CanRig(open_bus("virtual", channel, bitrate or 1_000_000,
                                   limit_bandwidth=bitrate is not None), pacing=pacing,
                          direct_read=False)

    @property
    def link(self):
        return self.rig.link

    def executor(self, **kw):
        from valverig.worker.runner import RunExecutor

        return RunExecutor(self.rig, **kw)

    def run(self, run_id: int, spec, sink, *, executor=None, **execute_kw):
        """Execute ``spec`` as run ``run_id`` (registered with the node first)."""
        self.book[run_id] = spec
        return (executor or self.executor()).execute(run_id, spec, sink, **execute_kw)

    def close(self) -> None:
        self.rig.close()
        self.node.stop()
