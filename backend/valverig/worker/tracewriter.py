"""The trace writer: the control loop hands it blocks of samples; a background thread cuts
them into chunks and commits them, so the loop never waits for the database.

::

    control loop --put(block)--> queue --> writer thread: cut chunks <= 0.1 s of time_s,
                                           seq 0, 1, 2, ... --> one transaction per batch

* A chunk spans at most ``chunk_span_s`` (0.1 s) of ``time_s``: it holds the samples with
  ``t0 <= time_s < t0 + 0.1 s``, ``t0`` its first sample's time. A chunk not yet full is written
  anyway once its first sample has waited ``flush_after_s`` (50 ms of wall time), so live
  viewers see data within a fraction of a second even when samples arrive slowly; the
  next samples then start a new chunk.
* Under load (a slow database, a lockstep run faster than real time) every chunk that is
  ready is written in one transaction, up to ``max_batch_chunks`` at a time.
* Every batch is committed: what is written survives a crash of the worker and is readable
  while the run runs. Each write uses its own Session (the engine is thread-safe).
* A transient database error (connection lost, database locked) is retried with back-off
  while the samples stay buffered; before a retry the writer asks which chunks did reach
  the database, so nothing is stored twice. The buffer is bounded in memory
  (``max_memory_samples``); when the outage lasts longer, the oldest chunks go to a local
  spool file (``spool_path``, DESIGN sec. 5) and are written from it, in order, once the
  database answers again. Without a spool, ``max_backlog_samples`` may wait in memory.
* Any other error (the database refusing the data), a spool that cannot be written (disk
  full), or overflowing the memory stops the writing: :attr:`error` tells at once (the
  control loop polls it and aborts the run) and :meth:`close` raises
  :class:`TraceWriteError`.

Errors::

    RuntimeError
     └── TraceWriteError      the trace was not (entirely) stored
"""

from __future__ import annotations

import collections
import itertools
import logging
import queue
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from sqlalchemy.exc import DBAPIError, IntegrityError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from valverig.db import traces
from valverig.db.session import transaction

from .spool import Spool

log = logging.getLogger("valverig.worker.trace")

TIME = "time_s"
CHUNK_SPAN_S = 0.1
FLUSH_AFTER_S = 0.05  # a partly filled chunk waits at most this long: live viewers stay current
MAX_BATCH_CHUNKS = 200
# 10 minutes at 1 kHz: without a spool, the most that waits in memory
MAX_BACKLOG_SAMPLES = 600_000
# with a spool, what stays in memory before the oldest chunks go to the file (1 min at 1 kHz)
MAX_MEMORY_SAMPLES = 60_000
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
                 max_backlog_samples: int = MAX_BACKLOG_SAMPLES,
                 max_memory_samples: int = MAX_MEMORY_SAMPLES,
                 spool_path: Path | None = None) -> None:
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
        self._max_memory = int(max_memory_samples)
        self._spool = Spool(spool_path, names) if spool_path is not None else None
        self._spooled = 0  # samples in the spool file
        self._unsure = False  # a write failed: did it commit before the error?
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
            if self._backlog - self._spooled + n > self._max_backlog:
                self._error = TraceWriteError(
                    f"run {self.run_id}: more than {self._max_backlog} samples waiting in "
                    "memory for the database; the trace is incomplete from here on")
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
        mem: collections.deque[dict[str, np.ndarray]] = collections.deque()  # ready, newest
        mem_samples = 0
        stopping = False
        retry_at = 0.0  # the database is away until then (monotonic); 0: it answers
        delay = RETRY_FIRST_S
        try:
            while True:
                now = time.monotonic()
                timeout = None
                if open_parts:
                    timeout = max(0.0, open_since + self._flush_after - now)
                if retry_at:
                    timeout = max(0.0, min(timeout if timeout is not None else 1e9,
                                           retry_at - now))
                if stopping:
                    timeout = 0.0 if not retry_at else timeout
                for item in self._take(timeout):
                    if item is _STOP:
                        stopping = True
                        continue
                    assert isinstance(item, dict)
                    if not open_parts:
                        open_since = time.monotonic()
                    open_parts.append(item)
                    done, open_parts = self._cut(open_parts)
                    mem.extend(done)
                    mem_samples += sum(len(d[TIME]) for d in done)
                    if open_parts and done:
                        open_since = time.monotonic()
                if open_parts and (stopping or time.monotonic() >= open_since + self._flush_after):
                    chunk = _join(open_parts)
                    mem.append(chunk)
                    mem_samples += len(chunk[TIME])
                    open_parts = []
                # an outage longer than the memory lasts: the oldest chunks go to the spool
                while self._spool is not None and retry_at and mem_samples > self._max_memory:
                    chunk = mem.popleft()
                    n = len(chunk[TIME])
                    try:
                        self._spool.append(chunk)
                    except OSError as err:
                        self._fail(TraceWriteError(
                            f"run {self.run_id}: the database is unavailable and the spool file "
                            f"{self._spool.path} cannot be written ({err.strerror or err}); the "
                            "trace is incomplete from here on"))
                        return
                    mem_samples -= n
                    with self._lock:
                        self._spooled += n
                    if len(self._spool) == 1:
                        log.warning("run %s: database away for long; spooling the trace to %s",
                                    self.run_id, self._spool.path)
                if retry_at and time.monotonic() < retry_at:
                    if stopping and self._abandon.is_set():
                        self._fail(TraceWriteError(
                            f"run {self.run_id}: the database did not come back in time "
                            f"({self.backlog_samples} samples not written)"))
                        return
                    continue
                # write: the spool first (oldest), then memory, one batch per transaction
                while (self._spool is not None and len(self._spool)) or mem:
                    from_spool = self._spool is not None and len(self._spool) > 0
                    try:
                        batch = (self._spool.peek(self._max_batch) if from_spool
                                 else list(itertools.islice(mem, self._max_batch)))
                    except (OSError, ValueError) as err:
                        self._fail(TraceWriteError(
                            f"run {self.run_id}: the spool file {self._spool.path} cannot be "
                            f"read back ({err}); the trace is incomplete from here on"))
                        return
                    result = self._write_once(batch)
                    if result is None:  # written
                        n = sum(len(ch[TIME]) for ch in batch)
                        if from_spool:
                            self._spool.pop(len(batch))
                            with self._lock:
                                self._spooled -= n
                        else:
                            for _ in batch:
                                mem.popleft()
                            mem_samples -= n
                        retry_at, delay = 0.0, RETRY_FIRST_S
                        continue
                    if not _transient(result) or self._abandon.is_set():
                        self._fail(result)
                        log.error("run %s: writing trace chunks failed: %s", self.run_id, result)
                        return
                    log.warning("run %s: database unavailable (%s); retrying in %.2f s",
                                self.run_id, type(result).__name__, delay)
                    retry_at = time.monotonic() + delay
                    delay = min(2 * delay, RETRY_MAX_S)
                    break
                if stopping and not retry_at and not open_parts:
                    return
        finally:
            if self._spool is not None:
                keep = self.error is not None and len(self._spool) > 0
                if keep:
                    log.error("run %s: %d trace samples not written are kept in %s",
                              self.run_id, self._spool.samples, self._spool.path)
                self._spool.close(remove=not keep)

    def _fail(self, err: BaseException) -> None:
        with self._lock:
            if self._error is None:
                self._error = err
        log.error("%s", err)

    def _take(self, timeout: float | None) -> list[object]:
        """Wait for at least one item (up to ``timeout``), then take all that are queued."""
        try:
            items = [self._queue.get(timeout=timeout) if timeout != 0.0
                     else self._queue.get_nowait()]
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

    def _write_once(self, batch: list[dict[str, np.ndarray]]) -> BaseException | None:
        """Commit the batch (seq numbers continue the run's) in one transaction; None when
        written, else the error. After a failure the next attempt first asks which chunks
        did reach the database (the commit may have succeeded before its answer was lost)."""
        with self._lock:
            first = self._next_seq
        numbered = list(enumerate(batch, start=first))
        try:
            with transaction(self._factory) as session:
                if self._unsure:
                    stored = traces.last_seq(session, run_id=self.run_id)
                    numbered = [(s, ch) for s, ch in numbered if s > stored]
                traces.append_chunks(session, run_id=self.run_id, chunks=numbered)
        except Exception as err:
            self._unsure = True
            return err
        self._unsure = False
        total = sum(len(ch[TIME]) for ch in batch)
        with self._lock:
            self._next_seq = first + len(batch)
            self._written += total
            self._chunks += len(batch)
            self._backlog -= total
        return None


def _join(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    if len(parts) == 1:
        return parts[0]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
