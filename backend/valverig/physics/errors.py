"""Exceptions of the physics package (the base and :class:`Issue`: :mod:`valverig.errors`).

    PhysicsError (ValverigError, ValueError)
     ├── ProfileError          a torque profile or its CSV is invalid (carries every issue)
     ├── SequenceError         a test sequence is invalid
     └── ReachError            the rig cannot produce a profile's torque within its pressure limit

Every error carries ``issues``: a list of :class:`Issue` naming where (a field path or a CSV
line and column) and why, so the CLI prints one clear line and the API returns 4xx details.
"""

from __future__ import annotations

from ..errors import Issue, ValverigError

__all__ = ["Issue", "PhysicsError", "ProfileError", "ReachError", "SequenceError"]


class PhysicsError(ValverigError, ValueError):
    """An input the model cannot take; its issues name the field and the reason."""


class ProfileError(PhysicsError):
    pass


class SequenceError(PhysicsError):
    pass


class ReachError(PhysicsError):
    pass
