"""The trace writer: chunks of <= 0.1 s with contiguous seq at 1 kHz x 16 channels, never
blocking put() on a slow database, durable and readable while the run runs (issue 5)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from sqlalchemy import event, select
from sqlalchemy.exc import OperationalError

from valverig.db import rundata, traces
from valverig.db.models import Job, Run, RunTraceChunk
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.services import run_queue as runs_svc
from valverig.worker.store import RunStore
from valverig.worker.tracewriter import TraceWriteError, TraceWriter

RATE_HZ = 1000
CHANNELS = ["time_s", "setpoint_deg", "angle_deg", "torque_ref_nm", "torque_nm",
            "pressure_ref_bar", "pressure_bar", "pressure_cap_bar", "pressure_annulus_bar",
            "supply_pressure_bar", "valve_command", "flow_lpm", "temperature_c", "aux_1",
            "aux_2", "aux_3"]


def signals(n: int, start: int = 0) -> dict[str, np.ndarray]:
    k = np.arange(start, start + n)
    out = {"time_s": k / RATE_HZ}
    for j, c in enumerate(CHANNELS[1:], start=1):
        out[c] = np.sin(k / 100.0 + j).astype(np.float32) * j
    return out


def put_blocks(writer: TraceWriter, n: int, block: int) -> float:
    """Put ``n`` samples in blocks of ``block``; the longest put() in seconds."""
    worst = 0.0
    for start in range(0, n, block):
        b = signals(min(block, n - start), start)
        t = time.perf_counter()
        writer.put(b)
        worst = max(worst, time.perf_counter() - t)
    return worst


@pytest.fixture()
def run_id(db) -> int:
    with transaction(db.sessionmaker) as s:
        job = s.scalars(select(Job)).first()
        return runs_svc.queue(s, job_id=job.id, rig_name=None, control_rate_hz=500.0).id


def stored_chunks(db, run_id: int) -> list[RunTraceChunk]:
    with db.sessionmaker() as s:
        return list(s.scalars(select(RunTraceChunk).where(RunTraceChunk.run_id == run_id)
                              .order_by(RunTraceChunk.seq)))


def test_chunks_are_contiguous_and_at_most_a_tenth_of_a_second(db, run_id):
    writer = TraceWriter(db.sessionmaker, run_id, CHANNELS)
    put_blocks(writer, 3 * RATE_HZ, block=7)  # blocks that do not align with chunks
    writer.close()
    assert writer.samples_written == 3000 and writer.error is None
    chunks = stored_chunks(db, run_id)
    assert [c.seq for c in chunks] == list(range(len(chunks)))
    assert 30 <= len(chunks) <= 31
    for c in chunks:
        assert c.t1_s - c.t0_s < 0.1
    assert sum(c.n_samples for c in chunks) == 3000
    with db.sessionmaker() as s:
        full = traces.read_trace(s, run_id=run_id)
    expected = signals(3000)
    assert list(full) == CHANNELS
    for c in CHANNELS:
        assert_array_equal(full[c], expected[c])
        assert full[c].dtype == expected[c].dtype


def test_a_slow_database_never_blocks_put_and_is_written_in_batches(db, run_id):
    engine = make_engine(db.url)
    gate = threading.Event()
    inserts: list[int] = []

    @event.listens_for(engine, "before_cursor_execute")
    def _slow(conn, cursor, statement, parameters, context, executemany):
        if statement.startswith("INSERT INTO run_trace_chunks"):
            gate.wait(30)  # the database hangs until the test lets it go
            inserts.append(1)

    try:
        writer = TraceWriter(make_sessionmaker(engine), run_id, CHANNELS)
        worst = put_blocks(writer, 2 * RATE_HZ, block=10)
        # every put() returned while the database was stuck
        assert writer.samples_written == 0 and writer.backlog_samples == 2000
        assert worst < 0.5
        gate.set()
        writer.close()
    finally:
        gate.set()
        engine.dispose()
    chunks = stored_chunks(db, run_id)
    assert [c.seq for c in chunks] == list(range(20))
    assert sum(c.n_samples for c in chunks) == 2000
    # what piled up was written in a few transactions, not one per chunk
    assert len(inserts) < 10


def test_readers_see_the_trace_while_it_is_written(db, run_id):
    writer = TraceWriter(db.sessionmaker, run_id, CHANNELS, flush_after_s=0.1)
    put_blocks(writer, 450, block=50)
    deadline = time.monotonic() + 10
    while writer.samples_written < 450 and time.monotonic() < deadline:
        time.sleep(0.02)
    # a short, not-yet-full last chunk is flushed too, after flush_after_s
    assert writer.samples_written == 450
    with db.sessionmaker() as s:
        seen = rundata.read_window(s, run_id, channels=["time_s", "angle_deg"])
    assert len(seen["time_s"]) == 450
    put_blocks_from = signals(100, 450)
    writer.put(put_blocks_from)
    writer.close()
    assert writer.samples_written == 550
    assert [c.seq for c in stored_chunks(db, run_id)] == list(range(6))


def test_malformed_blocks_are_refused_in_the_callers_thread(db, run_id):
    writer = TraceWriter(db.sessionmaker, run_id, ["time_s", "angle_deg"])
    with pytest.raises(ValueError, match=r"missing \['angle_deg'\]"):
        writer.put({"time_s": np.arange(3.0)})
    with pytest.raises(ValueError, match="has 2 samples"):
        writer.put({"time_s": np.arange(3.0), "angle_deg": np.zeros(2)})
    with pytest.raises(ValueError, match="strictly increasing"):
        writer.put({"time_s": np.array([0.0, 0.0]), "angle_deg": np.zeros(2)})
    writer.put({"time_s": np.array([0.0, 0.001]), "angle_deg": np.zeros(2)})
    with pytest.raises(ValueError, match="increase across blocks"):
        writer.put({"time_s": np.array([0.001]), "angle_deg": np.zeros(1)})
    writer.close()
    with pytest.raises(RuntimeError, match="closed"):
        writer.put({"time_s": np.array([1.0]), "angle_deg": np.zeros(1)})
    with pytest.raises(ValueError, match="time_s"):
        TraceWriter(db.sessionmaker, run_id, ["angle_deg"])


def test_a_failed_write_makes_close_raise(db, run_id):
    with transaction(db.sessionmaker) as s:
        traces.append_chunk(s, run_id=run_id, seq=0, channels=signals(10))
    writer = TraceWriter(db.sessionmaker, run_id, CHANNELS, first_seq=0)  # seq 0 is taken
    put_blocks(writer, 50, block=50)
    with pytest.raises(TraceWriteError, match="IntegrityError"):
        writer.close()
    assert writer.error is not None


def test_a_transient_database_error_is_retried_without_duplicates(db, run_id):
    engine = make_engine(db.url)
    failures = [2]

    @event.listens_for(engine, "after_cursor_execute")
    def _flaky(conn, cursor, statement, parameters, context, executemany):
        # the connection fails under the insert: the transaction is lost, the samples not
        if statement.startswith("INSERT INTO run_trace_chunks") and failures[0]:
            failures[0] -= 1
            raise OperationalError(statement, parameters, RuntimeError("connection lost"))

    try:
        writer = TraceWriter(make_sessionmaker(engine), run_id, CHANNELS)
        put_blocks(writer, 500, block=100)
        writer.close()
    finally:
        engine.dispose()
    assert failures == [0]
    chunks = stored_chunks(db, run_id)
    assert [c.seq for c in chunks] == list(range(5))
    assert sum(c.n_samples for c in chunks) == 500


def test_store_records_channels_and_units_and_resumes_after_stored_chunks(db, run_id):
    store = RunStore(db.engine, worker_id="w1")
    store.register_rig("sim-1")
    assert store.claim_next("sim-1").run_id == run_id
    w = store.trace_writer(run_id, ["time_s", "angle_deg", "torque_nm", "valve_command"],
                           {"valve_command": "1"})
    w.put({"time_s": np.arange(150) / 1000, "angle_deg": np.zeros(150),
           "torque_nm": np.ones(150), "valve_command": np.zeros(150)})
    w.close()
    with db.sessionmaker() as s:
        run = s.get(Run, run_id)
        assert run.trace_channels == ["time_s", "angle_deg", "torque_nm", "valve_command"]
        assert run.trace_units == {"time_s": "s", "angle_deg": "deg", "torque_nm": "N·m",
                                   "valve_command": "1"}
    # a writer made again (a reconnecting worker) continues the numbering
    w2 = store.trace_writer(run_id, ["time_s", "angle_deg", "torque_nm", "valve_command"], {})
    w2.put({"time_s": 1 + np.arange(10) / 1000, "angle_deg": np.zeros(10),
            "torque_nm": np.ones(10), "valve_command": np.zeros(10)})
    w2.close()
    assert [c.seq for c in stored_chunks(db, run_id)] == [0, 1, 2]
    other = RunStore(db.engine, worker_id="w2")
    with pytest.raises(Exception, match="no longer holds it"):
        other.trace_writer(run_id, ["time_s"], {})
