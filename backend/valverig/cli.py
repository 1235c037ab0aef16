"""The ``valverig`` command line (typer). Each command family lives in ``valverig.commands``."""

from __future__ import annotations

import typer

from .commands import register_all

app = typer.Typer(
    name="valverig",
    help="Supervisory software of a hydraulic HIL test rig for quarter-turn valve actuators.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
register_all(app)

if __name__ == "__main__":  # pragma: no cover
    app()
