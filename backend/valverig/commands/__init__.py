"""CLI command families; each module has ``register(app)``."""

from __future__ import annotations

import typer

from . import service, simulation


def register_all(app: typer.Typer) -> None:
    for mod in (simulation, service):
        mod.register(app)
