"""The three roles, each including the one below: viewer < technician < admin.

viewer: read everything, reports, exports. technician: viewer + write profiles, devices,
jobs, campaigns; start and cancel runs. admin: technician + users, other users' tokens,
rigs, audit.
"""

from __future__ import annotations

from typing import Literal, get_args

Role = Literal["viewer", "technician", "admin"]
ROLES: tuple[Role, ...] = get_args(Role)
RANK: dict[str, int] = {r: i for i, r in enumerate(ROLES)}


def at_least(role: str, needed: str) -> bool:
    """Whether ``role`` includes ``needed``."""
    return RANK[role] >= RANK[needed]


def lower(a: str, b: str) -> Role:
    """The lesser of two roles (a token never acts above its user's current role)."""
    return ROLES[min(RANK[a], RANK[b])]
