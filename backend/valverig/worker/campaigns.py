"""The compute worker (``valverig worker --campaigns``): bound to no rig, it takes only
campaign chunks from the database, runs them on its executor (local threads or Dask) and
stores their results. A rig's worker never takes campaign work; this one never takes runs.

Loop: keep the executor full (claim a chunk whenever fewer are in flight than the executor
has threads), store each chunk's results as it ends; a background thread renews the leases
of the chunks in flight every second and drops those no longer held (campaign cancelled,
or lease lost). A worker that dies loses at most the chunks in flight: their leases expire
and another worker claims them again; results stored are never counted twice
(:mod:`valverig.worker.campaign_store`).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from dataclasses import dataclass
from typing import Any

from sqlalchemy.exc import InterfaceError, OperationalError

from ..db.session import make_engine
from ..physics.campaign import NOMINAL_TRACE_CHANNELS, nominal_traces, run_chunk
from .campaign_store import CampaignStore, ClaimedChunk
from .executors import ChunkExecutor, ChunkFuture, make_executor
from .process import require_known_schema, stop_on_signals

log = logging.getLogger(__name__)
RENEW_S = 1.0
TRACE_POINTS = 1500


@dataclass(frozen=True)
class CampaignWorkerOptions:
    database_url: str
    dask_scheduler: str | None = None
    threads: int | None = None  # local executor: threads (default one per core)
    lease_s: float = 10.0
    poll_s: float = 0.2
    max_chunks: int | None = None  # exit after this many chunks (tests, benchmarks)


def traces_for_plot(definition: dict[str, Any]) -> dict[str, Any]:
    """The nominal traces of the campaign, min/max-decimated for its plot."""
    from ..reports.decimate import minmax_decimate

    out: dict[str, Any] = {}
    for strategy, chans in nominal_traces(definition).items():
        dec, _ = minmax_decimate(chans, TRACE_POINTS)
        out[strategy] = {k: [float(v) for v in dec[k]] for k in NOMINAL_TRACE_CHANNELS
                         if k in dec}
    return out


@dataclass
class _InFlight:
    chunk: ClaimedChunk
    future: ChunkFuture
    started: float
    traces: ChunkFuture | None = None


class CampaignWorker:
    def __init__(self, opts: CampaignWorkerOptions, *, executor: ChunkExecutor | None = None
                 ) -> None:
        self.opts = opts
        self.stop = threading.Event()
        self.engine = make_engine(opts.database_url)
        require_known_schema(self.engine)
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:campaigns:{uuid.uuid4().hex[:6]}"
        self.store = CampaignStore(self.engine, worker_id=self.worker_id, lease_s=opts.lease_s)
        self.executor = executor or make_executor(opts.dask_scheduler, threads=opts.threads)
        self.inflight: dict[int, _InFlight] = {}
        self._lock = threading.Lock()
        # set when a chunk's future ends (or on stop): the loop stores it and claims the next
        # at once instead of at its next poll
        self._wake = threading.Event()
        self.chunks_done = 0
        self.claimed = 0

    # -- background: leases ------------------------------------------------------------

    def _renew_loop(self) -> None:
        while not self.stop.wait(RENEW_S):
            with self._lock:
                ids = list(self.inflight)
            if not ids:
                continue
            try:
                held = self.store.renew(ids)
            except (OperationalError, InterfaceError) as err:
                log.warning("renew: database unavailable (%s)", str(err).splitlines()[0])
                continue
            for cid in set(ids) - held:
                with self._lock:
                    f = self.inflight.pop(cid, None)
                if f is not None:
                    f.future.cancel()
                    log.info("chunk %s (campaign %s) dropped: no longer held (cancelled or "
                             "taken over)", cid, f.chunk.campaign_id)

    # -- the loop ------------------------------------------------------------------------

    def _submit(self, c: ClaimedChunk) -> None:
        fut = self.executor.submit(run_chunk, c.definition, c.start, c.stop)
        tr = self.executor.submit(traces_for_plot, c.definition) if c.needs_traces else None
        for f in (fut, tr):
            if f is not None:
                f.add_done_callback(lambda _f: self._wake.set())
        with self._lock:
            self.inflight[c.chunk_id] = _InFlight(c, fut, time.perf_counter(), tr)
        log.info("campaign %s chunk %s (units %s-%s, attempt %s) on %s", c.campaign_id, c.seq,
                 c.start, c.stop - 1, c.attempt, self.executor.name)

    def _collect(self) -> None:
        with self._lock:
            ready = [f for f in self.inflight.values()
                     if f.future.done() and (f.traces is None or f.traces.done())]
        for f in ready:
            c = f.chunk
            try:
                if f.traces is not None:
                    self.store.store_traces(c.campaign_id, f.traces.result())
                results = f.future.result()
            except Exception as err:
                log.error("campaign %s chunk %s failed: %s", c.campaign_id, c.seq, err)
                self.store.fail(c, f"chunk {c.seq} (units {c.start}-{c.stop - 1}): "
                                f"{type(err).__name__}: {err}")
            else:
                wall = time.perf_counter() - f.started
                if self.store.complete(c, results, wall_s=wall):
                    log.info("campaign %s chunk %s stored (%.1f s)", c.campaign_id, c.seq, wall)
                else:
                    log.info("campaign %s chunk %s not stored: no longer held", c.campaign_id,
                             c.seq)
            with self._lock:
                self.inflight.pop(c.chunk_id, None)
            self.chunks_done += 1

    def _may_claim(self) -> bool:
        if self.opts.max_chunks is not None and self.claimed >= self.opts.max_chunks:
            return False
        with self._lock:
            n = len(self.inflight)
        return n < self.executor.capacity()

    def serve_forever(self) -> int:
        bg = threading.Thread(target=self._renew_loop, name="campaign-leases", daemon=True)
        bg.start()
        log.info("compute worker %s: executor %s", self.worker_id, self.executor.name)
        try:
            while not self.stop.is_set():
                try:
                    self._collect()
                    if (self.opts.max_chunks is not None and self.claimed >= self.opts.max_chunks
                            and not self.inflight):
                        break
                    if self._may_claim():
                        c = self.store.claim()
                        if c is not None:
                            self.claimed += 1
                            self._submit(c)
                            continue
                except (OperationalError, InterfaceError) as err:
                    log.warning("database unavailable (%s)", str(err).splitlines()[0])
                    self.stop.wait(1.0)
                    continue
                self._wake.wait(self.opts.poll_s)
                self._wake.clear()
        finally:
            self.stop.set()
            bg.join(timeout=2.0)
            self.close()
        return 0

    def close(self) -> None:
        with self._lock:
            ids = list(self.inflight)
            for f in self.inflight.values():
                f.future.cancel()
            self.inflight.clear()
        try:
            self.store.release(ids)
        except Exception as err:  # the leases expire anyway
            log.warning("could not release chunks %s: %s", ids, err)
        self.executor.close()
        self.engine.dispose()


def run_campaign_worker(opts: CampaignWorkerOptions) -> int:
    w = CampaignWorker(opts)
    stop_on_signals(w.stop, w._wake)  # re-entrant signals ignored (a second one deadlocked)
    return w.serve_forever()
