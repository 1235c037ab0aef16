"""The after-run metrics' samples live on disk while a run runs (an endurance job must not
grow the worker), and a full disk moves them to memory instead of losing them."""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest

from valverig.worker.metric_buffer import MetricBuffer


def _blocks(n: int, rows: int = 50, cols: int = 6, start: float = 0.0) -> list[np.ndarray]:
    base = start + np.arange(n * rows * cols, dtype=float).reshape(n * rows, cols)
    return [base[k * rows:(k + 1) * rows] for k in range(n)]


def test_blocks_go_to_a_scratch_file_and_come_back_intact(tmp_path):
    blocks = _blocks(40)
    with MetricBuffer(6, tmp_path) as buf:
        for b in blocks:
            buf.append(b[:, :])
        assert buf.on_disk and buf.rows == 2000
        assert buf.disk_bytes == 2000 * 6 * 8
        # unlinked at once: a killed worker leaves no file behind
        assert list(tmp_path.iterdir()) == []
        arr = buf.array()
        assert isinstance(arr, np.memmap) and not arr.flags.writeable
        np.testing.assert_array_equal(arr, np.concatenate(blocks))
    np.testing.assert_array_equal(arr, np.concatenate(blocks))  # the map outlives close()


def test_columns_of_a_wider_block_and_a_wrong_width_is_refused(tmp_path):
    wide = np.arange(120.0).reshape(10, 12)
    with MetricBuffer(3, tmp_path) as buf:
        buf.append(wide[:, [0, 4, 7]])  # a non-contiguous selection, as the runner keeps it
        np.testing.assert_array_equal(buf.array(), wide[:, [0, 4, 7]])
        with pytest.raises(ValueError, match="3 columns"):
            buf.append(wide)


class _FillsUp(MetricBuffer):
    """A scratch disk that fills up after ``room`` bytes: a write then stores what fits
    (a partial row) and the next one fails with ENOSPC, as a real file system does."""

    room = 10 * 50 * 6 * 8 + 100

    def _write(self, fd: int, data: memoryview) -> int:
        if self.room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = super()._write(fd, data[:self.room])
        self.room -= n
        return n


def test_a_full_disk_moves_the_rows_to_memory_and_keeps_every_one(tmp_path):
    blocks = _blocks(30)
    buf = _FillsUp(6, tmp_path)
    for b in blocks:
        buf.append(b)
    assert not buf.on_disk and buf.disk_bytes == 0
    assert buf.rows == 1500
    np.testing.assert_array_equal(buf.array(), np.concatenate(blocks))
    buf.close()


def test_no_scratch_directory_means_memory(tmp_path):
    buf = MetricBuffer(6, tmp_path / "does-not-exist")
    assert not buf.on_disk
    for b in _blocks(3):
        buf.append(b)
    np.testing.assert_array_equal(buf.array(), np.concatenate(_blocks(3)))
    assert buf.array().shape == (150, 6)
    buf.close()
    with MetricBuffer(2, tmp_path) as empty:
        assert empty.array().shape == (0, 2)
