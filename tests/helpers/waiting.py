"""Waiting for a condition with a deadline: the one polling loop of the suite."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_for(pred: Callable[[], T], timeout: float, what: str, interval: float = 0.05) -> T:
    """``pred()``'s first truthy value, polled every ``interval`` s; AssertionError naming
    ``what`` after ``timeout`` s (generous margins: the suite runs on loaded machines)."""
    end = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() >= end:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(interval)
