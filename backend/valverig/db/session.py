"""Engines and sessions: one engine per process and database URL.

SQLite gets WAL (readers never block the writer), foreign keys on (off by default in
SQLite) and a busy timeout, on every connection.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from ..extras import POSTGRES, MissingExtraError, is_missing

SQLITE_BUSY_TIMEOUT_MS = 10_000
# execution option naming how a SQLite transaction begins: "DEFERRED" or "IMMEDIATE"
BEGIN_OPTION = "valverig_sqlite_begin"


def make_engine(url: str, *, connections: int | None = None,
                busy_timeout_ms: int = SQLITE_BUSY_TIMEOUT_MS, **kwargs: Any) -> Engine:
    """The engine for ``url``. ``connections``: how many connections the pool keeps open
    (a server answering requests on a thread pool wants about as many as it has threads:
    a pool smaller than the concurrency opens and closes its overflow connection on every
    request, and a request then waits for a connection it had to make).
    ``busy_timeout_ms``: how long a statement waits for a lock (SQLite's busy timeout;
    PostgreSQL's lock_timeout when shorter than the default)."""
    u = make_url(url)
    if connections is not None:
        kwargs.setdefault("pool_size", connections)
        kwargs.setdefault("max_overflow", connections)
    if u.get_backend_name() == "sqlite":
        db = u.database
        if not db or db == ":memory:" or "mode=memory" in db:
            # an in-memory database lives in one connection: its pool is not a QueuePool
            kwargs.pop("pool_size", None)
            kwargs.pop("max_overflow", None)
        if db and db != ":memory:" and not db.startswith("file:"):
            # the default URL points into ./var, which a fresh clone does not have
            Path(db).parent.mkdir(parents=True, exist_ok=True)
        connect_args = dict(kwargs.pop("connect_args", {}))
        connect_args.setdefault("check_same_thread", False)
        connect_args.setdefault("timeout", busy_timeout_ms / 1000)
        engine = create_engine(u, connect_args=connect_args, **kwargs)

        def on_connect(dbapi_conn: Any, record: Any) -> None:
            _sqlite_on_connect(dbapi_conn, record, busy_timeout_ms)

        event.listen(engine, "connect", on_connect)
        event.listen(engine, "begin", _sqlite_on_begin)
        return engine
    kwargs.setdefault("pool_pre_ping", True)
    try:
        engine = create_engine(u, **kwargs)  # imports the driver (psycopg)
    except ModuleNotFoundError as err:
        if not is_missing(err, POSTGRES):
            raise
        raise MissingExtraError(POSTGRES) from None
    if busy_timeout_ms < SQLITE_BUSY_TIMEOUT_MS and u.get_backend_name() == "postgresql":
        # a session setting, not a connect option: the URL's own options (a search_path)
        # stay as they are
        def on_connect(dbapi_conn: Any, _record: Any) -> None:
            cur = dbapi_conn.cursor()
            try:
                cur.execute(f"SET lock_timeout = {int(busy_timeout_ms)}")
            finally:
                cur.close()
            dbapi_conn.commit()

        event.listen(engine, "connect", on_connect)
    return engine


def _sqlite_on_connect(dbapi_conn: Any, _record: Any,
                       busy_timeout_ms: int = SQLITE_BUSY_TIMEOUT_MS) -> None:
    # pysqlite's own implicit BEGIN breaks SAVEPOINTs and delays the transaction start; we
    # take over (SQLAlchemy's documented recipe) and emit BEGIN ourselves in _sqlite_on_begin
    dbapi_conn.isolation_level = None
    cur = dbapi_conn.cursor()
    try:
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
    finally:
        cur.close()


def _sqlite_on_begin(conn: Connection) -> None:
    # a writing unit of work takes the write lock up front: a deferred transaction that reads
    # and then writes fails at once (SQLITE_BUSY) when another writer got there first, instead
    # of waiting for the busy timeout
    mode = conn.get_execution_options().get(BEGIN_OPTION, "DEFERRED")
    conn.exec_driver_sql(f"BEGIN {mode}")


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    # expire_on_commit=False: a route serialises its objects after the commit
    return sessionmaker(bind=engine, expire_on_commit=False, autoflush=True)


def begin_write(session: Session) -> None:
    """Mark the session's transaction as one that writes (before its first statement)."""
    session.connection(execution_options={BEGIN_OPTION: "IMMEDIATE"})


@contextmanager
def transaction(factory: sessionmaker[Session], *, write: bool = True) -> Iterator[Session]:
    """One unit of work: commit on success, roll back on any error."""
    session = factory()
    try:
        if write:
            begin_write(session)
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()
