"""Who a request acts for."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .roles import Role

Via = Literal["token", "session", "cli", "system"]


@dataclass(frozen=True)
class Principal:
    """An authenticated user as one request sees them.

    ``role`` is the effective role: the lower of the user's role and the credential's (a
    token created as viewer stays a viewer; a demoted user's tokens are demoted with them).
    """

    user_id: int | None
    name: str
    role: Role
    user_role: Role
    via: Via
    token_id: int | None = None
    session_id: int | None = None


# the service itself: first-start writes (the first admin, the demo data) are recorded as it
SYSTEM = Principal(user_id=None, name="system", role="admin", user_role="admin", via="system")
