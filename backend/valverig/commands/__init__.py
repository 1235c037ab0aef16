"""CLI command families; each module has ``register(app)``."""

from __future__ import annotations

import importlib

import typer

# one module per family; a family that is not importable would break the whole CLI, so each
# registers itself explicitly
FAMILIES = ("simulation", "service")


def register_all(app: typer.Typer) -> None:
    for name in FAMILIES:
        try:
            mod = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as err:
            if err.name == f"{__name__}.{name}":
                continue
            raise
        mod.register(app)
