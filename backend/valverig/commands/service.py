"""``valverig serve``, ``valverig db upgrade`` and ``valverig db backup``."""

from __future__ import annotations

import gc
import logging

import typer

from valverig.commands.backup import db_backup
from valverig.config import Settings, get_settings, is_loopback

log = logging.getLogger("valverig.serve")

db_app = typer.Typer(help="Database administration.", no_args_is_help=True)


def _setup_logging() -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: "
                        "%(message)s")
    logging.getLogger("alembic.runtime.plugins").setLevel(logging.WARNING)


def _redacted(url: str) -> str:
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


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


@db_app.command("upgrade")
def db_upgrade() -> None:
    """Apply the Alembic migrations up to head (refuses a schema newer than this code)."""
    _setup_logging()
    settings = get_settings()
    revision = prepare_database(settings, seed=False)
    typer.echo(f"database {_redacted(settings.database_url)} is at schema revision {revision}")


db_app.command("backup")(db_backup)


def serve(
    host: str = typer.Option("127.0.0.1", help="address to bind"),
    port: int = typer.Option(8000, min=1, max=65535, help="TCP port"),
    no_worker: bool = typer.Option(False, "--no-worker",
                                   help="do not start the embedded workers"),
) -> None:
    """Upgrade the database, seed demo data into an empty one, and serve the API."""
    _setup_logging()
    settings = get_settings()
    if not is_loopback(host) and not settings.secret_key:
        typer.echo("valverig: VALVERIG_SECRET_KEY must be set to serve on a non-loopback "
                   f"address ({host})", err=True)
        raise typer.Exit(2)
    revision = prepare_database(settings, seed=True)
    log.info("database %s at schema revision %s", _redacted(settings.database_url), revision)
    from valverig.commands.accounts import create_first_admin

    create_first_admin(settings)
    supervisors = []
    if no_worker:
        log.info("--no-worker: no embedded worker is started")
    else:
        from valverig.worker.supervisor import WorkerSupervisor

        # child processes: the rig worker paced by VALVERIG_SIM_PACING (realtime: a person
        # sees a real run), and one compute worker for campaigns
        supervisors = [WorkerSupervisor.simulated("sim-1", settings.sim_pacing).start(),
                       WorkerSupervisor.compute().start()]
    import uvicorn

    from valverig.api.app import create_app
    from valverig.worker.reaper import start_reaper

    api = create_app(settings)
    # runs whose worker's lease expired are aborted ("worker lost") and their rigs freed
    reaper = start_reaper(api.state.engine, interval_s=2.0)
    # the start-up heap (numpy, SQLAlchemy, pydantic, the app: ~200,000 objects) goes to the
    # permanent generation: a full collection traversing it held the GIL for ~140 ms, and
    # every request in flight waited for it
    gc.collect()
    gc.freeze()
    try:
        uvicorn.run(api, host=host, port=port, log_level="info")
    finally:
        for sup in supervisors:
            sup.stop()
        reaper.stop()


def register(app: typer.Typer) -> None:
    app.command("serve")(serve)
    app.add_typer(db_app, name="db")
