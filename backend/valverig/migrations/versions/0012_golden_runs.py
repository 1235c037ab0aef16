"""jobs.golden_run_id: the job's golden run

Revision ID: 0012
Revises: 0011
Create Date: 2026-12-25

A released migration is never edited: change the schema with a new one.

A finished run of the job that later runs of it are compared with (the metric
``signature_deviation_pct``, issue 17 item 5); NULL: none. A key to ``runs`` (runs are never
deleted) with a unique index: a run is the golden run of at most one job, its own. The key
has no ON DELETE clause (NO ACTION, which for rows that are never deleted is RESTRICT):
SQLAlchemy reflects neither the name nor the options of SQLite's inline column key, so any
option would make the migrated schema and the models differ there.

On SQLite a plain ADD COLUMN with its key inline (``CONSTRAINT ... REFERENCES``, default
NULL as SQLite requires with foreign keys on): batch mode would copy the jobs table, which
runs and campaigns refer to. PostgreSQL adds the column and then the named key.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0012"
down_revision: str | None = "0011"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

FK = "fk_jobs_golden_run_id_runs"
INDEX = "ix_jobs_golden_run_id"


def upgrade() -> None:
    if op.get_bind().dialect.name == "sqlite":
        op.execute(f"ALTER TABLE jobs ADD COLUMN golden_run_id INTEGER CONSTRAINT {FK} "
                   "REFERENCES runs (id)")
    else:
        op.add_column("jobs", sa.Column("golden_run_id", sa.Integer(), nullable=True))
        op.create_foreign_key(FK, "jobs", "runs", ["golden_run_id"], ["id"])
    op.create_index(INDEX, "jobs", ["golden_run_id"], unique=True)


def downgrade() -> None:
    op.drop_index(INDEX, table_name="jobs")
    if op.get_bind().dialect.name == "sqlite":
        if sqlite3.sqlite_version_info >= (3, 35):
            # SQLite's own DROP COLUMN (its inline key goes with it): batch mode would copy
            # the jobs table, whose DROP fails while runs refer to it
            op.execute("ALTER TABLE jobs DROP COLUMN golden_run_id")
        else:
            with op.batch_alter_table("jobs") as batch:
                batch.drop_column("golden_run_id")
    else:
        op.drop_constraint(FK, "jobs", type_="foreignkey")
        op.drop_column("jobs", "golden_run_id")
