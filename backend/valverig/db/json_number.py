"""``json_number(column, key)``: a number stored under ``key`` in a JSON column, as SQL, or
NULL when the key is missing or holds anything but a number (a string, null, an object).

It is the expression of the generated column ``runs.torque_rms_error_pct`` (migration 0009),
which lets the manager statistics (:mod:`valverig.db.stats`) read the RMS error from an index
instead of parsing every run's metrics. One construct, compiled for each database:

- PostgreSQL: ``CASE WHEN json_typeof(col -> 'key') = 'number' THEN (col ->> 'key')::float8
  END`` (every function in it is immutable, as a generated column requires);
- SQLite: ``CASE WHEN json_type(col, '$.key') IN ('integer', 'real') THEN
  json_extract(col, '$.key') END``.

A malformed value never fails the write that stores it: it becomes NULL.
"""

from __future__ import annotations

import re
from typing import Any

from sqlalchemy import Float
from sqlalchemy.ext.compiler import compiles
from sqlalchemy.sql.expression import ColumnElement

_NAME = re.compile(r"^[a-z_][a-z0-9_]*$")


class json_number(ColumnElement[float]):  # noqa: N801 - reads like the SQL function it is
    """The number at ``key`` of the JSON column ``column`` of the same table (names only:
    both are written into DDL, so both must be plain identifiers)."""

    inherit_cache = True
    type = Float()

    def __init__(self, column: str, key: str) -> None:
        for what, name in (("column", column), ("key", key)):
            if not _NAME.fullmatch(name):
                raise ValueError(f"{what} must be a plain lower-case identifier, not {name!r}")
        self.column = column
        self.key = key


@compiles(json_number, "postgresql")
def _postgresql(element: json_number, compiler: Any, **kw: Any) -> str:
    c, k = element.column, element.key
    return (f"CASE WHEN json_typeof({c} -> '{k}') = 'number' "
            f"THEN ({c} ->> '{k}')::double precision END")


@compiles(json_number)
def _sqlite(element: json_number, compiler: Any, **kw: Any) -> str:
    c, k = element.column, element.key
    return (f"CASE WHEN json_type({c}, '$.{k}') IN ('integer', 'real') "
            f"THEN json_extract({c}, '$.{k}') END")
