"""Where a compute worker runs its campaign chunks: in its own process (local executor, one
thread per core: the compiled simulation loop releases the GIL) or on a Dask distributed
cluster (``VALVERIG_DASK_SCHEDULER=tcp://host:8786``), one chunk per Dask task.

Both run the same pure function (:func:`valverig.physics.campaign.run_chunk`) on the same JSON,
so where a chunk runs never changes its numbers. Executors answer futures with ``done()``,
``result()`` and ``cancel()``::

    ChunkExecutor
     ├── LocalExecutor   daemon threads in this process (a stopping worker never waits)
     └── DaskExecutor    distributed.Client(address); capacity = the cluster's threads
"""

from __future__ import annotations

import logging
import os
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, Protocol

from ..extras import DASK, require

log = logging.getLogger(__name__)


class ChunkFuture(Protocol):
    def done(self) -> bool: ...
    def result(self, timeout: float | None = None) -> Any: ...
    def cancel(self) -> bool: ...
    def add_done_callback(self, fn: Callable[[Any], None]) -> None: ...


class ChunkExecutor(Protocol):
    """``capacity()``: how many chunks to keep in flight (its threads plus one waiting, so
    a thread that finishes a chunk starts the next at once)."""

    name: str

    def capacity(self) -> int: ...
    def submit(self, fn: Callable[..., Any], *args: Any) -> ChunkFuture: ...
    def close(self) -> None: ...


class LocalExecutor:
    """``threads`` daemon threads (default: one per core) taking chunks from a queue."""

    name = "local"

    def __init__(self, threads: int | None = None) -> None:
        self.threads = max(1, threads or os.cpu_count() or 1)
        self._q: queue.Queue[tuple[Future[Any], Callable[..., Any], tuple[Any, ...]] | None] = (
            queue.Queue())
        self._workers = [threading.Thread(target=self._loop, name=f"chunk-{i}", daemon=True)
                         for i in range(self.threads)]
        for t in self._workers:
            t.start()

    def _loop(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            fut, fn, args = item
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn(*args))
            except BaseException as err:  # handed to the caller through the future
                fut.set_exception(err)

    def capacity(self) -> int:
        return self.threads + 1

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        fut: Future[Any] = Future()
        self._q.put((fut, fn, args))
        return fut

    def close(self) -> None:
        for _ in self._workers:
            self._q.put(None)


class DaskExecutor:
    """Chunks as tasks of a Dask distributed scheduler at ``address`` (``tcp://host:8786``).
    Each Dask worker process imports valverig and loads the compiled loop from numba's
    cache (the first task of a fresh worker compiles it if the cache is missing)."""

    name = "dask"

    def __init__(self, address: str, *, timeout_s: float = 30.0) -> None:
        Client = require(DASK).Client

        self.address = address
        self.client = Client(address, timeout=timeout_s, set_as_default=False)

    def capacity(self) -> int:
        try:
            n = sum(self.client.nthreads().values())
        except Exception as err:  # the scheduler is unreachable: wait and retry
            log.warning("dask scheduler %s: %s", self.address, err)
            return 0
        return int(n) + 1 if n else 0

    def submit(self, fn: Callable[..., Any], *args: Any) -> ChunkFuture:
        # pure=False: a chunk redone after a lost worker is computed again, not fetched
        return self.client.submit(fn, *args, pure=False)

    def close(self) -> None:
        self.client.close()


def make_executor(dask_scheduler: str | None, *, threads: int | None = None) -> ChunkExecutor:
    """The Dask executor when a scheduler address is set, else the local one."""
    if dask_scheduler:
        return DaskExecutor(dask_scheduler)
    return LocalExecutor(threads)
