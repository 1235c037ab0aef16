"""``valverig user ...`` and ``valverig token ...``: accounts from the command line.

Each change is in the audit log with the actor ``cli:<os user>``. Passwords are read from
a hidden prompt (twice) or, with ``--password-stdin``, from the first line of standard
input; a token is printed once, on standard output, and never logged.
"""

from __future__ import annotations

import getpass
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import timedelta

import typer
from sqlalchemy.orm import Session

from valverig.auth.principal import SYSTEM, Principal
from valverig.auth.roles import ROLES
from valverig.config import Settings, get_settings

user_app = typer.Typer(help="User accounts.", no_args_is_help=True)
token_app = typer.Typer(help="API tokens for scripts.", no_args_is_help=True)


def cli_actor() -> Principal:
    try:
        who = getpass.getuser()
    except (KeyError, OSError):  # no user name in the environment or passwd database
        who = "unknown"
    return Principal(user_id=None, name=f"cli:{who}"[:200], role="admin", user_role="admin",
                     via="cli")


@contextmanager
def _unit_of_work() -> Iterator[Session]:
    """A migrated database and one transaction; service errors become one line, exit 2."""
    from valverig.commands.database import prepare_database
    from valverig.db.errors import ServiceError
    from valverig.db.session import make_engine, make_sessionmaker, transaction

    settings = get_settings()
    prepare_database(settings, seed=False)
    engine = make_engine(settings.database_url)
    try:
        with transaction(make_sessionmaker(engine)) as session:
            yield session
    except ServiceError as err:
        typer.echo(f"valverig: {err}", err=True)
        raise typer.Exit(2) from err
    finally:
        engine.dispose()


def _read_password(from_stdin: bool) -> str:
    if from_stdin:
        return sys.stdin.readline().rstrip("\r\n")
    return typer.prompt("Password", hide_input=True, confirmation_prompt=True)


@user_app.command("add")
def user_add(
    name: str = typer.Argument(..., help="user name (letters, digits, . _ @ -)"),
    role: str = typer.Option(..., "--role", help="viewer | technician | admin"),
    password_stdin: bool = typer.Option(False, "--password-stdin",
                                        help="read the password from standard input"),
) -> None:
    """Create a user."""
    from valverig.db import accounts, audit
    from valverig.db.models import utcnow

    if role not in ROLES:
        typer.echo(f"valverig: --role must be one of {', '.join(ROLES)}", err=True)
        raise typer.Exit(2)
    password = _read_password(password_stdin)
    with _unit_of_work() as s:
        now = utcnow()
        user = accounts.create_user(s, name=name, role=role, password=password, now=now)
        audit.record(s, actor=cli_actor(), action="create_user", target_type="users",
                     target_id=user.id, client_address="cli", at=now,
                     details={"name": name, "role": role})
    typer.echo(f"created user {name!r} ({role}), id {user.id}")


@user_app.command("list")
def user_list() -> None:
    """List the users."""
    from valverig.db import accounts

    with _unit_of_work() as s:
        users, _ = accounts.list_users(s, limit=10_000, offset=0)
        for u in users:
            typer.echo(f"{u.id}\t{u.name}\t{u.role}" + ("\tdisabled" if u.disabled else ""))


@token_app.command("create")
def token_create(
    user: str = typer.Option(..., "--user", help="the user the token acts for"),
    name: str = typer.Option(..., "--name", help="a label, e.g. acceptance-script"),
    expires_days: float = typer.Option(90.0, "--expires-days", min=0.001, max=3650),
    role: str | None = typer.Option(None, "--role", help="at most the user's; default theirs"),
) -> None:
    """Print a new API token once (only its hash is stored)."""
    from valverig.db import accounts, audit
    from valverig.db.models import utcnow

    with _unit_of_work() as s:
        now = utcnow()
        owner = accounts.get_user_by_name(s, user)
        row, raw = accounts.create_token(s, user=owner, name=name, role=role or owner.role,
                                         now=now, expires_at=now + timedelta(days=expires_days))
        audit.record(s, actor=cli_actor(), action="create_token", target_type="tokens",
                     target_id=row.id, client_address="cli", at=now,
                     details={"name": name, "role": row.role, "user": user,
                              "expires_at": row.expires_at.isoformat()})
    expires = f"{row.expires_at:%Y-%m-%d %H:%M}"
    typer.echo(f"token {row.id} for {user!r} ({row.role}), expires {expires} UTC; shown once:",
               err=True)
    typer.echo(raw)


@token_app.command("revoke")
def token_revoke(token_id: int = typer.Argument(..., min=1, max=2**31 - 1,
                                                help="the token's id")) -> None:
    """Revoke a token: refused from the next request on."""
    from valverig.db import accounts, audit
    from valverig.db.models import utcnow

    with _unit_of_work() as s:
        now = utcnow()
        row = accounts.revoke_token(s, token_id, now=now)
        audit.record(s, actor=cli_actor(), action="revoke_token", target_type="tokens",
                     target_id=row.id, client_address="cli", at=now)
    typer.echo(f"token {token_id} revoked")


def create_first_admin(settings: Settings) -> None:
    """With no user at all: create ``admin``, with VALVERIG_ADMIN_PASSWORD or a generated
    password printed once here (to the console, never to the log)."""
    from valverig.db import accounts, audit
    from valverig.db.errors import ServiceError
    from valverig.db.models import utcnow
    from valverig.db.session import make_engine, make_sessionmaker, transaction

    if settings.admin_password is not None:
        from valverig.auth import passwords

        problem = passwords.password_problem(settings.admin_password)
        if problem:
            typer.echo(f"valverig: VALVERIG_ADMIN_PASSWORD: {problem}", err=True)
            raise typer.Exit(2)
    engine = make_engine(settings.database_url)
    try:
        with transaction(make_sessionmaker(engine)) as s:
            now = utcnow()
            created = accounts.ensure_first_admin(s, password=settings.admin_password, now=now)
            if created is None:
                return
            user, generated = created
            audit.record(s, actor=SYSTEM,
                         action="create_user", target_type="users", target_id=user.id,
                         client_address=None, at=now,
                         details={"name": user.name, "role": "admin", "first_start": True})
    except ServiceError as err:
        typer.echo(f"valverig: the first admin: {err}", err=True)
        raise typer.Exit(2) from err
    finally:
        engine.dispose()
    if generated is None:
        typer.echo(f"created the first user {user.name!r} (admin) with the password in "
                   "VALVERIG_ADMIN_PASSWORD")
    else:
        typer.echo("=" * 72 + "\n"
                   f"created the first user {user.name!r} (admin); its password, shown only "
                   f"this once:\n\n    {generated}\n\n"
                   "sign in and change it (PATCH /api/v1/users/{id}), or set "
                   "VALVERIG_ADMIN_PASSWORD before the first start\n" + "=" * 72)


def register(app: typer.Typer) -> None:
    app.add_typer(user_app, name="user")
    app.add_typer(token_app, name="token")
