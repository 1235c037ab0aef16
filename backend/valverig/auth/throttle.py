"""Login throttling: after :data:`FREE_ATTEMPTS` failed attempts for one user name, or from
one client address, within :data:`WINDOW`, each further attempt must wait
``2 ** (failures - FREE_ATTEMPTS)`` seconds after the latest failure (capped at
:data:`MAX_DELAY_S`); earlier, it is refused with 429 and ``Retry-After``. A success resets
the user name's count (not the address's: a valid account must not wash an address clean).

An address's failures count against it once they name more than one user (password
spraying). Failures for one user name alone throttle that name, from every address, and
not everybody else behind the address: a lab's technicians share one NAT address, and
one of them mistyping a password must not lock the others out.

The clock is a parameter: the service passes the app's injectable clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from datetime import datetime, timedelta

FREE_ATTEMPTS = 5
WINDOW = timedelta(minutes=15)
MAX_DELAY_S = 30.0


def delay_s(failures: int) -> float:
    """The wait after the latest of ``failures`` failed attempts."""
    if failures < FREE_ATTEMPTS:
        return 0.0
    return min(MAX_DELAY_S, 2.0 ** (failures - FREE_ATTEMPTS))


def retry_after_s(failures: Sequence[datetime], now: datetime) -> float:
    """Seconds until the next attempt is allowed (0: now), given the failures in the window."""
    if len(failures) < FREE_ATTEMPTS:
        return 0.0
    latest = max(failures)
    wait = delay_s(len(failures)) - (now - latest).total_seconds()
    return max(0.0, wait)


def address_failures(failures: Sequence[tuple[datetime, str]]) -> list[datetime]:
    """The failures ``(at, user name)`` from one address that count against the address:
    all of them once they name more than one user, else none."""
    if len({name for _, name in failures}) < 2:
        return []
    return [at for at, _ in failures]


def retry_after_header(seconds: float) -> str:
    return str(max(1, math.ceil(seconds)))
