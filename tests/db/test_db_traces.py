"""Trace chunk codec and storage, and UTC times on both databases."""

from __future__ import annotations

import struct
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_array_equal
from sqlalchemy.exc import IntegrityError

from valverig.db import tracecodec, traces
from valverig.db.models import Job, Run
from valverig.services import run_queue as runs_svc


def _chunk(n: int = 50, t0: float = 0.0) -> dict[str, np.ndarray]:
    t = t0 + np.arange(n) / 500.0
    return {"time_s": t, "angle_deg": np.sin(t).astype(np.float32),
            "torque_nm": (1000 * np.cos(t)).astype(np.float32)}


def test_codec_roundtrip_keeps_dtypes_and_values():
    ch = _chunk()
    blob = tracecodec.encode(ch)
    assert blob[:4] == b"VRTC" and struct.unpack_from("<H", blob, 4)[0] == 1
    out = tracecodec.decode(blob)
    assert list(out.channels) == list(ch) and out.n_samples == 50
    for k in ch:
        assert out.channels[k].dtype == ch[k].dtype.newbyteorder("<")
        assert_array_equal(out.channels[k], ch[k])
    # compact: the arrays plus a small header
    assert len(blob) < 50 * (8 + 4 + 4) + 64


def test_codec_forced_dtype_and_empty():
    blob = tracecodec.encode({"x": [1.0, 2.0]}, dtypes={"x": "float32"})
    assert tracecodec.decode(blob).channels["x"].dtype == np.float32
    assert tracecodec.decode(tracecodec.encode({})).channels == {}
    assert tracecodec.decode(tracecodec.encode({"x": []})).n_samples == 0


@pytest.mark.parametrize("mangle, match", [
    (lambda b: b"XXXX" + b[4:], "magic"),
    (lambda b: b[:4] + struct.pack("<H", 9) + b[6:], "version"),
    (lambda b: b[:-5] + bytes([b[-5] ^ 1]) + b[-4:], "checksum"),
    (lambda b: b[:10], "bytes"),
])
def test_codec_refuses_corrupt_blobs(mangle, match):
    with pytest.raises(tracecodec.TraceFormatError, match=match):
        tracecodec.decode(mangle(tracecodec.encode(_chunk())))


def test_codec_refuses_bad_input():
    with pytest.raises(ValueError, match="samples"):
        tracecodec.encode({"a": [1.0, 2.0], "b": [1.0]})
    with pytest.raises(ValueError, match="one-dimensional"):
        tracecodec.encode({"a": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="float32 or float64"):
        tracecodec.encode({"a": [1]}, dtypes={"a": "int16"})


@given(st.dictionaries(st.text(min_size=1, max_size=20), st.just(None), max_size=6),
       st.integers(0, 200), st.booleans())
def test_codec_roundtrip_property(names, n, single):
    rng = np.random.default_rng(n)
    ch = {k: rng.standard_normal(n).astype(np.float32 if single else np.float64) for k in names}
    ch = {k: v for k, v in ch.items() if 0 < len(k.encode()) <= 255}
    out = tracecodec.decode(tracecodec.encode(ch)).channels
    assert list(out) == list(ch)
    for k in ch:
        assert_array_equal(out[k], ch[k])


def _queued_run(session) -> Run:
    job = session.query(Job).first()
    run = runs_svc.queue(session, job_id=job.id, rig_name=None, control_rate_hz=500.0)
    session.commit()
    return run


def test_chunks_are_stored_by_run_and_seq(session):
    run = _queued_run(session)
    for seq in (0, 1, 2):
        traces.append_chunk(session, run_id=run.id, seq=seq, channels=_chunk(50, seq * 0.1))
    session.commit()
    full = traces.read_trace(session, run_id=run.id)
    assert len(full["time_s"]) == 150
    assert_array_equal(full["time_s"], np.concatenate([_chunk(50, s * 0.1)["time_s"]
                                                       for s in range(3)]))
    assert len(traces.read_trace(session, run_id=run.id, after_seq=1)["time_s"]) == 50
    with pytest.raises(IntegrityError):
        traces.append_chunk(session, run_id=run.id, seq=1, channels=_chunk())
    session.rollback()


def test_times_come_back_aware_utc(session):
    run = _queued_run(session)
    local = datetime(2025, 6, 1, 12, 0, tzinfo=timezone(timedelta(hours=2)))
    run.started_at = local
    session.commit()
    session.expire_all()
    got = session.get(Run, run.id)
    assert got.started_at == local and got.started_at.tzinfo == UTC
    assert got.started_at.hour == 10
    assert got.queued_at.tzinfo == UTC
    with pytest.raises(Exception, match="naive"):
        got.finished_at = datetime(2025, 1, 1)
        session.flush()
    session.rollback()
