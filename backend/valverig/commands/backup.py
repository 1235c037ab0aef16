"""``valverig db backup FILE``: an online backup of the database (see valverig.db.backup)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, cast

import typer

if TYPE_CHECKING:
    from valverig.db.backup import Format


def _size(n: int) -> str:
    if n < 1024:
        return f"{n} B"
    value = n / 1024
    for unit in ("KiB", "MiB"):
        if value < 1024:
            return f"{value:.1f} {unit}"
        value /= 1024
    return f"{value:.1f} GiB"


def db_backup(
    file: Annotated[Path, typer.Argument(help="the backup file to write", dir_okay=False)],
    fmt: Annotated[str | None, typer.Option(
        "--format", help="PostgreSQL: custom (pg_restore; default) or plain (SQL for psql; "
        "default for *.sql)")] = None,
    force: Annotated[bool, typer.Option("--force", help="replace an existing file")] = False,
) -> None:
    """An online backup of the whole archive (runs, traces, CAN logs, reports).

    SQLite through its backup API, PostgreSQL through pg_dump; safe while the service and
    the workers run.
    """
    from valverig.config import get_settings
    from valverig.db.backup import BackupError, backup

    if fmt not in (None, "custom", "plain"):
        typer.echo(f"valverig: --format must be custom or plain, not {fmt!r}", err=True)
        raise typer.Exit(2)
    if file.exists() and not force:
        typer.echo(f"valverig: {file} exists; choose another name or pass --force", err=True)
        raise typer.Exit(1)
    settings = get_settings()
    try:
        result = backup(settings.database_url, file, fmt=cast("Format | None", fmt),
                        progress=lambda msg: typer.echo(msg, err=True))
    except BackupError as err:
        typer.echo(f"valverig: backup failed: {err}", err=True)
        raise typer.Exit(1) from None
    c = result.counts
    held = ("" if c is None else
            f": {c.runs} runs, {c.trace_chunks} trace chunks ({_size(c.trace_bytes)}), "
            f"{c.artifacts} artifacts ({_size(c.artifact_bytes)})")
    typer.echo(f"backup written to {result.path} ({result.format}, "
               f"{_size(result.size_bytes)}){held}")
    if result.backend == "postgresql":
        how = ("psql --single-transaction -f FILE" if result.format == "plain"
               else "pg_restore --no-owner --dbname DB FILE")
        typer.echo(f"restore into an empty database with: {how}", err=True)
