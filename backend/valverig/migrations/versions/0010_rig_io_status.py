"""rigs.io_status: the rig's latest status frame, as its worker received it

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-18

A released migration is never edited: change the schema with a new one.

The hardware interlocks and the node's state (e-stop, guard door, relief, watchdog, faults,
armed, mode) that the worker reads from each ``RigStatus`` frame, written with its heartbeat,
so that the rig and run pages show them live. NULL until a worker reports (and after it
leaves: the status of a rig nobody watches is unknown). A plain ADD COLUMN (no table copy).
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column("rigs", sa.Column("io_status", sa.JSON(), nullable=True))


def downgrade() -> None:
    if op.get_bind().dialect.name == "sqlite":
        # SQLite's own DROP COLUMN (3.35+): batch mode would copy the table runs refer to
        op.execute("ALTER TABLE rigs DROP COLUMN io_status")
    else:
        op.drop_column("rigs", "io_status")
