"""The vocabulary of failure that every layer shares, at the bottom of the package: an
:class:`Issue` says where and why, a :class:`ValverigError` carries a list of them.

    ValverigError
     ├── physics.errors.PhysicsError (ValueError)   a model input is invalid (profile, sequence,
     │                                              reach)
     └── db.errors.ServiceError                     a request cannot be served (404, 409, 422, ...)

The CLI prints the issues one per line; the API answers them as 4xx details
(:func:`valverig.db.errors.invalid` maps a physics error onto the request's fields).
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


class ValverigError(Exception):
    """An error that names its issues; a bare string is one issue without a place."""

    def __init__(self, issues: list[Issue] | str):
        if isinstance(issues, str):
            issues = [Issue((), issues)]
        self.issues = issues
        super().__init__("; ".join(str(i) for i in issues))
