"""Migration 0013 (issue 17): the run status ``waiting_for_operator`` (the check constraint and
a status column wide enough for it) and the prompt columns, on a database with runs in it;
its downgrade aborts a run still waiting and refuses the status again."""

from __future__ import annotations

import pytest
from alembic import command
from sqlalchemy import select, text
from sqlalchemy.exc import DataError, IntegrityError

from valverig.db import migrate
from valverig.db.models import Job
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.demo import seed
from valverig.services import run_queue


def _status(engine, run_id: int) -> tuple[str, str | None]:
    with engine.connect() as conn:
        return tuple(conn.execute(text("SELECT status, abort_reason FROM runs WHERE id = :i"),
                                  {"i": run_id}).one())


def test_0013_admits_waiting_runs_and_its_downgrade_aborts_them(empty_url):
    engine = make_engine(empty_url)
    try:
        migrate.upgrade(engine)
        factory = make_sessionmaker(engine)
        with transaction(factory) as s:
            seed(s)
            job = s.scalars(select(Job)).first()
            a, b = (run_queue.queue(s, job_id=job.id, rig_name=None,
                                    control_rate_hz=500.0).id for _ in range(2))
        command.downgrade(migrate.alembic_config(engine), "0012")
        # before 0013 the status is refused (PostgreSQL: too long for the column already),
        # the runs kept
        with pytest.raises((IntegrityError, DataError)), engine.begin() as conn:
            conn.execute(text("UPDATE runs SET status = 'waiting_for_operator' WHERE id = :i"),
                         {"i": a})
        assert _status(engine, a) == ("queued", None)
        assert migrate.upgrade(engine) == migrate.head_revision()
        with engine.begin() as conn:
            conn.execute(text("UPDATE runs SET status = 'waiting_for_operator', "
                              "prompt_message = 'Mount it', prompt_step = 2, "
                              "prompt_timeout_s = 600 WHERE id = :i"), {"i": a})
        assert _status(engine, a) == ("waiting_for_operator", None)
        assert _status(engine, b) == ("queued", None)
        with pytest.raises(IntegrityError), engine.begin() as conn:
            conn.execute(text("UPDATE runs SET status = 'exploded' WHERE id = :i"), {"i": b})
        command.downgrade(migrate.alembic_config(engine), "0012")
        assert _status(engine, a) == ("aborted", "schema downgraded while the run waited for "
                                      "the operator")
        assert _status(engine, b) == ("queued", None)
        with engine.connect() as conn:
            cols = {c[1] if engine.dialect.name == "sqlite" else c[0] for c in conn.execute(
                text("PRAGMA table_info(runs)") if engine.dialect.name == "sqlite" else
                text("SELECT column_name FROM information_schema.columns WHERE table_name = "
                     "'runs' AND table_schema = current_schema()"))}
        assert "prompt_message" not in cols and "status" in cols
        assert migrate.upgrade(engine) == migrate.head_revision()
        if engine.dialect.name == "sqlite":
            with engine.connect() as conn:
                assert conn.execute(text("PRAGMA integrity_check")).scalar() == "ok"
    finally:
        engine.dispose()
