"""Admission control: how much of the service a burst of requests may take, so that nobody
without an account can stop it and a signed-in person is still served.

Every limit refuses at once or after a bounded, asynchronous wait (no thread and no database
connection is held while waiting), with ``Retry-After``:

- **per client address** (settings ``VALVERIG_MAX_UNAUTHENTICATED_PER_ADDRESS``,
  ``VALVERIG_MAX_SSE_PER_ADDRESS``): credentials being checked (concurrent requests with one
  credential share one check, and a credential accepted before is not counted) and
  sign-ins, in flight at once; and open event streams. Beyond: 429.
- **credential lookups** go through a connection pool of their own
  (:data:`AUTH_CONNECTIONS`), as many at once as it has connections: authentication never
  waits behind the routes' pool, and a refused request holds its connection only for its own
  lookup. Half of the pool serves credentials accepted before, so that a flood of made-up
  ones (from however many addresses) never queues before a signed-in user. Beyond
  :data:`LOOKUP_WAIT_S` of waiting: 503.
- **sign-ins** (Argon2 hashing costs tens of milliseconds of CPU) run at most
  :data:`SIGN_IN_SLOTS` at once.
- **the routes' database work**: at most :data:`ROUTE_SLOTS` requests hold a session of the
  main pool at once, fewer than it has connections, so no thread ever waits for a connection
  held by a request that waits for a thread (the deadlock a burst used to cause). Beyond
  :data:`ROUTE_WAIT_S` of waiting: 503.
- **refused credentials** are remembered by digest (:class:`DigestMemory`): a repeated
  bogus, revoked or expired token costs no database lookup. A credential that was refused
  never becomes valid (tokens and sessions are random; revocation, expiry and disabling are
  final), so remembering it changes no answer.

The async primitives belong to one event loop: uvicorn runs one; tests that run several (one
per TestClient) get one set per loop (:class:`PerLoop`). The counters are shared by all and
locked.
"""

from __future__ import annotations

import asyncio
import threading
import time
import weakref
from collections import OrderedDict
from collections.abc import AsyncIterator, Awaitable, Callable, Iterator
from contextlib import asynccontextmanager, contextmanager
from typing import Any, Generic, TypeVar

from valverig.db.errors import ThrottledError, UnavailableError
from valverig.errors import Issue

AUTH_CONNECTIONS = 4  # half for credentials accepted before, half for the others
LOOKUP_WAIT_S = 5.0
SIGN_IN_SLOTS = 2
SIGN_IN_WAIT_S = 10.0
ROUTE_SLOTS = 16
ROUTE_WAIT_S = 10.0
RETRY_AFTER_S = 1
# remembered refused credentials: bounded, so a flood of made-up tokens only cycles it
REFUSED_MEMORY = 20_000
REFUSED_TTL_S = 600.0
# digests that were accepted recently: such a request is not counted as unauthenticated
# while its lookup runs (it is still looked up: a revocation takes effect at once)
KNOWN_MEMORY = 10_000
KNOWN_TTL_S = 3600.0

T = TypeVar("T")


class DigestMemory:
    """Digests seen with one outcome, each for ``ttl_s``, at most ``size`` of them."""

    def __init__(self, size: int, ttl_s: float) -> None:
        self.size = size
        self.ttl_s = ttl_s
        self._seen: OrderedDict[str, float] = OrderedDict()
        self._lock = threading.Lock()

    def add(self, digest: str) -> None:
        with self._lock:
            self._seen[digest] = time.monotonic() + self.ttl_s
            self._seen.move_to_end(digest)
            while len(self._seen) > self.size:
                self._seen.popitem(last=False)

    def __contains__(self, digest: str) -> bool:
        with self._lock:
            until = self._seen.get(digest)
            if until is None:
                return False
            if until < time.monotonic():
                del self._seen[digest]
                return False
            return True

    def discard(self, digest: str) -> None:
        with self._lock:
            self._seen.pop(digest, None)


class AddressCounter:
    """How many requests of a kind each client address has in flight, capped."""

    def __init__(self, limit: int, what: str, setting: str) -> None:
        self.limit = limit
        self.what = what
        self.setting = setting
        self._n: dict[str, int] = {}
        self._lock = threading.Lock()

    def in_flight(self, address: str) -> int:
        with self._lock:
            return self._n.get(address, 0)

    def enter(self, address: str) -> Callable[[], None]:
        """Take a slot of ``address`` (429 when it has none left); returns the function that
        gives it back (idempotent)."""
        with self._lock:
            n = self._n.get(address, 0)
            if n >= self.limit:
                raise ThrottledError(
                    [Issue((), f"too many {self.what} from {address} at once (at most "
                            f"{self.limit}, setting {self.setting}); retry later")],
                    retry_after=str(RETRY_AFTER_S), where="request", type="too_many_requests")
            self._n[address] = n + 1
        done = False

        def leave() -> None:
            nonlocal done
            with self._lock:
                if done:
                    return
                done = True
                left = self._n[address] - 1
                if left:
                    self._n[address] = left
                else:
                    del self._n[address]

        return leave

    @contextmanager
    def slot(self, address: str) -> Iterator[None]:
        leave = self.enter(address)
        try:
            yield
        finally:
            leave()


class PerLoop(Generic[T]):
    """One object per running event loop, made by ``factory`` on first use there."""

    def __init__(self, factory: Callable[[], T]) -> None:
        self._factory = factory
        self._by_loop: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, T] = (
            weakref.WeakKeyDictionary())
        self._lock = threading.Lock()

    def get(self) -> T:
        loop = asyncio.get_running_loop()
        with self._lock:
            obj = self._by_loop.get(loop)
            if obj is None:
                obj = self._by_loop[loop] = self._factory()
            return obj


class Gate:
    """At most ``slots`` holders at once; a caller waits (asynchronously) at most
    ``wait_s``, then gets a 503 with ``Retry-After`` (``refuse_as=429``: a 429, for a wait
    that the flood of requests it belongs to caused)."""

    def __init__(self, slots: int, wait_s: float, what: str, *, refuse_as: int = 503) -> None:
        self.slots = slots
        self.wait_s = wait_s
        self.what = what
        self.refuse_as = refuse_as
        self._sem: PerLoop[asyncio.Semaphore] = PerLoop(lambda: asyncio.Semaphore(slots))

    @asynccontextmanager
    async def slot(self) -> AsyncIterator[None]:
        sem = self._sem.get()
        try:
            await asyncio.wait_for(sem.acquire(), self.wait_s)
        except TimeoutError:
            msg = (f"the service is busy ({self.what}: {self.slots} at once, none free within "
                   f"{self.wait_s:.0f} s); retry later")
            if self.refuse_as == 429:
                raise ThrottledError([Issue((), msg)], retry_after=str(RETRY_AFTER_S),
                                     where="request", type="too_many_requests") from None
            raise UnavailableError(msg, retry_after=str(RETRY_AFTER_S)) from None
        try:
            yield
        finally:
            sem.release()


class Admission:
    """The limits of one app (``app.state.admission``)."""

    def __init__(self, *, unauthenticated_per_address: int, sse_per_address: int) -> None:
        self.unauthenticated = AddressCounter(
            unauthenticated_per_address, "requests without checked credentials",
            "VALVERIG_MAX_UNAUTHENTICATED_PER_ADDRESS")
        self.streams = AddressCounter(sse_per_address, "open event streams",
                                      "VALVERIG_MAX_SSE_PER_ADDRESS")
        self.lookups = Gate(AUTH_CONNECTIONS // 2, LOOKUP_WAIT_S, "credential checks",
                            refuse_as=429)
        self.known_lookups = Gate(AUTH_CONNECTIONS - AUTH_CONNECTIONS // 2, LOOKUP_WAIT_S,
                                  "checks of known credentials")
        self.sign_ins = Gate(SIGN_IN_SLOTS, SIGN_IN_WAIT_S, "sign-ins")
        self.routes = Gate(ROUTE_SLOTS, ROUTE_WAIT_S, "requests using the database")
        self.refused = DigestMemory(REFUSED_MEMORY, REFUSED_TTL_S)
        self.known = DigestMemory(KNOWN_MEMORY, KNOWN_TTL_S)
        self._checking: PerLoop[dict[str, asyncio.Task[Any]]] = PerLoop(dict)

    def checking(self, digest: str) -> asyncio.Task[Any] | None:
        """The lookup of ``digest`` under way, if any (concurrent requests with one
        credential share one lookup)."""
        return self._checking.get().get(digest)

    async def check_once(self, digest: str, check: Callable[[], Awaitable[T]]) -> T:
        """``check()`` as the one lookup of ``digest`` that concurrent requests share; a
        caller that goes away does not cancel it for the others."""
        running = self._checking.get()
        task = running.get(digest)
        if task is None:
            task = running[digest] = asyncio.get_running_loop().create_task(check())
            task.add_done_callback(lambda _t: running.pop(digest, None))
        return await asyncio.shield(task)
