"""Login throttling: which failed sign-ins make the next attempt wait, and for how long.

Three counts, each over the failures of the last :data:`WINDOW`:

``user_address``
    failures for one user name from one client address, since that name's latest success
    from that address. After :data:`FREE_ATTEMPTS` of them, each further attempt for that
    name *from that address* waits ``2 ** (failures - FREE_ATTEMPTS)`` seconds after the
    latest failure, capped at :data:`MAX_DELAY_S`.
``address``
    every failure from one address, once they name more than one user (password spraying):
    then every attempt from that address, for any name, waits as above. A success does not
    wash an address clean.
``user``
    failures for one user name from every address, since that name's latest success
    anywhere: the same doubling, capped at :data:`USER_MAX_DELAY_S` (seconds, not minutes),
    and applied only to an address that has itself failed within the window.

Earlier than allowed, an attempt is refused with 429 and ``Retry-After`` (the longest wait
of the counts that apply), before its password is looked at; a refused attempt is not a
failure and extends no wait.

Why per (user, address) and not per user: with a limit per name alone, anybody could lock
an account's owner out, from everywhere, by sending one wrong password each time
``Retry-After`` expires. Failures from one address therefore never refuse a correct password
from an address that has not failed. The ``user`` count is what remains of a per-name limit:
it slows a guesser who spreads over many addresses (one free guess per fresh address, then,
once the name has five failures, one guess per few seconds for the name as a whole), while
the owner, even from an address that mistyped during such an attack, waits seconds at most.
Colleagues behind one NAT address are not held back by one another's typos: those count
against the address only once five of them name more than one user.

The clock is a parameter: the service passes the app's injectable clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime, timedelta

FREE_ATTEMPTS = 5
WINDOW = timedelta(minutes=15)
MAX_DELAY_S = 30.0
# the cap of the per-name wait shared by all addresses: short enough that the owner of a
# name under attack gets in within seconds, long enough to slow a guesser with many addresses
USER_MAX_DELAY_S = 4.0

USER_ADDRESS, ADDRESS, USER = "user_address", "address", "user"


def delay_s(failures: int, cap: float = MAX_DELAY_S) -> float:
    """The wait after the latest of ``failures`` failed attempts."""
    if failures < FREE_ATTEMPTS:
        return 0.0
    return min(cap, 2.0 ** (failures - FREE_ATTEMPTS))


@dataclass(frozen=True)
class Count:
    """Failed attempts of one count within the window: how many, and the latest."""

    failures: int = 0
    latest: datetime | None = None

    def retry_after_s(self, now: datetime, cap: float = MAX_DELAY_S) -> float:
        """Seconds until the next attempt is allowed (0: now)."""
        if self.latest is None or self.failures < FREE_ATTEMPTS:
            return 0.0
        return max(0.0, delay_s(self.failures, cap) - (now - self.latest).total_seconds())


@dataclass(frozen=True)
class Failures:
    """What the database knows about one attempt's user name and address (each count within
    the window, starting where the module docstring says)."""

    user_address: Count
    address: Count
    # how many user names the address's failures name (spraying: more than one)
    address_names: int
    user: Count


@dataclass(frozen=True)
class Decision:
    wait_s: float
    # the counts that make the attempt wait (for the audit trail); empty when it may proceed
    rules: tuple[str, ...]

    @property
    def throttled(self) -> bool:
        return self.wait_s > 0


def decide(f: Failures, now: datetime) -> Decision:
    """Whether an attempt may proceed now, else how long it must wait and why."""
    waits = {USER_ADDRESS: f.user_address.retry_after_s(now),
             ADDRESS: f.address.retry_after_s(now) if f.address_names > 1 else 0.0,
             # an address that has not failed is never held back by failures elsewhere
             USER: f.user.retry_after_s(now, USER_MAX_DELAY_S) if f.address.failures else 0.0}
    rules = tuple(rule for rule, wait in waits.items() if wait > 0)
    return Decision(max(waits.values()), rules)


def retry_after_header(seconds: float) -> str:
    return str(max(1, math.ceil(seconds)))
