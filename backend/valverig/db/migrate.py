"""Alembic, driven from code: find the migrations, upgrade, and compare versions.

The migrations live inside the package (``valverig/migrations``: env.py, script.py.mako,
versions/), so a wheel install carries them and ``valverig db upgrade`` works from any
working directory. Alembic reads them as files: a real directory is needed, not a zip.
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, inspect, text

# valverig/db/migrate.py -> valverig/migrations
MIGRATIONS_DIR = Path(__file__).resolve().parents[1] / "migrations"


class SchemaError(RuntimeError):
    """The database's schema cannot be used by this code."""


class SchemaTooNewError(SchemaError):
    pass


def alembic_config(engine: Engine | None = None) -> Config:
    if not (MIGRATIONS_DIR / "env.py").is_file():
        raise SchemaError(f"the migrations are not found at {MIGRATIONS_DIR}")
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    if engine is not None:
        cfg.attributes["engine"] = engine
    return cfg


def head_revision() -> str:
    heads = ScriptDirectory.from_config(alembic_config()).get_heads()
    if len(heads) != 1:
        raise SchemaError(f"the migrations have {len(heads)} heads: {heads}")
    return heads[0]


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        # read the version table directly: MigrationContext logs at INFO on every call,
        # and /health asks on every request
        if not inspect(conn).has_table("alembic_version"):
            return None
        revs = list(conn.execute(text("SELECT version_num FROM alembic_version")).scalars())
    if len(revs) > 1:
        raise SchemaError(f"the database has {len(revs)} schema heads: {revs}")
    return revs[0] if revs else None


def check_not_newer(engine: Engine) -> None:
    """Refuse a database migrated by a newer release (a revision this code does not know)."""
    current = current_revision(engine)
    if current is None:
        return
    script = ScriptDirectory.from_config(alembic_config())
    known = {rev.revision for rev in script.walk_revisions()}
    if current not in known:
        raise SchemaTooNewError(
            f"the database schema is at revision {current!r}, which this software "
            f"(schema head {head_revision()!r}) does not know: it was migrated by a newer "
            "valverig. Upgrade valverig; a downgrade of the database is not done automatically."
        )


def upgrade(engine: Engine, revision: str = "head") -> str:
    """Upgrade to ``revision`` (refusing a newer schema); return the revision now current."""
    check_not_newer(engine)
    command.upgrade(alembic_config(engine), revision)
    current = current_revision(engine)
    assert current is not None
    return current
