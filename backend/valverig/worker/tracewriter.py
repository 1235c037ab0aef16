"""The trace writer: the control loop hands it blocks of samples; a background thread cuts
them into chunks and commits them, so the loop never waits for the database.

::

    control loop --put(block)--> queue --> writer thread: cut chunks <= 0.1 s of time_s,
                                           seq 0, 1, 2, ... --> one transaction per batch

* A chunk spans at most ``chunk_span_s`` (0.1 s) of ``time_s``: it holds the samples with
  ``t0 <= time_s < t0 + 0.1 s``, ``t0`` its first sample's time. A chunk not yet full is written
  anyway once its first sample has waited ``flush_after_s`` (0.25 s of wall time), so live
  viewers see data within a few hundred milliseconds even when samples arrive slowly; the
  next samples then start a new chunk.
* Under load (a slow database, a lockstep run faster than real time) every chunk that is
  ready is written in one transaction, up to ``max_batch_chunks`` at a time.
* Every batch is committed: what is written survives a crash of the worker and is readable
  while the run runs. Each write uses its own Session (the engine is thread-safe).
* A transient database error (connection lost, database locked) is retried with back-off
  while the samples stay buffered in memory (at most ``max_backlog_samples``); before a
  retry the writer asks which chunks did reach the database, so nothing is stored twice.
  Any other error, or overflowing the buffer, stops the writing: :attr:`error` tells, and
  :meth:`close` raises :class:`TraceWriteError`. Not done yet: spilling the buffer to a local
  spool file (DESIGN sec. 5) when the database stays away longer than the buffer lasts.

Errors::

    RuntimeError
     └── TraceWriteError      the trace was not (entirely) stored
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Mapping, Sequence

import numpy as np
from sqlalchemy.exc import DBAPIError, IntegrityError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from valverig.db import traces
from valverig.db.session import transaction

log = logging.getLogger("valverig.worker.trace")

TIME = "time_s"
CHUNK_SPAN_S = 0.1
FLUSH_AFTER_S = 0.05  # a partly filled chunk waits at most this long: live viewers stay current
MAX_BATCH_CHUNKS = 200
# 10 minutes at 1 kHz
MAX_BACKLOG_SAMPLES = 600_000
RETRY_FIRST_S = 0.05
RETRY_MAX_S = 2.0

_STOP = object()


class TraceWriteError(RuntimeError):
    """The trace was not (entirely) written to the database."""


def _transient(err: BaseException) -> bool:
    """A database error worth retrying: the connection or the lock, not the data."""
    if isinstance(err, IntegrityError):
        return False
    if isinstance(err, OperationalError):
        return True
    return isinstance(err, DBAPIError) and bool(err.connection_invalidated)


class TraceWriter:
    """Writes one run's trace in chunks from a background thread (started at construction).

    ``put`` and ``close`` may be called from any thread; ``put`` never blocks on the
    database.
    """

    def __init__(self, factory: sessionmaker[Session], run_id: int, channels: Sequence[str], *,
                 first_seq: int = 0, chunk_span_s: float = CHUNK_SPAN_S,
                 flush_after_s: float = FLUSH_AFTER_S, max_batch_chunks: int = MAX_BATCH_CHUNKS,
                 max_backlog_samples: int = MAX_BACKLOG_SAMPLES) -> None:
        names = list(channels)
        if TIME not in names:
            raise ValueError(f"channels must include {TIME!r}, got {names}")
        if len(set(names)) != len(names):
            raise ValueError(f"channels must be unique, got {names}")
        if chunk_span_s <= 0 or flush_after_s <= 0 or max_batch_chunks < 1:
            raise ValueError("chunk_span_s and flush_after_s must be > 0, max_batch_chunks >= 1")
        self.run_id = run_id
        self.channels = names
        self._factory = factory
        self._span = float(chunk_span_s)
        self._flush_after = float(flush_after_s)
        self._max_batch = int(max_batch_chunks)
        self._max_backlog = int(max_backlog_samples)
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._lock = threading.Lock()  # guards everything below, shared with the thread
        self._last_t = -np.inf
        self._closed = False
        self._backlog = 0  # samples put but not yet committed
        self._written = 0
        self._chunks = 0
        self._next_seq = int(first_seq)
        self._error: BaseException | None = None
        self._dropped = 0
        self._abandon = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"trace-writer-run-{run_id}",
                                        daemon=True)
        self._thread.start()

    # -- the control loop's side ---------------------------------------------------------

    def put(self, block: Mapping[str, np.ndarray]) -> None:
        """Queue a block: the declared channels, equal lengths, ``time_s`` increasing (also
        across blocks). The arrays are copied. Raises ValueError for a malformed block and
        RuntimeError after :meth:`close`; never waits for the database."""
        if set(block) != set(self.channels):
            missing = [c for c in self.channels if c not in block]
            extra = [c for c in block if c not in self.channels]
            raise ValueError(f"block channels differ from the trace's: missing {missing}, "
                             f"unexpected {extra}")
        arrays = {}
        n = None
        for c in self.channels:
            a = np.asarray(block[c])
            if a.ndim != 1:
                raise ValueError(f"channel {c!r} must be one-dimensional, got shape {a.shape}")
            if n is None:
                n = len(a)
            elif len(a) != n:
                raise ValueError(f"channel {c!r} has {len(a)} samples, {self.channels[0]!r} "
                                 f"has {n}")
            dtype = a.dtype if a.dtype in (np.float32, np.float64) else np.float64
            arrays[c] = np.array(a, dtype=dtype, copy=True)
        if not n:
            return
        t = arrays[TIME]
        if not (np.all(np.diff(t) > 0) and np.isfinite(t[0]) and np.isfinite(t[-1])):
            raise ValueError("time_s must be finite and strictly increasing within a block")
        with self._lock:
            if self._closed:
                raise RuntimeError(f"the trace writer of run {self.run_id} is closed")
            if not t[0] > self._last_t:
                raise ValueError(f"time_s must increase across blocks: {t[0]!r} follows "
                                 f"{self._last_t!r}")
            self._last_t = float(t[-1])
            if self._error is not None:
                self._dropped += n
                return
            if self._backlog + n > self._max_backlog:
                self._error = TraceWriteError(
                    f"run {self.run_id}: more than {self._max_backlog} samples waiting for "
                    "the database; the trace is incomplete from here on")
                self._dropped += n
                log.error("%s", self._error)
                return
            self._backlog += n
            # under the lock, so that nothing can be queued behind close()'s stop mark
            self._queue.put(arrays)

    def close(self, timeout: float = 30.0) -> None:
        """Write everything queued (the last chunk may be short), stop the thread; raise
        TraceWriteError when something was not written (a database error, or not flushed
        within ``timeout`` seconds). Calling it again raises the same way or returns."""
        with self._lock:
            if not self._closed:
                self._closed = True
                self._queue.put(_STOP)
        self._thread.join(timeout)
        if self._thread.is_alive():
            self._abandon.set()
            self._thread.join(5.0)
            with self._lock:
                if self._error is None:
                    self._error = TraceWriteError(
                        f"run {self.run_id}: the trace was not flushed within {timeout} s "
                        f"({self._backlog} samples not written)")
        with self._lock:
            err = self._error
        if err is not None:
            if isinstance(err, TraceWriteError):
                raise err
            raise TraceWriteError(f"run {self.run_id}: writing the trace failed: "
                                  f"{type(err).__name__}: {err}") from err

    @property
    def samples_written(self) -> int:
        """Samples committed so far."""
        with self._lock:
            return self._written

    @property
    def chunks_written(self) -> int:
        with self._lock:
            return self._chunks

    @property
    def backlog_samples(self) -> int:
        """Samples put but not yet committed."""
        with self._lock:
            return self._backlog

    @property
    def error(self) -> BaseException | None:
        """The error that stopped the writing (None while all is well)."""
        with self._lock:
            return self._error

    # -- the writer thread ---------------------------------------------------------------

    def _run(self) -> None:
        open_parts: list[dict[str, np.ndarray]] = []  # samples of the chunk being filled
        open_since = 0.0  # when its first sample arrived (monotonic)
        ready: list[dict[str, np.ndarray]] = []
        stopping = False
        while True:
            timeout = None
            if open_parts:
                timeout = max(0.0, open_since + self._flush_after - time.monotonic())
            items = self._take(timeout)
            for item in items:
                if item is _STOP:
                    stopping = True
                    continue
                assert isinstance(item, dict)
                if not open_parts:
                    open_since = time.monotonic()
                open_parts.append(item)
                done, open_parts = self._cut(open_parts)
                ready.extend(done)
                if open_parts and done:
                    open_since = time.monotonic()
            if open_parts and (stopping or time.monotonic() >= open_since + self._flush_after):
                ready.append(_join(open_parts))
                open_parts = []
            while ready:
                batch, ready = ready[: self._max_batch], ready[self._max_batch :]
                if not self._write(batch):
                    return
            if stopping:
                return

    def _take(self, timeout: float | None) -> list[object]:
        """Wait for at least one item (up to ``timeout``), then take all that are queued."""
        try:
            items = [self._queue.get(timeout=timeout)]
        except queue.Empty:
            return []
        while True:
            try:
                items.append(self._queue.get_nowait())
            except queue.Empty:
                return items

    def _cut(self, parts: list[dict[str, np.ndarray]]
             ) -> tuple[list[dict[str, np.ndarray]], list[dict[str, np.ndarray]]]:
        """(the complete chunks, what remains of the open one)."""
        block = _join(parts)
        t = block[TIME]
        done = []
        start = 0
        while start < len(t):
            end = int(np.searchsorted(t, t[start] + self._span, side="left"))
            if end >= len(t):
                break
            done.append({k: v[start:end] for k, v in block.items()})
            start = end
        rest = [{k: v[start:] for k, v in block.items()}] if start < len(t) else []
        return done, rest

    def _write(self, batch: list[dict[str, np.ndarray]]) -> bool:
        """Commit the batch (seq numbers continue the run's), retrying transient errors;
        False when the writing has stopped for good."""
        with self._lock:
            if self._error is not None:
                return False
            first = self._next_seq
        numbered = list(enumerate(batch, start=first))
        delay = RETRY_FIRST_S
        retried = False
        while True:
            try:
                with transaction(self._factory) as session:
                    if retried:
                        # the failed attempt may have committed before its answer was lost
                        stored = traces.last_seq(session, run_id=self.run_id)
                        numbered = [(s, ch) for s, ch in numbered if s > stored]
                    traces.append_chunks(session, run_id=self.run_id, chunks=numbered)
                break
            except Exception as err:
                if not _transient(err) or self._abandon.is_set():
                    with self._lock:
                        self._error = err
                    log.error("run %s: writing trace chunks %s.. failed: %s", self.run_id,
                              first, err)
                    return False
                log.warning("run %s: database unavailable (%s); retrying in %.2f s",
                            self.run_id, type(err).__name__, delay)
                if self._abandon.wait(delay):
                    with self._lock:
                        self._error = err
                    return False
                delay = min(2 * delay, RETRY_MAX_S)
                retried = True
        total = sum(len(ch[TIME]) for ch in batch)
        with self._lock:
            self._next_seq = first + len(batch)
            self._written += total
            self._chunks += len(batch)
            self._backlog -= total
        return True


def _join(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    if len(parts) == 1:
        return parts[0]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
