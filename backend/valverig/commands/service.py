"""``valverig serve``, ``valverig db upgrade`` and ``valverig db backup``.

``serve`` stops cleanly on SIGTERM (systemd, ``docker stop``, Kubernetes) as on SIGINT: the
web server shuts down, then the embedded workers are stopped (each aborts or finishes its run
with the rig safe, and releases the rig), then it exits 0. uvicorn's own signal handling is
replaced for that (:class:`_Server`): it re-raises the signal after its shutdown, which ended
the process with 143 before the workers were stopped, leaving them under init with the
rig's lease.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import signal
from collections.abc import Iterator
from types import FrameType
from typing import Any

import typer

from valverig.commands.backup import db_backup
from valverig.commands.database import prepare_database
from valverig.config import get_settings, is_loopback

log = logging.getLogger("valverig.serve")

db_app = typer.Typer(help="Database administration.", no_args_is_help=True)


def _setup_logging() -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: "
                        "%(message)s")
    logging.getLogger("alembic.runtime.plugins").setLevel(logging.WARNING)


def _redacted(url: str) -> str:
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


@db_app.command("upgrade")
def db_upgrade() -> None:
    """Apply the Alembic migrations up to head (refuses a schema newer than this code)."""
    _setup_logging()
    settings = get_settings()
    revision = prepare_database(settings, seed=False)
    typer.echo(f"database {_redacted(settings.database_url)} is at schema revision {revision}")


db_app.command("backup")(db_backup)


# uvicorn waits this long for open connections (live SSE streams never end by themselves)
GRACEFUL_SHUTDOWN_S = 5.0


def _server_class() -> type:
    import uvicorn

    class _Server(uvicorn.Server):
        """uvicorn's server without its signal handling: ``serve`` handles SIGTERM and
        SIGINT itself, for the whole of its shutdown, and never re-raises them."""

        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            yield

    return _Server


class _ShutdownSignals:
    """SIGTERM and SIGINT from start-up to exit: each asks the web server (once there is
    one, :meth:`attach`) to shut down, a second one forces it (open connections dropped).
    Installed before the workers start and never restored, so that no signal ends the
    process before its workers are stopped."""

    def __init__(self) -> None:
        self.server: Any = None
        self.signalled: int | None = None
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._handle)

    def _handle(self, sig: int, _frame: FrameType | None) -> None:
        log.info("%s: shutting down", signal.Signals(sig).name)
        self.signalled = sig
        server = self.server
        if server is not None:
            if server.should_exit:
                server.force_exit = True
            server.should_exit = True

    def attach(self, server: Any) -> None:
        self.server = server
        if self.signalled is not None:  # asked to stop while starting: serve nothing
            server.should_exit = True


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
    signals = _ShutdownSignals()
    supervisors = []
    if no_worker:
        log.info("--no-worker: no embedded worker is started")
    else:
        from valverig.worker.supervisor import WorkerSupervisor, embedded_channel

        # child processes: the simulated rig sim-1 as a real rig is one, its node and the
        # worker that drives it sharing only CAN frames (udp_multicast on this host), paced
        # by VALVERIG_SIM_PACING (realtime: a person sees a real run); and one compute
        # worker for campaigns
        channel = embedded_channel(settings.database_url, "sim-1")
        log.info("simulated rig sim-1: rig-node and worker on udp_multicast %s", channel)
        supervisors = [WorkerSupervisor.rig_node("sim-1", channel, settings.sim_pacing).start(),
                       WorkerSupervisor.node_worker("sim-1", channel,
                                                    settings.sim_pacing).start(),
                       WorkerSupervisor.compute().start()]
    import uvicorn

    from valverig.api.app import create_app
    from valverig.worker.orphans import OrphanSweeper, log_dirs
    from valverig.worker.reaper import start_reaper

    api = create_app(settings)
    # runs whose worker's lease expired are aborted ("worker lost") and their rigs freed
    reaper = start_reaper(api.state.engine, interval_s=2.0)
    # ... and the CAN logs such a worker left on this machine attached to them
    orphans = OrphanSweeper(api.state.engine, log_dirs(settings.spool_dir)).start()
    # the start-up heap (numpy, SQLAlchemy, pydantic, the app: ~200,000 objects) goes to the
    # permanent generation: a full collection traversing it held the GIL for ~140 ms, and
    # every request in flight waited for it
    gc.collect()
    gc.freeze()
    server = _server_class()(uvicorn.Config(api, host=host, port=port, log_level="info",
                                            timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S))
    signals.attach(server)
    try:
        server.run()
    finally:
        # all at once, then wait: each worker needs a few seconds to end its run cleanly
        for sup in supervisors:
            sup.terminate()
        for sup in supervisors:
            code = sup.stop()
            log.info("embedded worker (pid %s) stopped: exit code %s", sup.pid, code)
        reaper.stop()
        orphans.stop()
    if not server.started:
        raise typer.Exit(3)  # as uvicorn.run: the server could not start (port in use)


def register(app: typer.Typer) -> None:
    app.command("serve")(serve)
    app.add_typer(db_app, name="db")
