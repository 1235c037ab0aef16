"""reports: the SHA-256 of each run artifact

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-13

A released migration is never edited: change the schema with a new one.

``run_artifacts.sha256`` is the hex SHA-256 of the artifact's bytes (the PDF report, the CAN
log), so that a copy of a report can be verified against the archive. Rows stored before
this revision get it computed here.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("run_artifacts") as batch:
        batch.add_column(sa.Column("sha256", sa.String(length=64), nullable=True))
    conn = op.get_bind()
    rows = conn.execute(sa.text("SELECT id, data FROM run_artifacts")).all()
    for row_id, data in rows:
        conn.execute(sa.text("UPDATE run_artifacts SET sha256 = :h WHERE id = :i"),
                     {"h": hashlib.sha256(bytes(data)).hexdigest(), "i": row_id})


def downgrade() -> None:
    with op.batch_alter_table("run_artifacts") as batch:
        batch.drop_column("sha256")
