"""`valverig db backup FILE`: a real run (the demo job, executed by the simulated worker in
lockstep) is backed up, the backup restored into a new database (SQLite: the file itself;
PostgreSQL: a fresh database of its own on the test server, through pg_restore and psql), and
the run, its full trace and its CAN log read back identical. Plus: a SQLite backup taken
while a worker writes a run is consistent, and failures exit non-zero with a clear message."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import text
from sqlalchemy.engine import make_url

from valverig.db import artifacts, traces
from valverig.db.backup import BackupError, backup, pg_command_env, pg_schema_of
from valverig.db.models import Run
from valverig.db.session import make_engine, make_sessionmaker
from valverig.worker.process import Worker, WorkerOptions

CAN_LOG = "can.blf"


def _cli(*args: str, url: str, env: dict[str, str] | None = None
         ) -> subprocess.CompletedProcess[str]:
    full = {**os.environ, "VALVERIG_DATABASE_URL": url, **(env or {})}
    return subprocess.run([sys.executable, "-m", "valverig.cli", *args], env=full,
                          capture_output=True, text=True, timeout=120)


def _run_job(client, db, sequence: list[dict] | None = None) -> int:
    job = 1
    if sequence is not None:
        base = client.get("/api/v1/jobs/1").json()
        body = {k: base[k] for k in ("profile_id", "device_id", "strategy", "criteria")}
        body.update(name="backup test", sequence=sequence)
        r = client.post("/api/v1/jobs", json=body)
        assert r.status_code == 201, r.text
        job = r.json()["id"]
    r = client.post(f"/api/v1/jobs/{job}/runs", json={})
    assert r.status_code == 202, r.text
    return int(r.json()["id"])


def _work(db, *, max_runs: int = 1) -> Worker:
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep",
                             max_runs=max_runs))
    w.open()
    return w


def _archive_of(url: str, run_id: int) -> tuple[dict, dict[str, np.ndarray], str, int]:
    """(run columns, full trace, sha256 of the CAN log, trace bytes) as stored at ``url``."""
    engine = make_engine(url)
    try:
        with make_sessionmaker(engine)() as s:
            run = s.get(Run, run_id)
            assert run is not None, f"run {run_id} is not in {url}"
            cols = {k: getattr(run, k) for k in ("status", "verdict", "metrics",
                                                   "snapshot", "abort_reason")}
            trace = traces.read_trace(s, run_id=run_id)
            art = artifacts.get(s, run_id=run_id, kind=CAN_LOG)
            assert art.sha256 == hashlib.sha256(art.data).hexdigest()
            nbytes = s.scalar(text("SELECT sum(length(data)) FROM run_trace_chunks "
                                   "WHERE run_id = :r"), {"r": run_id})
            return cols, trace, art.sha256, int(nbytes or 0)
    finally:
        engine.dispose()


def _assert_same(a: tuple, b: tuple) -> None:
    (cols_a, tr_a, blf_a, _), (cols_b, tr_b, blf_b, _) = a, b
    assert cols_a == cols_b
    assert set(tr_a) == set(tr_b)
    for name in tr_a:
        np.testing.assert_array_equal(tr_a[name], tr_b[name], err_msg=name)
    assert blf_a == blf_b


@pytest.fixture()
def fresh_pg_database(db) -> Iterator[str]:
    """A new, empty database on the PostgreSQL test server (dropped after): restores go
    there, never into the shared ``test`` database. Yields its SQLAlchemy URL."""
    server = make_url(db.url).difference_update_query(["options"])
    name = f"vr_restore_{uuid.uuid4().hex[:10]}"
    admin = make_engine(server.render_as_string(hide_password=False),
                        isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield server.set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def _pg_tool(tool: str, url: str, *args: str) -> None:
    u = make_url(url)
    conn_args, env = pg_command_env(u)
    proc = subprocess.run([tool, *conn_args, *args], env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_a_backup_restores_the_run_its_trace_and_its_can_log(client, db, tmp_path, request):
    run_id = _run_job(client, db)
    _work(db).serve_forever()
    original = _archive_of(db.url, run_id)
    assert original[0]["status"] == "finished", original[0]["abort_reason"]
    assert len(original[1]["time_s"]) > 10_000

    if db.kind == "sqlite":
        out = tmp_path / "archive.db"
        r = _cli("db", "backup", str(out), url=db.url)
        assert r.returncode == 0, r.stderr
        assert "backup written to" in r.stdout and "1 runs" in r.stdout
        assert "100 %" in r.stderr  # progress
        _assert_same(original, _archive_of(f"sqlite:///{out}", run_id))
        assert not Path(f"{out}-wal").exists()  # one self-contained file
        return

    schema = pg_schema_of(make_url(db.url))
    assert schema and schema.startswith("vr_test_")
    target = request.getfixturevalue("fresh_pg_database")
    dump = tmp_path / "archive.dump"
    r = _cli("db", "backup", str(dump), url=db.url)
    assert r.returncode == 0, r.stderr
    assert "custom" in r.stdout and "pg_restore" in r.stderr
    _pg_tool("pg_restore", target, "--no-owner", "--exit-on-error", "--dbname",
             make_url(target).database or "", str(dump))
    bound = make_url(target).update_query_dict({"options": f"-csearch_path={schema}"})
    restored = bound.render_as_string(hide_password=False)
    _assert_same(original, _archive_of(restored, run_id))
    # the plain format, for psql
    sql = tmp_path / "archive.sql"
    r = _cli("db", "backup", str(sql), url=db.url)
    assert r.returncode == 0 and "plain" in r.stdout, r.stderr
    assert "CREATE TABLE" in sql.read_text()[:200_000]


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_a_sqlite_backup_taken_while_a_run_is_written_is_consistent(client, db, tmp_path):
    # lockstep, not real time: a real-time worker in this process would put the test process
    # (and every process it starts later) under SCHED_FIFO
    run_id = _run_job(client, db, [{"type": "hold", "duration_s": 30.0}])
    w = _work(db)
    t = threading.Thread(target=w.serve_forever, daemon=True)
    t.start()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with db.sessionmaker() as s:
                if traces.last_seq(s, run_id=run_id) >= 5:
                    break
            time.sleep(0.05)
        out = tmp_path / "live.db"
        result = backup(db.url, out)  # while the worker writes chunks
    finally:
        t.join(timeout=60)
    assert result.counts is not None and result.counts.runs >= 1
    engine = make_engine(f"sqlite:///{out}")
    try:
        with make_sessionmaker(engine)() as s:
            snap = s.get(Run, run_id)
            assert snap is not None and snap.status == "running"
            tr = traces.read_trace(s, run_id=run_id)
    finally:
        engine.dispose()
    assert len(tr["time_s"]) >= 5 * 50 and np.all(np.diff(tr["time_s"]) > 0)
    with db.sessionmaker() as s:  # and the live run went on to its end
        assert s.get(Run, run_id).status == "finished"


@pytest.fixture()
def cli(monkeypatch):
    """``valverig ARGS`` in-process (typer's runner) against a given database URL."""
    from typer.testing import CliRunner

    from valverig.cli import app
    from valverig.config import get_settings

    def run(*args: str, url: str, path: str | None = None):
        monkeypatch.setenv("VALVERIG_DATABASE_URL", url)
        if path is not None:
            monkeypatch.setenv("PATH", path)
        get_settings.cache_clear()
        try:
            return CliRunner().invoke(app, list(args))
        finally:
            get_settings.cache_clear()

    yield run
    get_settings.cache_clear()


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_backup_failures_are_clear_and_exit_non_zero(db, tmp_path, cli):
    out = tmp_path / "b.db"
    out.write_text("keep me")
    r = cli("db", "backup", str(out), url=db.url)
    assert r.exit_code == 1 and "exists" in r.stderr and "--force" in r.stderr
    assert out.read_text() == "keep me"
    r = cli("db", "backup", str(out), "--force", url=db.url)
    assert r.exit_code == 0, r.stderr
    assert out.read_bytes().startswith(b"SQLite format 3")
    r = cli("db", "backup", str(tmp_path / "missing" / "b.db"), url=db.url)
    assert r.exit_code == 1 and "does not exist" in r.stderr
    r = cli("db", "backup", str(tmp_path / "c.db"), url=f"sqlite:///{tmp_path / 'none.db'}")
    assert r.exit_code == 1 and "does not exist" in r.stderr
    r = cli("db", "backup", str(tmp_path / "d.db"), "--format", "tar", url=db.url)
    assert r.exit_code == 2 and "custom or plain" in r.stderr
    with pytest.raises(BackupError, match="itself"):
        backup(db.url, Path(make_url(db.url).database or ""))


@pytest.mark.parametrize("db_kind", ["postgresql"], indirect=True)
def test_a_missing_or_failing_pg_dump_is_a_clear_error(db, tmp_path, cli):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    r = cli("db", "backup", str(tmp_path / "x.dump"), url=db.url, path=str(bin_dir))
    assert r.exit_code == 1 and "pg_dump is not installed" in r.stderr
    fake = bin_dir / "pg_dump"  # a pg_dump that fails as an old one does on a newer server
    fake.write_text("#!/bin/sh\necho 'pg_dump: error: aborting because of server version "
                    "mismatch' >&2\nexit 1\n")
    fake.chmod(0o755)
    r = cli("db", "backup", str(tmp_path / "y.dump"), url=db.url, path=str(bin_dir))
    assert r.exit_code == 1, r.stderr
    assert "pg_dump failed (exit code 1)" in r.stderr and "version mismatch" in r.stderr
    assert not (tmp_path / "y.dump").exists() and not list(tmp_path.glob(".y.dump.*"))
    wrong = make_url(db.url).set(database="no_such_database_here")
    r = cli("db", "backup", str(tmp_path / "z.dump"),
            url=wrong.render_as_string(hide_password=False))
    assert r.exit_code == 1 and "cannot read the database" in r.stderr
    assert "no_such_database_here" in r.stderr
