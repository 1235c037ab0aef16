"""The trace spool: a local file that holds trace chunks in order while the database is away
for longer than the trace writer's memory buffer lasts (DESIGN.md sec. 5).

The file is a sequence of records, each one chunk: its channels as ``.npy`` arrays
(numpy's own format, so dtype and length come back exactly) in the trace's channel order.
Chunks go in at the end and come out at the front (FIFO); once every chunk has been read
back, the file is emptied. The file lives only as long as the outage; its path is logged
when the writer gives up so that nothing is lost silently.

Errors: ``OSError`` from the file system (``ENOSPC`` when the disk is full) reaches the
caller unchanged; the trace writer turns it into a clear :class:`TraceWriteError`.
"""

from __future__ import annotations

import collections
import contextlib
import os
from pathlib import Path

import numpy as np


class Spool:
    """FIFO of trace chunks in one file (created on the first :meth:`append`)."""

    def __init__(self, path: Path, channels: list[str]) -> None:
        self.path = Path(path)
        self.channels = list(channels)
        self._f = None
        self._read_at = 0
        self._sizes: collections.deque[int] = collections.deque()  # samples per chunk

    def __len__(self) -> int:
        return len(self._sizes)

    @property
    def samples(self) -> int:
        return sum(self._sizes)

    def append(self, chunk: dict[str, np.ndarray]) -> None:
        """Add a chunk at the end; flushed to the OS, so a full disk is seen here."""
        if self._f is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "w+b")  # noqa: SIM115 - kept open for the outage
        self._f.seek(0, os.SEEK_END)
        for c in self.channels:
            np.save(self._f, np.ascontiguousarray(chunk[c]), allow_pickle=False)
        self._f.flush()
        self._sizes.append(len(chunk[self.channels[0]]))

    def peek(self, n: int) -> list[dict[str, np.ndarray]]:
        """The first ``n`` chunks (or fewer), without removing them."""
        assert self._f is not None or not self._sizes
        out = []
        if self._f is None:
            return out
        self._f.seek(self._read_at)
        for _ in range(min(n, len(self._sizes))):
            out.append({c: np.load(self._f, allow_pickle=False) for c in self.channels})
        self._peek_end = self._f.tell()
        return out

    def pop(self, n: int) -> None:
        """Remove the first ``n`` chunks, which the last :meth:`peek` returned."""
        for _ in range(n):
            self._sizes.popleft()
        self._read_at = self._peek_end
        if not self._sizes and self._f is not None:
            self._f.seek(0)
            self._f.truncate()
            self._read_at = 0

    def close(self, *, remove: bool) -> None:
        if self._f is not None:
            with contextlib.suppress(OSError):  # a full disk's unwritten tail: reported
                self._f.close()
            self._f = None
        if remove:
            self.path.unlink(missing_ok=True)
