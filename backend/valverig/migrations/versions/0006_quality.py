"""quality: sensor calibrations of the rigs; a job's sizing safety factor

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-13

A released migration is never edited: change the schema with a new one.

``rig_calibrations``: one calibration record per certificate of a rig's sensor (torque
transducer, angle encoder, pressure transducers): certificate id, calibration date and due
date; records are appended, never edited or deleted (the latest per sensor is in force).
``jobs.safety_factor``: the sizing check's safety factor (null: the default 1.25).
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "rig_calibrations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("rig_id", sa.Integer(), nullable=False),
        sa.Column("sensor", sa.String(length=64), nullable=False),
        sa.Column("certificate_id", sa.String(length=200), nullable=False),
        sa.Column("calibrated_on", sa.Date(), nullable=False),
        sa.Column("due_on", sa.Date(), nullable=False),
        sa.Column("notes", sa.Text(), nullable=False),
        sa.Column("created_by", sa.String(length=200), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["rig_id"], ["rigs.id"],
                                name=op.f("fk_rig_calibrations_rig_id_rigs"),
                                ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_rig_calibrations")),
    )
    with op.batch_alter_table("rig_calibrations", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_rig_calibrations_rig_id"), ["rig_id"],
                              unique=False)
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("safety_factor", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("safety_factor")
    op.drop_table("rig_calibrations")
