"""The trace CSV leaves out a channel the rig did not measure (issue 19, item 1): strategy B
has no supply pressure of its own, and its ``supply_pressure_bar`` was a column of "nan" in
every row. A single lost sample of a measured channel stays ``nan`` in its row."""

from __future__ import annotations

import csv
import io

import numpy as np

from valverig.db import traces
from valverig.db.session import transaction
from valverig.reports import trace_csv


def _store(db, run_id: int, data: dict[str, np.ndarray], per_chunk: int = 100) -> None:
    n = len(data["time_s"])
    chunks = [(i, {k: v[s:s + per_chunk] for k, v in data.items()})
              for i, s in enumerate(range(0, n, per_chunk))]
    with transaction(db.sessionmaker) as s:
        traces.append_chunks(s, run_id=run_id, chunks=chunks)


def test_csv_omits_a_channel_without_any_measured_value(client, viewer_client, db):
    job = client.get("/api/v1/jobs").json()["items"][0]
    run_id = client.post(f"/api/v1/jobs/{job['id']}/runs").json()["id"]
    n = 450
    angle = np.linspace(0, 90, n).astype(np.float32)
    angle[7] = np.nan  # one lost sample: kept as nan
    _store(db, run_id, {"time_s": np.arange(n) / 500.0, "angle_deg": angle,
                        "supply_pressure_bar": np.full(n, np.nan, dtype=np.float32),
                        "pressure_bar": np.full(n, 120.0, dtype=np.float32)})
    r = viewer_client.get(f"/api/v1/runs/{run_id}/trace.csv")
    assert r.status_code == 200, r.text
    rows = list(csv.reader(io.StringIO(r.text)))
    assert rows[0] == ["time_s [s]", "angle_deg [deg]", "pressure_bar [bar]"]
    assert len(rows) == n + 1
    assert rows[8][1] == "nan" and rows[9][1] != "nan"
    assert not any(row[2] == "nan" for row in rows[1:])
    # the plotting window still has every channel (the CSV alone leaves it out)
    w = viewer_client.get(f"/api/v1/runs/{run_id}/trace", params={"max_points": 10}).json()
    assert "supply_pressure_bar" in w["channels"]


def test_measured_keeps_the_order_and_the_time():
    blocks = [{"time_s": np.array([np.nan]), "a": np.array([np.nan]), "b": np.array([1.0])},
              {"time_s": np.array([0.1]), "a": np.array([2.0]), "b": np.array([np.nan]),
               "c": np.array([np.nan])}]
    assert trace_csv.measured(["time_s", "c", "b", "a"], blocks) == ["time_s", "b", "a"]
    assert trace_csv.measured(["time_s", "a"], []) == ["time_s"]
