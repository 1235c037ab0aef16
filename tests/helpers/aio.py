"""Running a coroutine from a test: in a thread of its own, so that it works whatever the
test's thread holds (Playwright's sync API keeps an event loop running in the thread of the
browser tests' xdist worker for the whole session)."""

from __future__ import annotations

import asyncio
import concurrent.futures
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")


def run_coroutine(coro: Coroutine[Any, Any, T]) -> T:
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="test-asyncio") as ex:
        return ex.submit(asyncio.run, coro).result()
