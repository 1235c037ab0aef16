"""device models and units; lots

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-25

A released migration is never edited: change the schema with a new one.

``device_models``: the type data that sat on each device (model, manufacturer, actuator type,
description, rated and maximum allowable torque, supply pressure, simulation parameters). A
device is now one unit of a model: ``devices.device_model_id``, its serial, revision and
retired flag. Every device stored before this revision becomes a model with the same id and
the same data (revision, retired flag and times copied) plus itself as its one unit, so
nothing that named a device changes meaning.

``jobs.device_model_id``: the model a job tests, here its device's model; ``jobs.device_id``
becomes nullable and, where set, pins the unit a run tests when it is queued without a serial
(every job stored before this revision pins its device: it keeps queueing as it did).

``lots`` and ``lot_runs``: runs of one job queued together, one per serial, in order.

Stored runs and their snapshots are not touched: ``runs.device_id`` names the same unit, and
the snapshots (version 1) read as before (:func:`valverig.snapshot.read_snapshot`).
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0011"
down_revision: str | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TYPE_COLUMNS = ("model", "manufacturer", "actuator_type", "description", "rated_torque_nm",
                "max_allowable_torque_nm", "supply_pressure_bar", "simulation")


def _type_columns() -> list[sa.Column]:
    return [
        sa.Column("model", sa.String(length=200), nullable=False),
        sa.Column("manufacturer", sa.String(length=200), nullable=False),
        sa.Column("actuator_type", sa.String(length=64), nullable=False),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("rated_torque_nm", sa.Float(), nullable=False),
        sa.Column("max_allowable_torque_nm", sa.Float(), nullable=False),
        sa.Column("supply_pressure_bar", sa.Float(), nullable=False),
        sa.Column("simulation", sa.JSON(), nullable=True),
    ]


def _reset_sequence(table: str) -> None:
    """PostgreSQL: the id sequence after the ids copied in (SQLite needs nothing)."""
    if op.get_bind().dialect.name == "postgresql":
        op.execute(f"SELECT setval(pg_get_serial_sequence('{table}', 'id'), "
                   f"COALESCE((SELECT MAX(id) FROM {table}), 0) + 1, false)")


def upgrade() -> None:
    op.create_table(
        "device_models",
        sa.Column("id", sa.Integer(), nullable=False),
        *_type_columns(),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("retired", sa.Boolean(), server_default=sa.false(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_device_models")),
    )
    cols = ", ".join(TYPE_COLUMNS)
    # every device becomes a model with its id and data, and stays as that model's one unit
    op.execute(f"INSERT INTO device_models (id, {cols}, revision, retired, created_at, "
               f"updated_at) SELECT id, {cols}, revision, retired, created_at, updated_at "
               "FROM devices")
    _reset_sequence("device_models")

    with op.batch_alter_table("devices") as batch:
        batch.add_column(sa.Column("device_model_id", sa.Integer(), nullable=True))
    op.execute("UPDATE devices SET device_model_id = id")
    with op.batch_alter_table("devices") as batch:
        batch.alter_column("device_model_id", existing_type=sa.Integer(), nullable=False)
        batch.create_foreign_key(op.f("fk_devices_device_model_id_device_models"),
                                 "device_models", ["device_model_id"], ["id"],
                                 ondelete="RESTRICT")
        batch.create_index(op.f("ix_devices_device_model_id"), ["device_model_id"],
                           unique=False)
        for name in TYPE_COLUMNS:
            batch.drop_column(name)

    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("device_model_id", sa.Integer(), nullable=True))
    # a job tests its device's model and pins its device (the unit), as before
    op.execute("UPDATE jobs SET device_model_id = device_id")
    with op.batch_alter_table("jobs") as batch:
        batch.alter_column("device_model_id", existing_type=sa.Integer(), nullable=False)
        batch.alter_column("device_id", existing_type=sa.Integer(), nullable=True)
        batch.create_foreign_key(op.f("fk_jobs_device_model_id_device_models"),
                                 "device_models", ["device_model_id"], ["id"],
                                 ondelete="RESTRICT")
        batch.create_index(op.f("ix_jobs_device_model_id"), ["device_model_id"], unique=False)

    op.create_table(
        "lots",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("job_id", sa.Integer(), nullable=False),
        sa.Column("rig_id", sa.Integer(), nullable=False),
        sa.Column("size", sa.Integer(), nullable=False),
        sa.Column("created_by", sa.String(length=200), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], name=op.f("fk_lots_job_id_jobs"),
                                ondelete="RESTRICT"),
        sa.ForeignKeyConstraint(["rig_id"], ["rigs.id"], name=op.f("fk_lots_rig_id_rigs"),
                                ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_lots")),
    )
    op.create_index(op.f("ix_lots_job_id"), "lots", ["job_id"], unique=False)
    # a table of its own rather than a column of runs: on SQLite that would copy the runs
    # (or, added in place, lose its constraint's name)
    op.create_table(
        "lot_runs",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("lot_id", sa.Integer(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["lot_id"], ["lots.id"], name=op.f("fk_lot_runs_lot_id_lots"),
                                ondelete="RESTRICT"),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name=op.f("fk_lot_runs_run_id_runs"),
                                ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("run_id", name=op.f("pk_lot_runs")),
        sa.UniqueConstraint("lot_id", "position", name=op.f("uq_lot_runs_lot_id_position")),
    )


def downgrade() -> None:
    """Back to one table of devices: each unit gets its model's data; a job pins its unit or,
    without one, its model's first unit (a job whose model has no unit cannot go back)."""
    bind = op.get_bind()
    orphan = bind.execute(sa.text(
        "SELECT j.id FROM jobs j WHERE j.device_id IS NULL AND NOT EXISTS "
        "(SELECT 1 FROM devices d WHERE d.device_model_id = j.device_model_id)")).first()
    if orphan is not None:
        raise RuntimeError(f"job {orphan[0]} tests a device model without a unit: give the "
                           "model a unit (POST /devices) before downgrading")
    op.drop_table("lot_runs")
    op.drop_index(op.f("ix_lots_job_id"), table_name="lots")
    op.drop_table("lots")

    op.execute("UPDATE jobs SET device_id = (SELECT MIN(d.id) FROM devices d WHERE "
               "d.device_model_id = jobs.device_model_id) WHERE device_id IS NULL")
    with op.batch_alter_table("jobs") as batch:
        batch.drop_index(op.f("ix_jobs_device_model_id"))
        batch.drop_constraint(op.f("fk_jobs_device_model_id_device_models"),
                              type_="foreignkey")
        batch.alter_column("device_id", existing_type=sa.Integer(), nullable=False)
        batch.drop_column("device_model_id")

    with op.batch_alter_table("devices") as batch:
        for col in _type_columns():
            col.nullable = True
            batch.add_column(col)
    for name in TYPE_COLUMNS:
        op.execute(f"UPDATE devices SET {name} = (SELECT m.{name} FROM device_models m "
                   "WHERE m.id = devices.device_model_id)")
    with op.batch_alter_table("devices") as batch:
        for col in _type_columns():
            if not col.nullable:
                batch.alter_column(col.name, existing_type=col.type, nullable=False)
        batch.drop_index(op.f("ix_devices_device_model_id"))
        batch.drop_constraint(op.f("fk_devices_device_model_id_device_models"),
                              type_="foreignkey")
        batch.drop_column("device_model_id")
    op.drop_table("device_models")
