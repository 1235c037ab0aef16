"""Alembic environment: one for SQLite and PostgreSQL (batch mode on SQLite).

On SQLite, foreign keys are off while the migrations run and checked before they commit
(``PRAGMA foreign_key_check``; SQLite's documented procedure for altering a table): batch
mode copies a table, and dropping the original of a table other rows refer to (devices, jobs)
would otherwise fail. The pragma cannot change inside a transaction, so it is set on the
driver's connection before the first statement, and set back after.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection

from valverig.db.models import Base
from valverig.db.session import make_engine

target_metadata = Base.metadata


def _run(connection: Connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        # SQLite alters tables by copying them; batch mode does that for every ALTER
        render_as_batch=connection.dialect.name == "sqlite",
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()
        if connection.dialect.name == "sqlite":
            broken = connection.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
            if broken:
                raise RuntimeError(f"the migration broke foreign keys: {broken[:10]}")


def _sqlite_foreign_keys(connection: Connection, on: bool) -> None:
    if connection.dialect.name == "sqlite":
        raw = connection.connection.driver_connection
        assert raw is not None
        raw.execute(f"PRAGMA foreign_keys={'ON' if on else 'OFF'}")


def run_migrations_online() -> None:
    cfg = context.config
    engine = cfg.attributes.get("engine")
    if engine is None:
        url = cfg.get_main_option("sqlalchemy.url")
        if not url:
            from valverig.config import get_settings

            url = get_settings().database_url
        engine = make_engine(url)
    with engine.connect() as connection:
        _sqlite_foreign_keys(connection, False)
        try:
            _run(connection)
            connection.commit()
        finally:
            if connection.in_transaction():
                connection.rollback()
            _sqlite_foreign_keys(connection, True)


if context.is_offline_mode():
    raise SystemExit("offline (SQL script) migrations are not supported; run `valverig db upgrade`")
run_migrations_online()
