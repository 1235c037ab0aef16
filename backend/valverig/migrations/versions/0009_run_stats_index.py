"""runs: the RMS error as a generated column and the statistics' covering index

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-18

A released migration is never edited: change the schema with a new one.

``runs.torque_rms_error_pct`` is ``metrics.torque_rms_error_pct`` when that is a number, else
NULL, computed by the database (``valverig.db.json_number``): PostgreSQL stores it (GENERATED
... STORED: adding it rewrites the table once), SQLite computes it when read (VIRTUAL: SQLite
cannot add a stored column without copying the table). Nothing writes it.

``ix_runs_stats`` (queued_at, status, verdict, device_id, profile_id, job_id, rig_id,
operator, torque_rms_error_pct) holds every column ``GET /stats/runs`` aggregates, in queue
order: a period's statistics are one range of the index (PostgreSQL: an index-only scan),
never the rows with their metrics and snapshots.

``ix_runs_verdict_status`` (verdict, status) counts the archive's most common filters (the
fails, the passes of the finished runs) from an index: ``GET /runs`` answers ``total``.
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0009"
down_revision: str | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

INDEX = "ix_runs_stats"
VERDICT_INDEX = "ix_runs_verdict_status"
COLUMNS = ["queued_at", "status", "verdict", "device_id", "profile_id", "job_id", "rig_id",
           "operator", "torque_rms_error_pct"]
# frozen copies of valverig.db.json_number's SQL as of this revision
POSTGRESQL = ("ALTER TABLE runs ADD COLUMN torque_rms_error_pct DOUBLE PRECISION GENERATED "
              "ALWAYS AS (CASE WHEN json_typeof(metrics -> 'torque_rms_error_pct') = 'number' "
              "THEN (metrics ->> 'torque_rms_error_pct')::double precision END) STORED")
SQLITE = ("ALTER TABLE runs ADD COLUMN torque_rms_error_pct FLOAT GENERATED ALWAYS AS "
          "(CASE WHEN json_type(metrics, '$.torque_rms_error_pct') IN ('integer', 'real') "
          "THEN json_extract(metrics, '$.torque_rms_error_pct') END) VIRTUAL")


def upgrade() -> None:
    op.execute(POSTGRESQL if op.get_bind().dialect.name == "postgresql" else SQLITE)
    op.create_index(INDEX, "runs", COLUMNS, unique=False)
    op.create_index(VERDICT_INDEX, "runs", ["verdict", "status"], unique=False)


def downgrade() -> None:
    op.drop_index(VERDICT_INDEX, table_name="runs")
    op.drop_index(INDEX, table_name="runs")
    op.execute("ALTER TABLE runs DROP COLUMN torque_rms_error_pct")
