"""Online backups of the whole archive: runs, their traces (``run_trace_chunks``) and their
artifacts (``run_artifacts``: the CAN log, reports) are rows, so they are in the backup.

- SQLite: the sqlite3 online backup API, page by page into a temporary file beside the
  target, checked (``PRAGMA integrity_check``) and renamed into place; it works while the
  service and workers write (WAL), and the copy is one consistent snapshot.
- PostgreSQL: ``pg_dump`` (custom format for ``pg_restore``, or plain SQL for ``psql``), one
  consistent snapshot taken by pg_dump itself. A URL bound to one schema
  (``?options=-csearch_path=NAME``) dumps that schema only. The password travels in
  ``PGPASSWORD``, never on a command line.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import SQLAlchemyError

Format = Literal["custom", "plain"]
Progress = Callable[[str], None]
SQLITE_PAGES_PER_STEP = 4096


class BackupError(RuntimeError):
    """The backup could not be made; the message says why and what to do."""


@dataclass(frozen=True)
class ArchiveCounts:
    runs: int
    trace_chunks: int
    trace_bytes: int
    artifacts: int
    artifact_bytes: int


@dataclass(frozen=True)
class BackupResult:
    path: Path
    backend: str
    format: str
    size_bytes: int
    counts: ArchiveCounts | None


COUNT_QUERIES = (
    "SELECT count(*), 0 FROM runs",
    "SELECT count(*), coalesce(sum(length(data)), 0) FROM run_trace_chunks",
    "SELECT count(*), coalesce(sum(size_bytes), 0) FROM run_artifacts",
)


def _counts(rows: list[tuple[int, int]]) -> ArchiveCounts:
    (runs, _), (chunks, tbytes), (arts, abytes) = rows
    return ArchiveCounts(int(runs), int(chunks), int(tbytes), int(arts), int(abytes))


def archive_counts(url: str) -> ArchiveCounts | None:
    """How much archive the database holds (None before its schema has runs)."""
    from sqlalchemy import inspect, text

    from .session import make_engine

    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            if not inspect(conn).has_table("runs"):
                return None
            return _counts([tuple(conn.execute(text(q)).one()) for q in COUNT_QUERIES])
    finally:
        engine.dispose()


def backup(url: str, dest: Path, *, fmt: Format | None = None,
           progress: Progress | None = None) -> BackupResult:
    """Write a backup of the database at ``url`` to ``dest`` (replaced atomically on
    success, untouched on failure). ``fmt``: PostgreSQL only; default plain for ``*.sql``,
    else custom."""
    say = progress or (lambda _msg: None)
    u = make_url(url)
    dest = Path(dest).resolve()
    if not dest.parent.is_dir():
        raise BackupError(f"the directory {dest.parent} does not exist")
    if u.get_backend_name() == "sqlite":
        if fmt not in (None, "custom"):
            raise BackupError("--format applies to PostgreSQL; a SQLite backup is a SQLite "
                              "database file")
        counts = _sqlite_backup(u, dest, say)
        fmt_used = "sqlite"
    elif u.get_backend_name() == "postgresql":
        fmt_used = fmt or ("plain" if dest.suffix.lower() == ".sql" else "custom")
        # what the archive held when the dump began (pg_dump takes its own snapshot)
        try:
            counts = archive_counts(url)
        except SQLAlchemyError as err:
            reason = str(getattr(err, "orig", None) or err).strip().splitlines()[0]
            raise BackupError(f"cannot read the database "
                              f"{u.render_as_string(hide_password=True)}: {reason}") from err
        _pg_backup(u, dest, fmt_used, say)
    else:
        raise BackupError(f"no backup for the database backend {u.get_backend_name()!r}")
    return BackupResult(dest, u.get_backend_name(), fmt_used, dest.stat().st_size, counts)


def _tmp_beside(dest: Path) -> Path:
    return dest.with_name(f".{dest.name}.{os.getpid()}.partial")


def _sqlite_backup(u: URL, dest: Path, say: Progress) -> ArchiveCounts | None:
    db = u.database
    if not db or db == ":memory:" or db.startswith("file:"):
        raise BackupError(f"cannot back up the SQLite database {db!r}: not a file")
    src_path = Path(db).resolve()
    if not src_path.is_file():
        raise BackupError(f"the SQLite database {src_path} does not exist")
    if src_path == dest:
        raise BackupError("the backup file is the database itself")
    tmp = _tmp_beside(dest)
    tmp.unlink(missing_ok=True)
    shown = [-1]

    def step(_status: int, remaining: int, total: int) -> None:
        pct = int(100 * (total - remaining) / total) if total else 100
        if pct // 10 > shown[0]:
            shown[0] = pct // 10
            say(f"  {pct:3d} % of {total} pages")

    say(f"backing up SQLite {src_path} (online backup API) ...")
    try:
        # an ordinary connection (a read-only one cannot always open a WAL database); the
        # backup API only reads from it
        src = sqlite3.connect(src_path, timeout=30)
        try:
            dst = sqlite3.connect(tmp)
            try:
                src.backup(dst, pages=SQLITE_PAGES_PER_STEP, progress=step)
                # a self-contained file: no -wal beside it
                dst.execute("PRAGMA journal_mode=DELETE")
                check = dst.execute("PRAGMA integrity_check").fetchone()
                has_runs = dst.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' "
                                       "AND name = 'runs'").fetchone()
                counts = _counts([tuple(dst.execute(q).fetchone()) for q in COUNT_QUERIES]
                                 ) if has_runs else None
            finally:
                dst.close()
        finally:
            src.close()
        if not check or check[0] != "ok":
            raise BackupError(f"the copy failed its integrity check: {check}")
        os.replace(tmp, dest)
        return counts
    except sqlite3.Error as err:
        raise BackupError(f"SQLite backup failed: {err}") from err
    finally:
        tmp.unlink(missing_ok=True)


def pg_schema_of(u: URL) -> str | None:
    """The schema a URL is bound to by ``options=-csearch_path=NAME`` (None: not bound)."""
    options = u.query.get("options")
    if isinstance(options, tuple):
        options = " ".join(options)
    for part in (options or "").split():
        if part.startswith("-csearch_path="):
            first = part.split("=", 1)[1].split(",")[0].strip().strip('"')
            return first or None
    return None


def pg_command_env(u: URL) -> tuple[list[str], dict[str, str]]:
    """Connection arguments for the PostgreSQL client programs and their environment
    (password in ``PGPASSWORD``; other query parameters, e.g. sslmode, as PG* variables)."""
    args: list[str] = []
    if u.host:
        args += ["--host", u.host]
    if u.port:
        args += ["--port", str(u.port)]
    if u.username:
        args += ["--username", u.username]
    args += ["--no-password"]
    env = dict(os.environ)
    if u.password:
        env["PGPASSWORD"] = str(u.password)
    for key, var in (("sslmode", "PGSSLMODE"), ("sslrootcert", "PGSSLROOTCERT"),
                     ("sslcert", "PGSSLCERT"), ("sslkey", "PGSSLKEY")):
        value = u.query.get(key)
        if isinstance(value, str):
            env[var] = value
    return args, env


def _pg_backup(u: URL, dest: Path, fmt: str, say: Progress) -> None:
    if fmt not in ("custom", "plain"):
        raise BackupError(f"--format must be custom or plain, not {fmt!r}")
    pg_dump = shutil.which("pg_dump")
    if pg_dump is None:
        raise BackupError("pg_dump is not installed (or not on PATH): install the PostgreSQL "
                          "client programs of the server's major version or newer, e.g. "
                          "`apt-get install postgresql-client`")
    conn_args, env = pg_command_env(u)
    schema = pg_schema_of(u)
    tmp = _tmp_beside(dest)
    cmd = [pg_dump, *conn_args, "--dbname", u.database or "postgres",
           f"--format={fmt}", "--no-owner", "--no-privileges", "--file", str(tmp)]
    if schema:
        cmd += ["--schema", schema]
    where = f"{u.host or 'localhost'}:{u.port or 5432}/{u.database}" + (
        f" (schema {schema})" if schema else "")
    say(f"dumping PostgreSQL {where} with pg_dump ({fmt} format) ...")
    try:
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise BackupError(f"pg_dump failed (exit code {proc.returncode}): "
                              f"{proc.stderr.strip() or proc.stdout.strip()}")
        if fmt == "custom" and (pg_restore := shutil.which("pg_restore")):
            listed = subprocess.run([pg_restore, "--list", str(tmp)], capture_output=True,
                                    text=True, check=False)
            if listed.returncode != 0:
                raise BackupError(f"the dump is not readable by pg_restore: "
                                  f"{listed.stderr.strip()}")
        os.replace(tmp, dest)
    finally:
        tmp.unlink(missing_ok=True)
