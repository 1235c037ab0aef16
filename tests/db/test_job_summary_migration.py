"""Migration 0007 (issue 14, item 4): jobs stored before it get their sequence summary
computed once, equal to the expansion; a sequence that no longer expands keeps a null one."""

from __future__ import annotations

import json

from alembic import command
from sqlalchemy import select, text

from valverig.db import migrate
from valverig.db.models import Job, Profile
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.demo import seed
from valverig.physics.sequence import expand, parse_sequence

TOO_BIG = [{"type": "cycles", "count": 100_000, "steps": [{"type": "hold", "duration_s": 1.0}]
            * 3}]


def test_jobs_stored_before_0007_get_their_summary_backfilled(empty_url):
    url = empty_url
    engine = make_engine(url)
    try:
        migrate.upgrade(engine)
        with transaction(make_sessionmaker(engine)) as s:
            seed(s)
        command.downgrade(migrate.alembic_config(engine), "0006")
        with engine.begin() as conn:  # as a version before 0007 stored them
            ids = list(conn.execute(text("SELECT id FROM jobs ORDER BY id")).scalars())
            assert len(ids) >= 2
            conn.execute(text("UPDATE jobs SET sequence = :s WHERE id = :i"),
                         {"s": json.dumps(TOO_BIG), "i": ids[-1]})
        assert migrate.upgrade(engine) == migrate.head_revision()
        with make_sessionmaker(engine)() as s:
            rows = s.execute(select(Job, Profile.run_deg)
                             .join(Profile, Profile.id == Job.profile_id)
                             .order_by(Job.id)).all()
        for job, run_deg in rows:
            got = (job.sequence_steps, job.sequence_segments, job.sequence_duration_s)
            if job.id == ids[-1]:
                assert got == (1, None, None)
            else:
                seq = expand(parse_sequence(job.sequence), run_deg)
                assert got == (len(job.sequence), seq.n, seq.duration_s)
    finally:
        engine.dispose()
