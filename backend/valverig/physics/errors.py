"""Exceptions of the physics package.

    PhysicsError (ValueError)
     ├── ProfileError          a torque profile or its CSV is invalid (carries every issue)
     ├── SequenceError         a test sequence is invalid
     └── ReachError            the rig cannot produce a profile's torque within its pressure limit

Every error carries ``issues``: a list of :class:`Issue` naming where (a field path or a CSV
line and column) and why, so the CLI prints one clear line and the API returns 4xx details.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Issue:
    """One problem in an input: ``loc`` is a field path (``("opening", "torque_nm", 3)``);
    ``line``/``column`` are set for CSV input (1-based line, column name)."""

    loc: tuple[str | int, ...]
    reason: str
    line: int | None = None
    column: str | None = None

    def __str__(self) -> str:
        if self.line is not None:
            where = f"line {self.line}" + (f", column {self.column}" if self.column else "")
        else:
            where = ".".join(str(p) for p in self.loc) or "input"
        return f"{where}: {self.reason}"


class PhysicsError(ValueError):
    def __init__(self, issues: list[Issue] | str):
        if isinstance(issues, str):
            issues = [Issue((), issues)]
        self.issues = issues
        super().__init__("; ".join(str(i) for i in issues))


class ProfileError(PhysicsError):
    pass


class SequenceError(PhysicsError):
    pass


class ReachError(PhysicsError):
    pass
