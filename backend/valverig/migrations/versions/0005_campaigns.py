"""campaigns: robustness campaigns and their chunks

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-13

A released migration is never edited: change the schema with a new one.

``campaigns`` holds a robustness campaign (physics.md sec. 8.6): its definition (the
snapshot it runs with), status ``queued -> running -> finished | cancelled | failed``,
progress (``units_done`` of ``total_units``) and, once finished, its summary.
``campaign_chunks`` splits its units into contiguous ranges that compute workers claim under
a lease judged on the database's clock, exactly like runs.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "campaigns",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("profile_id", sa.Integer(), nullable=True),
        sa.Column("builtin_profile", sa.String(length=64), nullable=True),
        sa.Column("device_id", sa.Integer(), nullable=True),
        sa.Column("job_id", sa.Integer(), nullable=True),
        sa.Column("strategies", sa.JSON(), nullable=False),
        sa.Column("samples_per_row", sa.Integer(), nullable=False),
        sa.Column("seed", sa.Integer(), nullable=False),
        sa.Column("chunk_size", sa.Integer(), nullable=False),
        sa.Column("total_units", sa.Integer(), nullable=False),
        sa.Column("units_done", sa.Integer(), nullable=False),
        sa.Column("cancel_requested", sa.Boolean(), server_default=sa.false(), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("created_by", sa.String(length=200), nullable=True),
        sa.Column("software_version", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("definition", sa.JSON(), nullable=False),
        sa.Column("nominal_traces", sa.JSON(), nullable=True),
        sa.Column("summary", sa.JSON(), nullable=True),
        sa.CheckConstraint(
            "status IN ('queued', 'running', 'finished', 'cancelled', 'failed')",
            name=op.f("ck_campaigns_status")),
        sa.CheckConstraint("units_done >= 0 AND units_done <= total_units",
                           name=op.f("ck_campaigns_units_done")),
        sa.ForeignKeyConstraint(["profile_id"], ["profiles.id"],
                                name=op.f("fk_campaigns_profile_id_profiles"),
                                ondelete="RESTRICT"),
        sa.ForeignKeyConstraint(["device_id"], ["devices.id"],
                                name=op.f("fk_campaigns_device_id_devices"), ondelete="RESTRICT"),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], name=op.f("fk_campaigns_job_id_jobs"),
                                ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_campaigns")),
    )
    with op.batch_alter_table("campaigns") as batch:
        batch.create_index("ix_campaigns_profile_id", ["profile_id"])
        batch.create_index("ix_campaigns_device_id", ["device_id"])
        batch.create_index("ix_campaigns_job_id", ["job_id"])
        batch.create_index("ix_campaigns_status_created_at", ["status", "created_at"])
    op.create_table(
        "campaign_chunks",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("start_unit", sa.Integer(), nullable=False),
        sa.Column("stop_unit", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("lease_owner", sa.String(length=200), nullable=True),
        sa.Column("lease_expires_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("done_by", sa.String(length=200), nullable=True),
        sa.Column("wall_s", sa.Float(), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("results", sa.JSON(), nullable=True),
        sa.CheckConstraint("status IN ('queued', 'running', 'done', 'cancelled')",
                           name=op.f("ck_campaign_chunks_status")),
        sa.CheckConstraint("stop_unit > start_unit", name=op.f("ck_campaign_chunks_range")),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"],
                                name=op.f("fk_campaign_chunks_campaign_id_campaigns"),
                                ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_campaign_chunks")),
        sa.UniqueConstraint("campaign_id", "seq", name=op.f("uq_campaign_chunks_campaign_id_seq")),
    )
    with op.batch_alter_table("campaign_chunks") as batch:
        batch.create_index("ix_campaign_chunks_status_campaign_id_seq",
                           ["status", "campaign_id", "seq"])


def downgrade() -> None:
    op.drop_table("campaign_chunks")
    op.drop_table("campaigns")
