"""One database poller per watched run or campaign, fanned out in memory to every stream.

A hundred browsers watching one run cost one poll every 50 ms, not a hundred: each
:class:`Feed` polls while it has subscribers, keeps what it read, and wakes its subscribers
when something changed. A stream that needs what the feed does not hold (a viewer resuming
far back, the rest of a finished run's trace) reads it itself, through
:attr:`Hub.reads` (a few at a time). No stream holds a database connection between polls:
each poll opens a session and closes it.

Feeds and their events belong to one event loop (uvicorn runs one; tests run one per
client): :class:`Hubs` keeps a hub per loop.
"""

from __future__ import annotations

import asyncio
import logging
from collections import OrderedDict
from collections.abc import Awaitable, Callable, Hashable
from typing import Any, Generic, TypeVar

import anyio

from .admission import Gate, PerLoop

log = logging.getLogger("valverig.api.events")

S = TypeVar("S")
T = TypeVar("T")
READ_SLOTS = 4
KEPT_READS = 256
READ_WAIT_S = 30.0
RETRY_MAX_S = 2.0


class Feed(Generic[S]):
    """The shared view of one watched thing: its latest ``value`` (what the poller made of
    its polls) and a ``version`` that grows on every change."""

    def __init__(self, key: Hashable, value: S) -> None:
        self.key = key
        self.value = value
        self.version = 0
        self.subscribers = 0
        self.ended = False
        self._changed = asyncio.Event()

    def publish(self) -> None:
        self.version += 1
        self._changed.set()
        self._changed = asyncio.Event()

    async def wait(self, seen: int, timeout_s: float) -> None:
        """Return once ``version`` is past ``seen``, or after ``timeout_s``."""
        if self.version != seen or self.ended:
            return
        event = self._changed
        with anyio.move_on_after(max(0.0, timeout_s)):
            await event.wait()


Poll = Callable[[Feed[Any]], Awaitable[bool]]


class Hub:
    """The feeds of one event loop. ``poll(feed)`` updates ``feed.value`` from the database
    and returns whether the thing has ended (the feed's poller then stops)."""

    def __init__(self) -> None:
        self._feeds: dict[Hashable, Feed[Any]] = {}
        self.reads = Gate(READ_SLOTS, READ_WAIT_S, "event stream catch-up reads")
        self._kept: OrderedDict[Hashable, Any] = OrderedDict()
        self._reading: dict[Hashable, asyncio.Task[Any]] = {}

    async def shared_read(self, key: Hashable, read: Callable[[], Awaitable[T]],
                          keep: Callable[[T], bool]) -> T:
        """``read()``, once for all the streams that ask for ``key`` at the same time (a
        hundred viewers opening one run read its start once), through :attr:`reads`; a
        result for which ``keep`` is true (it can no longer change) is kept for later
        streams (the :data:`KEPT_READS` latest)."""
        if key in self._kept:
            self._kept.move_to_end(key)
            return self._kept[key]
        task = self._reading.get(key)
        if task is None:
            async def guarded() -> T:
                async with self.reads.slot():
                    return await read()

            task = self._reading[key] = asyncio.get_running_loop().create_task(guarded())
            task.add_done_callback(lambda t: self._done(key, t, keep))
        # a stream that goes away does not cancel the read the others wait for
        return await asyncio.shield(task)

    def _done(self, key: Hashable, task: asyncio.Task[Any], keep: Callable[[Any], bool]) -> None:
        self._reading.pop(key, None)
        if task.cancelled() or task.exception() is not None:
            return
        value = task.result()
        if keep(value):
            self._kept[key] = value
            while len(self._kept) > KEPT_READS:
                self._kept.popitem(last=False)

    def subscribe(self, key: Hashable, initial: Callable[[], S], poll: Poll,
                  interval_s: float) -> Feed[S]:
        feed = self._feeds.get(key)
        if feed is None or feed.ended:
            feed = self._feeds[key] = Feed(key, initial())
            asyncio.get_running_loop().create_task(self._run(feed, poll, interval_s))
        feed.subscribers += 1
        return feed

    def unsubscribe(self, feed: Feed[Any]) -> None:
        feed.subscribers -= 1

    def feeds(self) -> int:
        return len(self._feeds)

    async def _run(self, feed: Feed[Any], poll: Poll, interval_s: float) -> None:
        delay = interval_s
        try:
            while feed.subscribers > 0:
                try:
                    ended = await poll(feed)
                    delay = interval_s
                except Exception as err:  # the database away: the streams wait and retry
                    log.warning("event feed %s: poll failed (%s); retrying", feed.key,
                                str(err).splitlines()[0][:200] if str(err) else type(err))
                    ended = False
                    delay = min(max(delay * 2, interval_s), RETRY_MAX_S)
                if ended:
                    break
                await anyio.sleep(delay)
        finally:
            feed.ended = True
            feed.publish()
            if self._feeds.get(feed.key) is feed:
                del self._feeds[feed.key]


class Hubs:
    """A :class:`Hub` per event loop (``app.state.event_hubs``)."""

    def __init__(self) -> None:
        self._hubs: PerLoop[Hub] = PerLoop(Hub)

    def get(self) -> Hub:
        return self._hubs.get()
