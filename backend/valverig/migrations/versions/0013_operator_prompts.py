"""runs: operator prompts (status waiting_for_operator, the prompt waited at)

Revision ID: 0013
Revises: 0012
Create Date: 2026-12-25

A released migration is never edited: change the schema with a new one.

A sequence step ``prompt`` (issue 17) stops a run, the rig in its safe hold, until the
operator confirms: the run's status is then ``waiting_for_operator`` (a new value of
``ck_runs_status``), and ``runs.prompt_message``, ``prompt_step``, ``prompt_since`` and
``prompt_timeout_s`` say which prompt it waits at (NULL otherwise; the confirmation itself is
in the audit trail). ``runs.status`` grows from 16 to 32 characters (the new value has 20).

PostgreSQL: DROP/ADD CONSTRAINT, and ALTER COLUMN TYPE (a longer varchar rewrites nothing).
SQLite cannot alter a constraint or a column type: the table's CREATE statement in
``sqlite_master`` is edited instead (``PRAGMA writable_schema``, the way SQLite documents for
changes that leave the stored rows valid): batch mode would copy the table with its
generated column (0009), which SQLite does not reflect, and rebuild every index.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0013"
down_revision: str | None = "0012"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

OLD = "status IN ('queued', 'running', 'finished', 'aborted', 'cancelled')"
NEW = ("status IN ('queued', 'running', 'waiting_for_operator', 'finished', 'aborted', "
       "'cancelled')")
COLUMNS = (("prompt_message", sa.Text()), ("prompt_step", sa.Integer()),
           ("prompt_since", sa.DateTime(timezone=True)), ("prompt_timeout_s", sa.Float()))


def _status_column(check: str, length: int) -> None:
    """``runs.status``: its check ``check`` and its type VARCHAR(``length``)."""
    old_length = 16 if length == 32 else 32
    if op.get_bind().dialect.name == "postgresql":
        op.drop_constraint(op.f("ck_runs_status"), "runs", type_="check")
        op.alter_column("runs", "status", type_=sa.String(length),
                        existing_type=sa.String(old_length), existing_nullable=False)
        op.create_check_constraint(op.f("ck_runs_status"), "runs", check)
        return
    bind = op.get_bind()
    sql = bind.exec_driver_sql(
        "SELECT sql FROM sqlite_master WHERE type = 'table' AND name = 'runs'").scalar_one()
    # the column's definition and the check, however a table copy (batch mode) of a later or
    # earlier migration quoted and spaced them
    edits = ((re.compile(r'(?m)^(\s*"?status"?\s+VARCHAR\()\d+(\))'),
              lambda m: f"{m.group(1)}{length}{m.group(2)}"),
             (re.compile(r"status\s+IN\s*\(\s*'queued',\s*'running',\s*"
                         r"(?:'waiting_for_operator',\s*)?'finished',\s*'aborted',\s*"
                         r"'cancelled'\s*\)"), lambda m: check))
    for pattern, replace in edits:
        sql, n = pattern.subn(replace, sql)
        if n != 1:
            raise RuntimeError(f"runs: {pattern.pattern!r} is not once in its table's "
                               "definition")
    version = bind.exec_driver_sql("PRAGMA schema_version").scalar_one()
    bind.exec_driver_sql("PRAGMA writable_schema = ON")
    try:
        bind.exec_driver_sql("UPDATE sqlite_master SET sql = ? WHERE type = 'table' AND "
                             "name = 'runs'", (sql,))
        bind.exec_driver_sql(f"PRAGMA schema_version = {int(version) + 1}")
    finally:
        bind.exec_driver_sql("PRAGMA writable_schema = OFF")


def upgrade() -> None:
    for name, type_ in COLUMNS:
        op.add_column("runs", sa.Column(name, type_, nullable=True))
    _status_column(NEW, 32)


def downgrade() -> None:
    # a run waiting at a prompt when the schema goes back cannot be held: it is aborted
    op.execute("UPDATE runs SET status = 'aborted', abort_reason = 'schema downgraded while "
               "the run waited for the operator' WHERE status = 'waiting_for_operator'")
    _status_column(OLD, 16)
    for name, _ in reversed(COLUMNS):
        if op.get_bind().dialect.name == "sqlite":
            op.execute(f"ALTER TABLE runs DROP COLUMN {name}")
        else:
            op.drop_column("runs", name)
