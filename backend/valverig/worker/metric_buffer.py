"""The channels a run's trace metrics need after the run, kept on disk while it runs.

The test-type metrics (steps, loops, strokes, endurance trends; :mod:`valverig.physics.
trace_metrics`) are computed from the run's samples once it ends. Held in memory, an endurance
job would grow the worker without bound: 6 channels x 8 bytes at 500 Hz is 86 MB an hour,
14.5 GB a week. The buffer appends each 0.1 s block to a scratch file (one unbuffered write,
~2.4 kB) and maps it read-only at the end, so the metrics read the file through the page
cache and only their windows become arrays. The file is unlinked when created: nothing is
left behind by a worker that is killed mid-run.

A scratch file that cannot be created or written (disk full) is not the run's failure: the
buffer moves what it holds into memory and goes on there (the run's trace has its own
spool and error path).
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path

import numpy as np

log = logging.getLogger("valverig.worker.metric_buffer")


class MetricBuffer:
    """Rows of ``columns`` float64 values, appended block by block.

    The scratch file is unlinked as soon as it is created: it has no name on disk, so a
    worker that crashes or is killed leaves nothing behind (the kernel frees it with the
    process)."""

    def __init__(self, columns: int, directory: Path | str | None = None) -> None:
        self.columns = columns
        self.rows = 0
        self._memory: list[np.ndarray] = []
        self._fd: int | None = None
        try:
            fd, name = tempfile.mkstemp(prefix="valverig-metrics-", suffix=".f64",
                                        dir=None if directory is None else str(directory))
        except OSError as err:
            log.warning("metric buffer in memory (no scratch file: %s)", err)
        else:
            os.unlink(name)
            self._fd = fd

    @property
    def on_disk(self) -> bool:
        return self._fd is not None

    @property
    def disk_bytes(self) -> int:
        return os.fstat(self._fd).st_size if self._fd is not None else 0

    def append(self, block: np.ndarray) -> None:
        rows = np.ascontiguousarray(block, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != self.columns:
            raise ValueError(f"a block of {self.columns} columns, got shape {rows.shape}")
        if self._fd is not None:
            data = memoryview(rows.tobytes())
            written = 0
            try:
                while written < len(data):
                    written += self._write(self._fd, data[written:])
            except OSError as err:
                log.warning("metric buffer: %s; the rest of the run is kept in memory", err)
                self._to_memory()
            else:
                self.rows += len(rows)
                return
        self._memory.append(rows.copy())
        self.rows += len(rows)

    @staticmethod
    def _write(fd: int, data: memoryview) -> int:
        return os.write(fd, data)

    def _to_memory(self) -> None:
        """Move the whole rows on disk into memory (a partial row of a failed write is
        dropped) and stop using the file. ``pread``: the file offset is the writes'."""
        assert self._fd is not None
        want = self.rows * self.columns * 8
        parts: list[bytes] = []
        got = 0
        try:
            while got < want:
                part = os.pread(self._fd, min(want - got, 1 << 30), got)
                if not part:
                    break
                parts.append(part)
                got += len(part)
        except OSError as err:
            log.error("metric buffer: reading back the scratch file failed: %s", err)
        whole = b"".join(parts)
        usable = len(whole) // (8 * self.columns) * 8 * self.columns
        kept = np.frombuffer(whole[:usable], dtype=np.float64).reshape(-1, self.columns)
        self._close_file()
        self._memory = [kept] if len(kept) else []
        self.rows = len(kept)

    def array(self) -> np.ndarray:
        """All rows, ``(rows, columns)``: a read-only map of the scratch file, or an array."""
        if self._fd is not None:
            if self.rows == 0:
                return np.empty((0, self.columns))
            # a file object of its own (the map keeps the file open after it is closed);
            # the map is at offset 0 whatever the writes' file offset
            with os.fdopen(os.dup(self._fd), "rb") as f:
                return np.memmap(f, dtype=np.float64, mode="r",
                                 shape=(self.rows, self.columns))
        if not self._memory:
            return np.empty((0, self.columns))
        return np.concatenate(self._memory)

    def _close_file(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def close(self) -> None:
        """Release the scratch file (a map returned by :meth:`array` stays readable while it
        is referenced)."""
        self._close_file()
        self._memory = []

    def __enter__(self) -> MetricBuffer:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
