"""Engines: the service's pool keeps a connection per busy thread (no reconnect per request
under a burst), SQLite connections get WAL and foreign keys, in-memory databases work."""

from __future__ import annotations

import threading
from pathlib import Path

from sqlalchemy import event, text

from valverig.db.session import make_engine


def _burst(engine, threads: int, rounds: int) -> None:
    barrier = threading.Barrier(threads)

    def work() -> None:
        for _ in range(rounds):
            barrier.wait()  # all threads hold a connection at the same time
            with engine.connect() as c:
                c.execute(text("select 1"))
                barrier.wait()

    ts = [threading.Thread(target=work) for _ in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(timeout=30)


def _connects(url: str, **kw) -> int:
    engine = make_engine(url, **kw)
    n = [0]
    event.listen(engine, "connect", lambda *_: n.__setitem__(0, n[0] + 1))
    try:
        _burst(engine, threads=15, rounds=5)
    finally:
        engine.dispose()
    return n[0]


def test_a_pool_sized_for_the_threads_reconnects_nothing(tmp_path: Path):
    url = f"sqlite:///{tmp_path}/pool.db"
    # the default pool keeps 5 of the 15 connections: the rest reconnect on every round
    assert _connects(url) > 15
    assert _connects(url, connections=20) == 15


def test_sqlite_connections_are_wal_with_foreign_keys(tmp_path: Path):
    engine = make_engine(f"sqlite:///{tmp_path}/sub/dir/x.db", connections=4)
    with engine.connect() as c:
        assert c.exec_driver_sql("pragma journal_mode").scalar() == "wal"
        assert c.exec_driver_sql("pragma foreign_keys").scalar() == 1
    engine.dispose()


def test_an_in_memory_database_takes_the_pool_option():
    engine = make_engine("sqlite://", connections=20)
    with engine.connect() as c:
        assert c.execute(text("select 2")).scalar() == 2
    engine.dispose()
