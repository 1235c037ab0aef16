"""runs.validity and its reasons; rigs.validity_limits (issue 18)

Revision ID: 0015
Revises: 0014
Create Date: 2026-12-25

A released migration is never edited: change the schema with a new one.

Plain ADD COLUMNs (no table copy, even on SQLite) and one index: runs recorded before stay
unjudged (validity NULL), and every rig keeps the default limits (NULL) until set.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0015"
down_revision: str | None = "0014"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column("rigs", sa.Column("validity_limits", sa.JSON(), nullable=True))
    op.add_column("runs", sa.Column("validity", sa.String(length=16), nullable=True))
    op.add_column("runs", sa.Column("validity_reasons", sa.JSON(), nullable=True))
    op.create_index("ix_runs_validity_queued_at", "runs", ["validity", "queued_at"])


def downgrade() -> None:
    op.drop_index("ix_runs_validity_queued_at", table_name="runs")
    # plain DROP COLUMNs (SQLite >= 3.35 has them): a batch copy of runs cannot recreate its
    # computed column on SQLite (migration 0009 says the same)
    op.execute("ALTER TABLE runs DROP COLUMN validity_reasons")
    op.execute("ALTER TABLE runs DROP COLUMN validity")
    op.execute("ALTER TABLE rigs DROP COLUMN validity_limits")
