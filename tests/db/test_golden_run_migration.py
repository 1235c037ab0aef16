"""Migration 0012 (issue 17, item 5): ``jobs.golden_run_id`` on a database that already
holds jobs and runs, both ways, on SQLite and PostgreSQL: the jobs keep every field, the
key refuses a run that does not exist, and a downgrade with a golden run set drops it."""

from __future__ import annotations

import pytest
from alembic import command
from sqlalchemy import inspect, select, text, update
from sqlalchemy.exc import IntegrityError

from valverig.db import migrate
from valverig.db.models import Job, Run
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.demo import seed
from valverig.services.run_queue import queue


def _columns(engine, table: str) -> set[str]:
    return {c["name"] for c in inspect(engine).get_columns(table)}


def test_0012_adds_and_drops_the_golden_run_of_jobs_with_runs_stored(empty_url):
    engine = make_engine(empty_url)
    try:
        # the data is made at head (the ORM is today's), then the schema goes back before
        # 0012 and forth again
        migrate.upgrade(engine)
        assert "golden_run_id" in _columns(engine, "jobs")
        factory = make_sessionmaker(engine)
        with transaction(factory) as s:
            seed(s)
        with transaction(factory) as s:
            job_id = s.scalar(select(Job.id).order_by(Job.id))
            run = queue(s, job_id=job_id, rig_name="sim-1", control_rate_hz=500.0)
            run_id = run.id
        with transaction(factory) as s:
            s.execute(update(Job).where(Job.id == job_id).values(golden_run_id=run_id))
        with factory() as s:
            assert s.get(Job, job_id).golden_run_id == run_id
        # the key holds: no golden run that is not a run
        with pytest.raises(IntegrityError), transaction(factory) as s:
            s.execute(update(Job).where(Job.id == job_id).values(golden_run_id=run_id + 999))
        # a run is the golden run of one job at most
        with transaction(factory) as s:
            other = s.scalar(select(Job.id).where(Job.id != job_id).order_by(Job.id))
        if other is not None:
            with pytest.raises(IntegrityError), transaction(factory) as s:
                s.execute(update(Job).where(Job.id == other).values(golden_run_id=run_id))
        with engine.connect() as conn:
            before = conn.execute(text("SELECT id, name, revision FROM jobs ORDER BY id")).all()
        command.downgrade(migrate.alembic_config(engine), "0011")
        assert "golden_run_id" not in _columns(engine, "jobs")
        with engine.connect() as conn:
            assert conn.execute(text("SELECT id, name, revision FROM jobs ORDER BY id")
                                ).all() == before
            assert conn.execute(text("SELECT count(*) FROM runs")).scalar() == 1
        assert migrate.upgrade(engine) == migrate.head_revision()
        with factory() as s:
            assert s.get(Job, job_id).golden_run_id is None
            assert s.get(Run, run_id).job_id == job_id
    finally:
        engine.dispose()
