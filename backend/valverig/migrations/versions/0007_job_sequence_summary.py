"""jobs: the size of each job's sequence, stored with it

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-18

A released migration is never edited: change the schema with a new one.

``jobs.sequence_steps`` (steps as written, top level), ``jobs.sequence_segments`` and
``jobs.sequence_duration_s`` (the expansion's segment count and duration for the job's
profile) are computed once when a job is stored, so that listing jobs never expands their
sequences. Rows stored before this revision get them computed here, with this version's
expansion; a sequence that it refuses (one beyond the limits, which older versions did not
enforce inside ``cycles`` steps) keeps null segments and duration: such a job cannot be
queued until its sequence is replaced.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_jobs = sa.table("jobs", sa.column("id", sa.Integer()), sa.column("profile_id", sa.Integer()),
                 sa.column("sequence", sa.JSON()), sa.column("sequence_steps", sa.Integer()),
                 sa.column("sequence_segments", sa.Integer()),
                 sa.column("sequence_duration_s", sa.Float()))
_profiles = sa.table("profiles", sa.column("id", sa.Integer()), sa.column("run_deg", sa.Float()))


def _backfill(conn: sa.Connection) -> None:
    from valverig.physics.errors import SequenceError
    from valverig.physics.sequence import expand, parse_sequence

    ids = list(conn.execute(sa.select(_jobs.c.id).order_by(_jobs.c.id)).scalars())
    for job_id in ids:  # one at a time: a sequence as written can be megabytes
        sequence, run_deg = conn.execute(
            sa.select(_jobs.c.sequence, _profiles.c.run_deg)
            .join(_profiles, _profiles.c.id == _jobs.c.profile_id)
            .where(_jobs.c.id == job_id)).one()
        segments: int | None = None
        duration_s: float | None = None
        try:
            seq = expand(parse_sequence(sequence), float(run_deg))
            segments, duration_s = seq.n, seq.duration_s
        except SequenceError:
            pass  # documented above: null until the sequence is replaced
        conn.execute(sa.update(_jobs).where(_jobs.c.id == job_id).values(
            sequence_steps=len(sequence or []), sequence_segments=segments,
            sequence_duration_s=duration_s))


def upgrade() -> None:
    # ADD COLUMN only (no table copy on SQLite, whose runs and campaigns refer to jobs)
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("sequence_steps", sa.Integer(), server_default="0",
                                   nullable=False))
        batch.add_column(sa.Column("sequence_segments", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("sequence_duration_s", sa.Float(), nullable=True))
    _backfill(op.get_bind())


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("sequence_duration_s")
        batch.drop_column("sequence_segments")
        batch.drop_column("sequence_steps")
