"""The control worker: a nominal job through the database, the worker, CAN and the simulated
rig node in lockstep (goal: >= 5x faster than real time, 10x stretch), and the real-time loop
at 1 kHz for 60 s (goal: p99 period error < 0.3 ms; p99.9, max and overruns reported).

    .venv/bin/python bench/bench_worker.py [--realtime-s 60]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from _common import seeded_sqlite, write
from valverig.db.models import Job, Run
from valverig.db.session import transaction
from valverig.services import run_queue as runs_svc
from valverig.worker.process import Worker, WorkerOptions


def lockstep(tmp: str) -> dict:
    url, sm = seeded_sqlite(os.path.join(tmp, "lockstep.db"))
    with transaction(sm) as s:
        run_id = runs_svc.queue(s, job_id=1, rig_name="sim-1", control_rate_hz=500.0).id
    w = Worker(WorkerOptions(rig="sim-1", database_url=url, pacing="lockstep", max_runs=1,
                             cpu="auto"))
    w.open()
    t0 = time.perf_counter()
    w.serve_forever()
    wall = time.perf_counter() - t0
    with sm() as s:
        run = s.get(Run, run_id)
        assert run.status == "finished", run.abort_reason
        duration = run.snapshot["sequence"]["duration_s"]
    x = duration / wall
    return {"figure": "nominal job through DB, worker, CAN, simulated node, lockstep",
            "value": f"{wall:.2f} s for {duration:.2f} s = {x:.1f}x real time",
            "goal": ">= 5x (10x stretch)", "met": x >= 5.0, "wall_s": wall}


def realtime(tmp: str, seconds: float) -> list[dict]:
    url, sm = seeded_sqlite(os.path.join(tmp, "realtime.db"))
    with transaction(sm) as s:
        job = s.get(Job, 1)
        job.sequence = [{"type": "hold", "duration_s": seconds}]
        job.controller_overrides = {"rate_hz": 1000.0}
    with transaction(sm) as s:
        run_id = runs_svc.queue(s, job_id=1, rig_name="sim-1", control_rate_hz=1000.0).id
    w = Worker(WorkerOptions(rig="sim-1", database_url=url, pacing="realtime", max_runs=1,
                             cpu="auto"))
    w.open()
    w.serve_forever()
    with sm() as s:
        run = s.get(Run, run_id)
        st = run.loop_timing or {}
        status = run.status
    return [
        {"figure": f"real-time loop at 1 kHz for {seconds:g} s: p99 period error",
         "value": f"{st.get('error_p99_ms', float('nan')):.3f} ms ({status})",
         "goal": "< 0.3 ms", "met": st.get("error_p99_ms", 1e9) < 0.3},
        {"figure": "real-time loop: p50 / p99.9 / max period error, overruns",
         "value": f"{st.get('error_p50_ms', float('nan')):.3f} / "
                  f"{st.get('error_p999_ms', float('nan')):.3f} / "
                  f"{st.get('error_max_ms', float('nan')):.2f} ms, {st.get('overruns')} overruns",
         "goal": "reported", "met": True},
    ]


def machine_floor(seconds: float = 10.0) -> dict:
    """The same deadlines kept by a bare Python thread that does nothing but sleep: what the
    machine itself allows a real-time loop (its timer and scheduling latency)."""
    import numpy as np

    tc = 0.001
    n = int(seconds / tc)
    t0 = time.monotonic()
    starts = np.empty(n)
    for k in range(n):
        left = t0 + k * tc - time.monotonic()
        if left > 0:
            time.sleep(left)
        starts[k] = time.monotonic()
    err = np.abs(np.diff(starts) - tc) * 1e3
    return {"figure": f"this machine's floor: a bare Python sleep loop at 1 kHz for "
                      f"{seconds:g} s, right after (p50 / p99 / p99.9 period error)",
            "value": f"{np.percentile(err, 50):.3f} / {np.percentile(err, 99):.3f} / "
                     f"{np.percentile(err, 99.9):.3f} ms",
            "goal": "reported", "met": True}


def sse_latency(tmp: str, seconds: float = 15.0) -> dict:
    """Sample time to receipt by an SSE client, a real-time run served by the real app."""
    import datetime as dt
    import json
    import socket
    import threading

    import httpx
    import uvicorn

    from valverig.api.app import create_app
    from valverig.config import Settings
    from valverig.db import accounts

    url, sm = seeded_sqlite(os.path.join(tmp, "sse.db"))
    with transaction(sm) as s:
        job = s.get(Job, 1)
        job.sequence = [{"type": "hold", "duration_s": seconds}]
    with transaction(sm) as s:
        now = dt.datetime.now(dt.UTC)
        user = accounts.create_user(s, name="bench", role="viewer", password="bench-pw-123456",
                                    now=now)
        _, token = accounts.create_token(s, user=user, name="bench", role="viewer",
                                         expires_at=now + dt.timedelta(hours=1), now=now)
    with transaction(sm) as s:
        run_id = runs_svc.queue(s, job_id=1, rig_name="sim-1", control_rate_hz=500.0).id
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(Settings(database_url=url)),
                                           host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    lat: list[tuple[float, float]] = []

    def listen() -> None:
        with httpx.stream("GET", f"http://127.0.0.1:{port}/api/v1/runs/{run_id}/events",
                          headers={"Authorization": f"Bearer {token}"}, timeout=60) as r:
            event = None
            for line in r.iter_lines():
                if line.startswith("event:"):
                    event = line[6:].strip()
                elif line.startswith("data:") and event == "samples":
                    lat.append((time.time(), json.loads(line[5:])["channels"]["time_s"][-1]))
                elif line.startswith("data:") and event == "status" and \
                        json.loads(line[5:])["status"] in ("finished", "aborted", "cancelled"):
                    return

    lt = threading.Thread(target=listen, daemon=True)
    lt.start()
    w = Worker(WorkerOptions(rig="sim-1", database_url=url, pacing="realtime", max_runs=1,
                             cpu="auto"))
    w.open()
    w.serve_forever()
    lt.join(timeout=30)
    server.should_exit = True
    import numpy as np

    with sm() as s:
        t0 = (s.get(Run, run_id).loop_timing or {}).get("t0_unix_s", np.nan)
    a = np.array([got - (t0 + t) for got, t in lat[2:]]) if len(lat) > 4 else np.array([np.nan])
    return {"figure": "SSE latency, sample time to client receipt (real-time run)",
            "value": f"median {np.median(a) * 1e3:.0f} ms, p95 {np.percentile(a, 95) * 1e3:.0f} ms "
                     f"({len(a)} events)",
            "goal": "< 500 ms", "met": bool(np.percentile(a, 95) < 0.5)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--realtime-s", type=float, default=60.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [lockstep(tmp)]
        rows += realtime(tmp, args.realtime_s)
        rows.append(machine_floor())
        rows.append(sse_latency(tmp))
    write("worker", rows)


if __name__ == "__main__":
    main()
