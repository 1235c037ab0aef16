"""The ``valverig`` command line (typer). Each command family lives in ``valverig.commands``.

Every refusal is one line on stderr and a non-zero exit: a bad option (click's usage
errors, which typer would draw as a multi-line box) exits 2 naming the option, and so does
a bad ``VALVERIG_*`` variable (pydantic's error would otherwise end in a traceback), and so
does an optional dependency that the settings ask for but is not installed (its extra).
"""

from __future__ import annotations

import sys
from typing import Any

import pydantic
import typer
from typer.core import TyperGroup

from .commands import register_all
from .extras import MissingExtraError


def _settings_problem(err: pydantic.ValidationError) -> str | None:
    """One line for an invalid ``VALVERIG_*`` variable (None: not a settings error)."""
    if err.title != "Settings":
        return None
    parts = []
    for e in err.errors():
        field = ".".join(str(p) for p in e["loc"]) or "settings"
        msg = str(e["msg"]).removeprefix("Value error, ")
        parts.append(f"VALVERIG_{field.upper()}: {msg}")
    return "; ".join(parts)


class _OneLineErrors(TyperGroup):
    def main(self, args: Any = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True,
             **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except typer.Abort:
            print("valverig: aborted", file=sys.stderr)
            sys.exit(1)
        except typer.TyperException as e:  # typer's click: usage and parameter errors
            exit_code = int(getattr(e, "exit_code", 2))
            if type(e).__name__ == "NoArgsIsHelpError":
                e.show()  # type: ignore[attr-defined]  # the help text itself
                sys.exit(exit_code)
            ctx = getattr(e, "ctx", None)
            where = ctx.command_path if ctx is not None else "valverig"
            hint = f" (see {where} --help)" if ctx is not None else ""
            message = " ".join(e.format_message().split())  # type: ignore[attr-defined]
            print(f"{where}: {message}{hint}", file=sys.stderr)
            sys.exit(exit_code)
        except MissingExtraError as e:  # PostgreSQL or Dask asked for, not installed
            print(f"valverig: {e}", file=sys.stderr)
            sys.exit(2)
        except pydantic.ValidationError as e:
            problem = _settings_problem(e)
            if problem is None:
                raise
            print(f"valverig: {problem}", file=sys.stderr)
            sys.exit(2)
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    name="valverig",
    cls=_OneLineErrors,
    help="Supervisory software of a hydraulic HIL test rig for quarter-turn valve actuators.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
register_all(app)

if __name__ == "__main__":  # pragma: no cover
    app()
