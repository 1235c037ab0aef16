"""runs: operator prompts (status waiting_for_operator, the prompt waited at)

Revision ID: 0013
Revises: 0010
Create Date: 2026-12-25

A released migration is never edited: change the schema with a new one.

A sequence step ``prompt`` (issue 17) stops a run, the rig in its safe hold, until the
operator confirms: the run's status is then ``waiting_for_operator`` (a new value of
``ck_runs_status``), and ``runs.prompt_message``, ``prompt_step``, ``prompt_since`` and
``prompt_timeout_s`` say which prompt it waits at (NULL otherwise; the confirmation itself is
in the audit trail).

The check constraint is replaced: on PostgreSQL with DROP/ADD CONSTRAINT; SQLite cannot alter
a constraint, so there the table is copied (batch mode) with the generated column of 0009
declared again, as SQLite does not reflect its expression.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0013"
down_revision: str | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

OLD = "status IN ('queued', 'running', 'finished', 'aborted', 'cancelled')"
NEW = ("status IN ('queued', 'running', 'waiting_for_operator', 'finished', 'aborted', "
       "'cancelled')")
COLUMNS = (("prompt_message", sa.Text()), ("prompt_step", sa.Integer()),
           ("prompt_since", sa.DateTime(timezone=True)), ("prompt_timeout_s", sa.Float()))


def _status_check(check: str) -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.drop_constraint(op.f("ck_runs_status"), "runs", type_="check")
        op.create_check_constraint(op.f("ck_runs_status"), "runs", check)
        return
    # SQLite: the CREATE TABLE statement holds the constraint; rewriting that statement in
    # sqlite_schema (the documented way to change a constraint without a table copy, which
    # would also have to rebuild the generated column and every index) changes nothing else
    bind = op.get_bind()
    sql = bind.exec_driver_sql(
        "SELECT sql FROM sqlite_master WHERE type = 'table' AND name = 'runs'").scalar_one()
    old = NEW if check == OLD else OLD
    if old not in sql:
        raise RuntimeError(f"runs: the status check {old!r} is not in its table's definition")
    version = bind.exec_driver_sql("PRAGMA schema_version").scalar_one()
    bind.exec_driver_sql("PRAGMA writable_schema = ON")
    try:
        bind.exec_driver_sql("UPDATE sqlite_master SET sql = ? WHERE type = 'table' AND "
                             "name = 'runs'", (sql.replace(old, check),))
        bind.exec_driver_sql(f"PRAGMA schema_version = {int(version) + 1}")
    finally:
        bind.exec_driver_sql("PRAGMA writable_schema = OFF")


def upgrade() -> None:
    for name, type_ in COLUMNS:
        op.add_column("runs", sa.Column(name, type_, nullable=True))
    _status_check(NEW)


def downgrade() -> None:
    # a run waiting at a prompt when the schema goes back cannot be held: it is aborted
    op.execute("UPDATE runs SET status = 'aborted', abort_reason = 'schema downgraded while "
               "the run waited for the operator' WHERE status = 'waiting_for_operator'")
    _status_check(OLD)
    for name, _ in reversed(COLUMNS):
        if op.get_bind().dialect.name == "sqlite":
            op.execute(f"ALTER TABLE runs DROP COLUMN {name}")
        else:
            op.drop_column("runs", name)
