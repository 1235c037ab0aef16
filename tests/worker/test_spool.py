"""The trace spool and the writer's failures (issue 9): a database outage longer than the
memory buffer lasts goes to a local spool file and is written back in order; a full disk
(ENOSPC, injected through /dev/full) or a database that refuses the data ends the run with a
clear reason and the safe state commanded, never a hang."""

from __future__ import annotations

import io
import threading
import time

import can
import pytest
from sqlalchemy import event, select, text
from sqlalchemy.exc import OperationalError
from test_tracewriter import CHANNELS, put_blocks, signals, stored_chunks

from helpers.fakes import MemorySink, SimRig
from helpers.waiting import wait_for
from valverig.bus.codec import Codec, Command, Mode
from valverig.db import traces
from valverig.db.models import Job, Run
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.physics import RunSpec
from valverig.physics.sequence import Hold
from valverig.services import run_queue as runs_svc
from valverig.worker.process import Worker, WorkerOptions
from valverig.worker.tracewriter import TraceWriteError, TraceWriter


@pytest.fixture()
def run_id(db) -> int:
    with transaction(db.sessionmaker) as s:
        job = s.scalars(select(Job)).first()
        return runs_svc.queue(s, job_id=job.id, rig_name=None, control_rate_hz=500.0).id


class Outage:
    """An engine on the test database whose statements fail while ``down`` is set, as when
    the server is unreachable."""

    def __init__(self, url: str) -> None:
        self.engine = make_engine(url)
        self.down = threading.Event()
        self.down.set()
        self.refused = 0

        @event.listens_for(self.engine, "before_cursor_execute")
        def _away(conn, cursor, statement, parameters, context, executemany):
            if self.down.is_set():
                self.refused += 1
                raise OperationalError(statement, parameters, RuntimeError("server closed the "
                                                                           "connection"))




def test_a_long_outage_goes_to_the_spool_and_is_written_back_in_order(db, run_id, tmp_path):
    out = Outage(db.url)
    spool = tmp_path / "spool" / "run.spool"
    try:
        w = TraceWriter(make_sessionmaker(out.engine), run_id, CHANNELS, max_memory_samples=1000,
                        spool_path=spool)
        w.put(signals(100))
        wait_for(lambda: out.refused > 0, 10, "the first write to fail")
        for start in range(100, 6000, 100):  # 6 s at 1 kHz, six times the memory
            w.put(signals(100, start))
        wait_for(lambda: w._spooled >= 4000, 10, "the spool to fill")
        assert spool.stat().st_size > 4000 * len(CHANNELS) * 4  # really on disk
        assert w.error is None and w.samples_written == 0
        out.down.clear()  # the database is back
        w.close(timeout=30)
    finally:
        out.engine.dispose()
    assert out.refused > 0
    chunks = stored_chunks(db, run_id)
    assert [c.seq for c in chunks] == list(range(len(chunks)))
    with db.sessionmaker() as s:
        tr = traces.read_trace(s, run_id=run_id)["time_s"]
    assert len(tr) == 6000
    assert (abs(tr - [k / 1000 for k in range(6000)]) < 1e-12).all()  # no gap, no repeat
    assert not spool.exists()  # removed once written


def test_a_full_spool_disk_stops_the_trace_with_a_clear_error(db, run_id, tmp_path):
    out = Outage(db.url)
    spool = tmp_path / "run.spool"
    spool.symlink_to("/dev/full")  # every write: ENOSPC
    try:
        w = TraceWriter(make_sessionmaker(out.engine), run_id, CHANNELS, max_memory_samples=500,
                        spool_path=spool)
        put_blocks(w, 2000, block=100)
        wait_for(lambda: w.error is not None, 10, "the writer to give up")
        assert isinstance(w.error, TraceWriteError)
        assert "spool" in str(w.error) and "No space left" in str(w.error)
        t = time.monotonic()
        with pytest.raises(TraceWriteError, match="No space left"):
            w.close(timeout=5)
        assert time.monotonic() - t < 3  # no hang
    finally:
        out.engine.dispose()


@pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)
def test_a_full_disk_mid_run_aborts_with_the_safe_state_commanded(db, run_id, tmp_path):
    """The run loop sees the writer's failure at the next block and aborts at once."""
    out = Outage(db.url)
    spool = tmp_path / "run.spool"
    spool.symlink_to("/dev/full")

    class Sink(MemorySink):
        def trace_writer(self, run_id, channels, units):
            self.writer = TraceWriter(make_sessionmaker(out.engine), run_id, channels,
                                      max_memory_samples=300, spool_path=spool)
            return self.writer

    rig = SimRig("t-spool-enospc")
    try:
        sink = Sink()
        t = time.monotonic()
        res = rig.run(run_id, RunSpec(sequence=[Hold(duration_s=120.0)]), sink)
        wall = time.monotonic() - t
    finally:
        rig.close()
        out.engine.dispose()
    assert res.status == "aborted"
    assert res.abort_reason.startswith("trace not stored") and "No space left" in \
        res.abort_reason
    assert res.samples < 5000  # stopped within a few blocks of the failure, not at the end
    assert wall < 60
    safe = [m.timestamp for m in can.BLFReader(io.BytesIO(sink.artifacts["can.blf"]))
            if isinstance(f := Codec().decode(m), Command) and f.mode == Mode.SAFE]
    assert safe, "the safe state was not commanded"


def test_a_database_refusing_the_trace_aborts_the_run_honestly(db, tmp_path):
    """The database refuses the trace's rows (a trigger, as a full tablespace or a revoked
    grant would): the run ends aborted with the database's words, the rig safe, the worker
    free for the next run."""
    if db.kind == "postgresql":
        ddl = ["CREATE FUNCTION refuse_trace() RETURNS trigger AS $$ BEGIN RAISE EXCEPTION "
               "'could not extend file: No space left on device'; END $$ LANGUAGE plpgsql",
               "CREATE TRIGGER refuse_trace BEFORE INSERT ON run_trace_chunks FOR EACH ROW "
               "EXECUTE FUNCTION refuse_trace()"]
        undo = ["DROP TRIGGER refuse_trace ON run_trace_chunks", "DROP FUNCTION refuse_trace()"]
    else:
        ddl = ["CREATE TRIGGER refuse_trace BEFORE INSERT ON run_trace_chunks BEGIN SELECT "
               "RAISE(ABORT, 'could not extend file: No space left on device'); END"]
        undo = ["DROP TRIGGER refuse_trace"]
    with transaction(db.sessionmaker) as s:
        job = s.scalars(select(Job)).first()
        run_id = runs_svc.queue(s, job_id=job.id, rig_name="sim-1", control_rate_hz=500.0).id
    with db.engine.begin() as conn:
        for q in ddl:
            conn.execute(text(q))
    try:
        w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="lockstep",
                                 max_runs=1, spool_dir=str(tmp_path)))
        w.open()
        t = time.monotonic()
        th = threading.Thread(target=w.serve_forever, daemon=True)
        th.start()
        th.join(120)
        assert not th.is_alive(), "the worker hangs"
        wall = time.monotonic() - t
    finally:
        with db.engine.begin() as conn:
            for q in undo:
                conn.execute(text(q))
    with db.sessionmaker() as s:
        run = s.get(Run, run_id)
        assert run.status == "aborted"
        assert run.abort_reason.startswith("trace not stored") and \
            "No space left on device" in run.abort_reason
        assert run.finished_at is not None
    assert wall < 100
    assert w.executor.safe_command_at is not None
