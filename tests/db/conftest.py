"""Fixtures of the database tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from helpers.pg_schema import drop_postgres_schema, make_postgres_schema


@pytest.fixture()
def empty_url(db_kind: str, tmp_path) -> Iterator[str]:
    """A database of the kind under test with nothing in it, not migrated: a SQLite file in
    ``tmp_path``, or a PostgreSQL schema of its own (dropped after)."""
    if db_kind == "sqlite":
        yield f"sqlite:///{tmp_path / 'empty.db'}"
    else:
        url, schema = make_postgres_schema()
        yield url
        drop_postgres_schema(schema)
