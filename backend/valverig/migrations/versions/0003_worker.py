"""worker: run and rig leases, trace channel list, run artifacts

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13

A released migration is never edited: change the schema with a new one.

Leases are judged on the database's clock: ``runs.lease_expires_at`` (the worker holding a
running run, ``runs.lease_owner``) and ``rigs.lease_expires_at`` (the worker serving the rig,
``rigs.worker_id``; ``rigs.last_heartbeat_at`` exists since 0001). ``runs.trace_channels``
and ``runs.trace_units`` name the trace's channels and their units for readers.
``run_artifacts`` holds a run's files (the raw CAN log ``can.blf``), one per kind.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("lease_owner", sa.String(length=200), nullable=True))
        batch_op.add_column(
            sa.Column("lease_expires_at", sa.DateTime(timezone=True), nullable=True)
        )
        batch_op.add_column(sa.Column("trace_channels", sa.JSON(), nullable=True))
        batch_op.add_column(sa.Column("trace_units", sa.JSON(), nullable=True))
        batch_op.create_index(
            "ix_runs_status_lease_expires_at", ["status", "lease_expires_at"], unique=False
        )

    with op.batch_alter_table("rigs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("worker_id", sa.String(length=200), nullable=True))
        batch_op.add_column(
            sa.Column("lease_expires_at", sa.DateTime(timezone=True), nullable=True)
        )

    op.create_table(
        "run_artifacts",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=64), nullable=False),
        sa.Column("media_type", sa.String(length=128), nullable=False),
        sa.Column("size_bytes", sa.Integer(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint(
            "size_bytes >= 0", name=op.f("ck_run_artifacts_size_bytes_nonnegative")
        ),
        sa.ForeignKeyConstraint(
            ["run_id"],
            ["runs.id"],
            name=op.f("fk_run_artifacts_run_id_runs"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_run_artifacts")),
        sa.UniqueConstraint("run_id", "kind", name=op.f("uq_run_artifacts_run_id_kind")),
    )


def downgrade() -> None:
    op.drop_table("run_artifacts")
    with op.batch_alter_table("rigs", schema=None) as batch_op:
        batch_op.drop_column("lease_expires_at")
        batch_op.drop_column("worker_id")
    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.drop_index("ix_runs_status_lease_expires_at")
        batch_op.drop_column("trace_units")
        batch_op.drop_column("trace_channels")
        batch_op.drop_column("lease_expires_at")
        batch_op.drop_column("lease_owner")
