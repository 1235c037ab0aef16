"""Shared database fixtures: every DB and API test runs against SQLite (a temp file) and a
real PostgreSQL (its own schema per test session), the same suite parametrised by ``db``.

PostgreSQL: ``VALVERIG_TEST_POSTGRES_URL`` (default postgresql+psycopg://postgres@127.0.0.1:
5432/test). Unreachable: its tests are skipped with the reason, unless
``VALVERIG_REQUIRE_POSTGRES=1`` (CI), when they fail.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import pytest
from sqlalchemy import Engine, text
from sqlalchemy.orm import Session, sessionmaker

from helpers.auth import TEST_PASSWORD, make_client
from helpers.pg_schema import drop_postgres_schema, make_postgres_schema

TABLES = ("webhook_deliveries", "webhooks", "campaign_chunks", "campaigns", "run_artifacts",
          "run_trace_chunks", "lot_runs", "runs", "lots", "rig_calibrations", "jobs", "devices",
          "device_models", "profiles", "rigs")
# children first (SQLite deletes in this order); the audit log refuses DELETE by a trigger
ACCOUNT_TABLES = ("audit_log", "login_attempts", "browser_sessions", "api_tokens", "users")
SQLITE_AUDIT_NO_DELETE = ("CREATE TRIGGER audit_log_no_delete BEFORE DELETE ON audit_log "
                          "BEGIN SELECT RAISE(ABORT, 'audit_log is append-only'); END")


def pytest_configure(config: pytest.Config) -> None:
    # starlette's TestClient asks for a successor of httpx; httpx is what we test with
    config.addinivalue_line("filterwarnings", "ignore:Using `httpx` with `starlette.testclient`")
    _own_temp_dir()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # the browser tests share one xdist worker: one served app and one Chromium at a time,
    # so that their real-time runs are not starved by copies of themselves
    for item in items:
        if item.get_closest_marker("browser"):
            item.add_marker(pytest.mark.xdist_group("browser"))


def _own_temp_dir() -> None:
    """Under pytest-xdist each worker gets a temporary directory of its own (inherited by
    the processes it starts), so that what the product keeps in the system's temp directory
    (a worker's default spool, its CAN logs) is never shared between two workers' databases,
    whose run ids overlap."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if not worker:
        return
    base = Path(tempfile.gettempdir()) / f"valverig-tests-{os.getppid()}-{worker}"
    base.mkdir(parents=True, exist_ok=True)
    os.environ["TMPDIR"] = str(base)
    tempfile.tempdir = None  # re-read TMPDIR


@dataclass
class Database:
    kind: str
    url: str
    engine: Engine

    @property
    def sessionmaker(self) -> sessionmaker[Session]:
        from valverig.db.session import make_sessionmaker

        return make_sessionmaker(self.engine)

    def clear(self) -> None:
        """Empty every table (a test starts from a fresh, seeded database)."""
        with self.engine.begin() as conn:
            if self.kind == "postgresql":
                conn.execute(text("TRUNCATE " + ", ".join(ACCOUNT_TABLES + TABLES)
                                  + " RESTART IDENTITY CASCADE"))
            else:
                conn.execute(text("UPDATE rigs SET current_run_id = NULL"))
                conn.execute(text("UPDATE jobs SET golden_run_id = NULL"))
                conn.execute(text("DROP TRIGGER IF EXISTS audit_log_no_delete"))
                for t in ACCOUNT_TABLES + TABLES:
                    conn.execute(text(f"DELETE FROM {t}"))
                conn.execute(text(SQLITE_AUDIT_NO_DELETE))


@pytest.fixture()
def fresh_postgres() -> Iterator[tuple[str, str]]:
    """An empty schema of its own on the PostgreSQL test server, not migrated: (url bound to
    it, schema name); dropped after the test."""
    url, schema = make_postgres_schema()
    try:
        yield url, schema
    finally:
        drop_postgres_schema(schema)


@pytest.fixture(scope="session", params=["sqlite", "postgresql"])
def db_kind(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture(scope="session")
def database(db_kind: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Database]:
    """A migrated database of each kind, for the whole session."""
    from valverig.db import migrate
    from valverig.db.session import make_engine

    schema = None
    if db_kind == "sqlite":
        path = Path(tmp_path_factory.mktemp("sqlite")) / "valverig.db"
        url = f"sqlite:///{path}"
    else:
        url, schema = make_postgres_schema()
    engine = make_engine(url)
    migrate.upgrade(engine)
    try:
        yield Database(db_kind, url, engine)
    finally:
        engine.dispose()
        if schema is not None:
            drop_postgres_schema(schema)


@pytest.fixture()
def db(database: Database) -> Database:
    """The database, emptied and seeded with the demo data."""
    from valverig.db.session import transaction
    from valverig.demo import seed

    database.clear()
    with transaction(database.sessionmaker) as session:
        seed(session)
    return database


@pytest.fixture()
def session(db: Database) -> Iterator[Session]:
    s = db.sessionmaker()
    try:
        yield s
    finally:
        s.rollback()
        s.close()


@pytest.fixture(scope="session")
def app(database: Database):
    from valverig.api.app import create_app
    from valverig.config import Settings

    return create_app(Settings(database_url=database.url))


@lru_cache(maxsize=1)
def _test_password_hash() -> str:
    from valverig.auth.passwords import hash_password

    return hash_password(TEST_PASSWORD)


@pytest.fixture()
def api_tokens(db: Database) -> dict[str, str]:
    """One user per role (``test-viewer``, ``test-technician``, ``test-admin``, password
    :data:`TEST_PASSWORD`) and a bearer token of each, created directly in the database."""
    from datetime import timedelta

    from valverig.auth.roles import ROLES
    from valverig.db import accounts
    from valverig.db.models import User, utcnow
    from valverig.db.session import transaction

    now = utcnow()
    out: dict[str, str] = {}
    with transaction(db.sessionmaker) as s:
        for role in ROLES:
            user = User(name=f"test-{role}", role=role, password_hash=_test_password_hash(),
                        created_at=now, updated_at=now)
            s.add(user)
            s.flush()
            _, out[role] = accounts.create_token(s, user=user, name="fixture", role=role,
                                                 now=now, expires_at=now + timedelta(days=1))
    return out


@pytest.fixture()
def client(app, db: Database, api_tokens: dict[str, str]):
    """A client signed in as ``test-admin`` (bearer token)."""
    with make_client(app, api_tokens["admin"]) as c:
        yield c


@pytest.fixture()
def admin_client(client):
    return client


@pytest.fixture()
def technician_client(app, api_tokens: dict[str, str]):
    return make_client(app, api_tokens["technician"])


@pytest.fixture()
def viewer_client(app, api_tokens: dict[str, str]):
    return make_client(app, api_tokens["viewer"])


@pytest.fixture()
def anon_client(app, db: Database):
    """No credentials at all."""
    return make_client(app)
