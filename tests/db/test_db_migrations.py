"""Migrations from empty on both databases; models and migrated schema agree."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import typer
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect, text

from valverig.config import Settings
from valverig.db import migrate
from valverig.db.models import Base
from valverig.db.session import make_engine


def test_upgrade_from_empty_matches_the_models(empty_url):
    engine = make_engine(empty_url)
    try:
        assert migrate.current_revision(engine) is None
        assert migrate.upgrade(engine) == migrate.head_revision()
        with engine.connect() as conn:
            ctx = MigrationContext.configure(conn, opts={"compare_type": True})
            assert compare_metadata(ctx, Base.metadata) == []
        tables = set(inspect(engine).get_table_names())
        assert {"alembic_version", "profiles", "devices", "jobs", "rigs", "runs",
                "run_trace_chunks", "users", "api_tokens", "browser_sessions", "login_attempts",
                "audit_log"} <= tables
        # idempotent
        assert migrate.upgrade(engine) == migrate.head_revision()
    finally:
        engine.dispose()


def test_downgrade_to_base_and_up_again(empty_url):
    from alembic import command

    engine = make_engine(empty_url)
    try:
        migrate.upgrade(engine)
        command.downgrade(migrate.alembic_config(engine), "base")
        assert set(inspect(engine).get_table_names()) <= {"alembic_version"}
        migrate.upgrade(engine)
        assert migrate.current_revision(engine) == migrate.head_revision()
    finally:
        engine.dispose()


def test_newer_schema_is_refused(empty_url, capsys):
    from valverig.commands.service import prepare_database

    engine = make_engine(empty_url)
    try:
        migrate.upgrade(engine)
        with engine.begin() as conn:
            conn.execute(text("UPDATE alembic_version SET version_num = '9999_from_the_future'"))
        with pytest.raises(migrate.SchemaTooNewError, match="newer"):
            migrate.upgrade(engine)
        with pytest.raises(typer.Exit) as exc:
            prepare_database(Settings(database_url=empty_url), seed=True)
        assert exc.value.exit_code == 1
        assert "9999_from_the_future" in capsys.readouterr().err
    finally:
        engine.dispose()


def test_sqlite_pragmas(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'p.db'}")
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    engine.dispose()


def test_default_url_creates_var_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    s = Settings(_env_file=None)
    assert s.database_url == "sqlite:///./var/valverig.db"
    engine = make_engine(s.database_url)
    with engine.connect():
        pass
    engine.dispose()
    assert (tmp_path / "var" / "valverig.db").is_file()


def test_cli_db_upgrade_works_from_any_cwd(tmp_path):
    env = {**os.environ, "VALVERIG_DATABASE_URL": f"sqlite:///{tmp_path / 'cli.db'}"}
    exe = Path(sys.executable).with_name("valverig")
    r = subprocess.run([str(exe), "db", "upgrade"], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert f"schema revision {migrate.head_revision()}" in r.stdout


def test_the_migrations_are_inside_the_package():
    import valverig

    package = Path(valverig.__file__).resolve().parent
    assert package / "migrations" == migrate.MIGRATIONS_DIR  # so a wheel carries them
    assert (migrate.MIGRATIONS_DIR / "script.py.mako").is_file()  # for `alembic revision`


def test_the_root_alembic_ini_finds_the_packaged_migrations(tmp_path):
    """Developers run ``alembic -c alembic.ini ...`` by hand; it must reach the same head."""
    root = Path(__file__).resolve().parents[2]
    url = f"sqlite:///{tmp_path / 'by_hand.db'}"
    env = {**os.environ, "VALVERIG_DATABASE_URL": url}
    r = subprocess.run([sys.executable, "-m", "alembic", "-c", str(root / "alembic.ini"),
                        "upgrade", "head"], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    engine = make_engine(url)
    try:
        assert migrate.current_revision(engine) == migrate.head_revision()
    finally:
        engine.dispose()


def test_serve_refuses_a_public_bind_without_secret_key(monkeypatch):
    from typer.testing import CliRunner

    from valverig.cli import app
    from valverig.config import get_settings

    monkeypatch.delenv("VALVERIG_SECRET_KEY", raising=False)
    get_settings.cache_clear()
    try:
        r = CliRunner().invoke(app, ["serve", "--host", "0.0.0.0"])
    finally:
        get_settings.cache_clear()
    assert r.exit_code == 2
    assert "VALVERIG_SECRET_KEY" in r.output
