"""A run's data over the API: trace window (min/max decimation), CSV, SSE with resumption,
the CAN log (issue 5)."""

from __future__ import annotations

import csv
import io
import json
import threading
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from valverig.db import traces
from valverig.db.session import transaction
from valverig.worker.store import RunStore

RUNS = "/api/v1/runs"


def queue_run(client) -> int:
    job = client.get("/api/v1/jobs").json()["items"][0]
    r = client.post(f"/api/v1/jobs/{job['id']}/runs")
    assert r.status_code == 202, r.text
    return r.json()["id"]


def trace(n: int, start: int = 0) -> dict[str, np.ndarray]:
    k = np.arange(start, start + n)
    return {"time_s": k / 1000.0, "angle_deg": (k % 900 / 10.0).astype(np.float32),
            "torque_nm": (1000 + 10 * np.sin(k / 50.0)).astype(np.float32)}


def store_trace(db, run_id: int, data: dict[str, np.ndarray], per_chunk: int = 100) -> None:
    n = len(data["time_s"])
    chunks = [(i, {k: v[s:s + per_chunk] for k, v in data.items()})
              for i, s in enumerate(range(0, n, per_chunk))]
    with transaction(db.sessionmaker) as s:
        traces.append_chunks(s, run_id=run_id, chunks=chunks)


def test_trace_at_full_resolution_with_units(client, viewer_client, db):
    run_id = queue_run(client)
    data = trace(1500)
    store_trace(db, run_id, data)
    r = viewer_client.get(f"{RUNS}/{run_id}/trace", params={"channels": "torque_nm"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert list(body["channels"]) == ["time_s", "torque_nm"]
    assert body["units"] == {"time_s": "s", "torque_nm": "N·m"}
    assert body["decimated"] is False and body["samples"] == 1500
    assert body["t0_s"] == 0.0 and body["t1_s"] == pytest.approx(1.499)
    assert_array_equal(np.array(body["channels"]["torque_nm"], dtype=np.float32),
                       data["torque_nm"])
    # a window
    r = viewer_client.get(f"{RUNS}/{run_id}/trace",
                          params={"t0_s": 0.25, "t1_s": 0.5, "channels": ["angle_deg"]})
    body = r.json()
    assert body["samples"] == 251 and body["t0_s"] == 0.25 and body["t1_s"] == 0.5


def test_decimation_keeps_a_one_sample_spike(client, viewer_client, db):
    run_id = queue_run(client)
    data = trace(20_000)
    data["torque_nm"][12_345] = 9_999.0
    data["angle_deg"][777] = -50.0
    store_trace(db, run_id, data)
    r = viewer_client.get(f"{RUNS}/{run_id}/trace", params={"max_points": 500})
    body = r.json()
    assert body["decimated"] is True and body["samples"] == 20_000
    ch = body["channels"]
    assert list(ch) == ["time_s", "angle_deg", "torque_nm"]
    assert all(len(v) <= 500 for v in ch.values())
    assert len({len(v) for v in ch.values()}) == 1
    assert max(ch["torque_nm"]) == 9_999.0 and min(ch["angle_deg"]) == -50.0
    i = ch["torque_nm"].index(9_999.0)
    assert abs(ch["time_s"][i] - 12.345) <= 20_000 / 250 / 1000  # within its bucket
    assert ch["time_s"] == sorted(ch["time_s"])
    assert ch["time_s"][0] == 0.0 and ch["time_s"][-1] == pytest.approx(19.999)


def test_trace_refuses_unknown_channels_and_runs(client, viewer_client, db):
    run_id = queue_run(client)
    store_trace(db, run_id, trace(100))
    r = viewer_client.get(f"{RUNS}/{run_id}/trace", params={"channels": "angle_deg,nope"})
    assert r.status_code == 422
    d = r.json()["detail"]
    assert d[0]["loc"] == ["query", "channels"]
    assert d[0]["msg"] == "unknown channel 'nope'; the trace has: time_s, angle_deg, torque_nm"
    r = viewer_client.get(f"{RUNS}/{run_id}/trace", params={"max_points": 20_001})
    assert r.status_code == 422
    r = viewer_client.get(f"{RUNS}/{run_id}/trace", params={"t0_s": 2, "t1_s": 1})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "t1_s"]
    r = viewer_client.get(f"{RUNS}/999/trace")
    assert r.status_code == 404 and "run 999 does not exist" in r.json()["detail"][0]["msg"]


def test_trace_of_a_run_without_samples_is_empty(client, viewer_client):
    run_id = queue_run(client)
    body = viewer_client.get(f"{RUNS}/{run_id}/trace").json()
    assert body == {"channels": {}, "units": {}, "decimated": False, "t0_s": None,
                    "t1_s": None, "samples": 0}
    r = viewer_client.get(f"{RUNS}/{run_id}/trace.csv")
    assert r.status_code == 404 and "has no trace yet" in r.json()["detail"][0]["msg"]


def test_csv_has_units_in_the_header_and_every_sample(client, viewer_client, db):
    run_id = queue_run(client)
    data = trace(2_345)
    data["angle_deg"][5] = np.nan
    store_trace(db, run_id, data, per_chunk=100)
    r = viewer_client.get(f"{RUNS}/{run_id}/trace.csv")
    assert r.status_code == 200
    assert r.headers["content-type"] == "text/csv; charset=utf-8"
    assert r.headers["content-disposition"] == f'attachment; filename="run-{run_id}-trace.csv"'
    rows = list(csv.reader(io.StringIO(r.text)))
    assert rows[0] == ["time_s [s]", "angle_deg [deg]", "torque_nm [N·m]"]
    assert len(rows) == 1 + 2_345
    values = np.array([[float(x) for x in row] for row in rows[1:]])
    assert_array_equal(values[:, 0], data["time_s"])
    assert_array_equal(values[:, 2].astype(np.float32), data["torque_nm"])
    assert np.isnan(values[5, 1]) and values[6, 1] == pytest.approx(0.6)


def test_can_log_404_then_200(client, viewer_client, db):
    run_id = queue_run(client)
    r = viewer_client.get(f"{RUNS}/{run_id}/can.blf")
    assert r.status_code == 404
    assert r.json()["detail"][0]["msg"] == (f"run {run_id} (queued) has no can.blf artifact: "
                                            "its worker stores it when the run ends")
    assert viewer_client.get(f"{RUNS}/999/can.blf").status_code == 404
    blob = bytes(range(256)) * 10
    RunStore(db.engine, worker_id="w1").store_artifact(run_id, "can.blf", blob,
                                                       "application/octet-stream")
    r = viewer_client.get(f"{RUNS}/{run_id}/can.blf")
    assert r.status_code == 200 and r.content == blob
    assert r.headers["content-type"] == "application/octet-stream"
    assert "attachment" in r.headers["content-disposition"]


def test_run_data_needs_a_signed_in_user(client, anon_client):
    run_id = queue_run(client)
    for path in ("trace", "trace.csv", "events", "can.blf"):
        assert anon_client.get(f"{RUNS}/{run_id}/{path}").status_code == 401, path


# -- Server-Sent Events -------------------------------------------------------------------

def sse_events(lines: Iterator[str], stop: Callable[[dict], bool]) -> list[dict]:
    """Parse events until ``stop(event)`` is true or the stream ends."""
    events: list[dict] = []
    cur: dict = {}
    for line in lines:
        if line == "":
            if cur:
                events.append(cur)
                if stop(cur):
                    return events
            cur = {}
        elif not line.startswith(":"):
            field, _, value = line.partition(":")
            cur[field] = value[1:] if value.startswith(" ") else value
    if cur:
        events.append(cur)
    return events


def samples_of(events: list[dict]) -> list[dict]:
    return [json.loads(e["data"]) | {"id": e.get("id")} for e in events
            if e.get("event") == "samples"]


@pytest.mark.timeout(60)
def test_sse_resumes_after_a_reconnect_without_gaps_or_repeats(client, viewer_client, db):
    run_id = queue_run(client)
    store = RunStore(db.engine, worker_id="w1")
    store.register_rig("sim-1")
    assert store.claim_next("sim-1").run_id == run_id
    expected = trace(2_000)
    reconnected = threading.Event()
    failures: list[BaseException] = []

    def worker() -> None:
        try:
            w = store.trace_writer(run_id, list(expected), {})
            for start in range(0, 2_000, 20):
                if start == 1_000:
                    assert reconnected.wait(30)
                w.put({k: v[start:start + 20] for k, v in expected.items()})
                threading.Event().wait(0.005)
            w.close()
            store.finish(run_id, status="finished", metrics={}, criteria_results=[],
                         verdict=None, abort_reason=None, loop_stats=None)
        except BaseException as err:
            failures.append(err)

    thread = threading.Thread(target=worker)
    thread.start()
    url = f"{RUNS}/{run_id}/events"
    with viewer_client.stream("GET", url) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        first = sse_events(r.iter_lines(), lambda e: e.get("event") == "samples")
    # the client goes away after its first batch of samples, and comes back
    assert first[0]["retry"] == "1000"
    status = [json.loads(e["data"]) for e in first if e.get("event") == "status"]
    assert status[0]["status"] == "running" and status[0]["run_id"] == run_id
    channels = next(json.loads(e["data"]) for e in first if e.get("event") == "channels")
    assert channels["units"]["torque_nm"] == "N·m"
    assert all("id" not in e for e in first if e.get("event") in ("status", "channels"))
    last_id = first[-1]["id"]
    with viewer_client.stream("GET", url, headers={"Last-Event-ID": last_id}) as r:
        reconnected.set()
        second = sse_events(r.iter_lines(), lambda e: False)  # to the end of the stream
    thread.join(30)
    assert not failures
    final = json.loads(second[-1]["data"])
    assert second[-1]["event"] == "status" and final["status"] == "finished"
    batches = samples_of(first) + samples_of(second)
    assert len(batches) >= 3
    # chunk seqs follow each other across the reconnect; ids are the last seq of a batch
    seq = -1
    for b in batches:
        assert b["seq_from"] == seq + 1 and b["id"] == str(b["seq_to"])
        seq = b["seq_to"]
    got = {k: np.concatenate([b["channels"][k] for b in batches]) for k in expected}
    assert_array_equal(got["time_s"], expected["time_s"])  # every sample exactly once
    assert_allclose(got["torque_nm"], expected["torque_nm"], rtol=1e-6)


def test_sse_of_an_ended_run_sends_everything_then_the_final_status(client, viewer_client, db):
    run_id = queue_run(client)
    store_trace(db, run_id, trace(300))
    client.post(f"{RUNS}/{run_id}/cancel")
    with viewer_client.stream("GET", f"{RUNS}/{run_id}/events",
                              headers={"Last-Event-ID": "0"}) as r:
        events = sse_events(r.iter_lines(), lambda e: False)
    kinds = [e.get("event") for e in events if "event" in e]
    assert kinds == ["channels", "samples", "status"]
    (batch,) = samples_of(events)
    assert (batch["seq_from"], batch["seq_to"], batch["id"]) == (1, 2, "2")
    assert json.loads(events[-1]["data"])["status"] == "cancelled"
    r = viewer_client.get(f"{RUNS}/{run_id}/events", headers={"Last-Event-ID": "s3"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["header", "Last-Event-ID"]
    assert viewer_client.get(f"{RUNS}/999/events").status_code == 404
