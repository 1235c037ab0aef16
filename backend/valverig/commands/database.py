"""The database a command works on: migrated to this code's schema (and optionally seeded).

Shared by ``valverig serve`` / ``valverig db upgrade`` (:mod:`.service`) and the account
commands (:mod:`.accounts`); its own module so that neither imports the other for it.
"""

from __future__ import annotations

import typer

from valverig.config import Settings


def prepare_database(settings: Settings, *, seed: bool) -> str:
    """Upgrade the schema (refusing a newer one) and optionally seed demo data; return the
    current revision. Raises typer.Exit(1) with a message on a schema it cannot use."""
    from valverig.db import migrate
    from valverig.db.session import make_engine, make_sessionmaker, transaction

    engine = make_engine(settings.database_url)
    try:
        revision = migrate.upgrade(engine)
        if seed:
            from valverig.demo import seed as seed_demo

            with transaction(make_sessionmaker(engine)) as session:
                seed_demo(session)
        return revision
    except migrate.SchemaError as err:
        typer.echo(f"valverig: {err}", err=True)
        raise typer.Exit(1) from err
    finally:
        engine.dispose()
