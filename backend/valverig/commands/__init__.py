"""CLI command families; each module has ``register(app)``."""

from __future__ import annotations

import typer

from . import accounts, remote, rignode, service, simulation, worker


def register_all(app: typer.Typer) -> None:
    for mod in (simulation, service, worker, rignode, accounts, remote):
        mod.register(app)
