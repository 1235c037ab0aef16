"""PostgreSQL schemas for tests: each test session gets its own on the shared server.

A plain module (not a conftest) so that test modules can import it by name: several
``conftest.py`` files share that module name.
"""

from __future__ import annotations

import os
import uuid

import pytest
from sqlalchemy import text
from sqlalchemy.engine import make_url

DEFAULT_PG_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


def _pg_server_url() -> str:
    return os.environ.get("VALVERIG_TEST_POSTGRES_URL", DEFAULT_PG_URL)


def _pg_unavailable(reason: str) -> None:
    if os.environ.get("VALVERIG_REQUIRE_POSTGRES") == "1":
        pytest.fail(f"PostgreSQL is required (VALVERIG_REQUIRE_POSTGRES=1): {reason}")
    pytest.skip(f"PostgreSQL not reachable: {reason}")


def make_postgres_schema() -> tuple[str, str]:
    """A fresh schema on the test server; (url bound to it, schema name)."""
    from valverig.db.session import make_engine

    server = _pg_server_url()
    try:
        admin = make_engine(server, connect_args={"connect_timeout": 3})
        with admin.begin() as conn:
            schema = f"vr_test_{uuid.uuid4().hex[:10]}"
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        admin.dispose()
    except Exception as err:  # any failure to connect means: no server for these tests
        _pg_unavailable(f"{type(err).__name__}: {err}".splitlines()[0])
    u = make_url(server)
    url = u.update_query_dict({"options": f"-csearch_path={schema}"})
    return url.render_as_string(hide_password=False), schema


def drop_postgres_schema(schema: str) -> None:
    from valverig.db.session import make_engine

    admin = make_engine(_pg_server_url())
    with admin.begin() as conn:
        conn.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
    admin.dispose()
