"""API benchmarks (a script, not a test): the run archive with 10,000 runs, and a
10,000-point profile, on SQLite and PostgreSQL.

    .venv/bin/python bench/bench_api.py [--runs 10000] [--requests 300] [--sqlite-only]

Goals (DESIGN.md sec. 6): GET /runs filtered and paged, p95 < 50 ms; create and read back a
10,000-point profile < 200 ms. Requests go through the whole ASGI app (routing, validation,
database, serialisation) in-process with httpx, without a network hop. Prints a table and
writes bench/results/api.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import insert, select, text
from sqlalchemy.engine import make_url

from valverig.api.app import create_app
from valverig.auth.passwords import hash_password
from valverig.config import Settings
from valverig.db import accounts, migrate
from valverig.db.models import Job, Run, User, utcnow
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.demo import seed
from valverig.services import run_queue as runs_svc

RESULTS = Path(__file__).resolve().parent / "results" / "api.json"
PG_URL = os.environ.get("VALVERIG_TEST_POSTGRES_URL",
                        "postgresql+psycopg://postgres@127.0.0.1:5432/test")
LIST_GOAL_MS = 50.0
PROFILE_GOAL_MS = 200.0


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


def bench_token(url: str) -> str:
    """A bearer token of an admin made for the bench, straight in the database (every
    endpoint but sign-in and /health needs credentials)."""
    factory = make_sessionmaker(make_engine(url))
    now = utcnow()
    with transaction(factory) as s:
        # no one signs in with it: a hash of a random secret
        user = User(name=f"bench-{uuid.uuid4().hex[:8]}", role="admin",
                    password_hash=hash_password(uuid.uuid4().hex),
                    created_at=now, updated_at=now)
        s.add(user)
        s.flush()
        _, token = accounts.create_token(s, user=user, name="bench", role="admin", now=now,
                                         expires_at=now + timedelta(hours=2))
    return token


def _client(app: Any, token: str) -> TestClient:
    return TestClient(app, headers={"Authorization": f"Bearer {token}"})


def fill_archive(url: str, n_runs: int) -> str:
    """The archive of ``n_runs`` runs; returns the bench's token."""
    engine = make_engine(url)
    migrate.upgrade(engine)
    factory = make_sessionmaker(engine)
    with transaction(factory) as s:
        seed(s)
    token = bench_token(url)
    app_client = _client(create_app(Settings(database_url=url)), token)
    for name in ("rig-2", "rig-3"):
        r = app_client.put(f"/api/v1/rigs/{name}", json={})
        assert r.status_code in (200, 201), r.text
    with transaction(factory) as s:
        job = s.scalar(select(Job))
        template = runs_svc.queue(s, job_id=job.id, rig_name="sim-1", control_rate_hz=500.0)
        snapshot = template.snapshot
        rig_ids = [r for (r,) in s.execute(text("SELECT id FROM rigs ORDER BY id"))]
        base = {c: getattr(template, c) for c in ("job_id", "profile_id", "device_id",
                                                   "strategy", "software_version",
                                                   "expected_duration_s")}
    rng = np.random.default_rng(1)
    t0 = datetime(2025, 1, 1, tzinfo=UTC)
    statuses = rng.choice(["finished", "aborted", "cancelled", "queued"], n_runs,
                          p=[0.85, 0.07, 0.05, 0.03])
    verdicts = rng.choice(["pass", "marginal", "fail"], n_runs, p=[0.8, 0.1, 0.1])
    metrics = {"torque_rms_error_nm": 60.0, "torque_rms_error_pct": 1.2,
               "torque_peak_error_pct": 5.0, "stroke_times_s": [11.0, 11.0],
               "final_position_error_deg": 0.1, "overshoot_deg": 0.1,
               "peak_pressure_bar": 180.0, "stable": True}
    rows: list[dict[str, Any]] = []
    for i in range(n_runs - 1):
        st = str(statuses[i])
        q = t0 + timedelta(minutes=30 * i)
        finished = st == "finished"
        rows.append({**base, "rig_id": int(rig_ids[i % len(rig_ids)]), "status": st,
                     "verdict": str(verdicts[i]) if finished else None,
                     "queued_at": q, "started_at": q + timedelta(seconds=5) if st != "queued"
                     else None, "finished_at": q + timedelta(seconds=35) if st != "queued"
                     else None, "metrics": metrics if finished else None,
                     "criteria_results": [] if finished else None, "snapshot": snapshot,
                     "cancel_requested": False})
    with engine.begin() as conn:
        for k in range(0, len(rows), 1000):
            conn.execute(insert(Run), rows[k : k + 1000])
        # fresh planner statistics, as a long-lived archive has
        conn.execute(text("ANALYZE"))
    engine.dispose()
    return token


def bench_list(client: TestClient, n_requests: int) -> dict[str, Any]:
    rng = np.random.default_rng(2)
    queries = [
        lambda: {"status": "finished", "verdict": "pass", "limit": 50,
                 "offset": int(rng.integers(0, 5000))},
        lambda: {"rig": "sim-1", "sort": "-queued_at", "limit": 50,
                 "offset": int(rng.integers(0, 3000))},
        lambda: {"since": "2025-03-01T00:00:00+00:00", "until": "2025-06-01T00:00:00+00:00",
                 "limit": 50},
        lambda: {"verdict": "fail", "job": 1, "sort": "-finished_at", "limit": 50},
        lambda: {"limit": 50, "offset": int(rng.integers(0, 9900))},
        lambda: {"status": "queued,aborted", "device": 1, "limit": 100},
    ]
    for q in queries:  # warm caches and the connection pool
        client.get("/api/v1/runs", params=q())
    times: list[float] = []
    total = None
    for i in range(n_requests):
        params = queries[i % len(queries)]()
        t = time.perf_counter()
        r = client.get("/api/v1/runs", params=params)
        times.append((time.perf_counter() - t) * 1000)
        assert r.status_code == 200, r.text
        if i == 4:
            total = r.json()["total"]
    return {"requests": n_requests, "p50_ms": _pct(times, 50), "p95_ms": _pct(times, 95),
            "p99_ms": _pct(times, 99), "max_ms": max(times), "archive_total": total,
            "goal_p95_ms": LIST_GOAL_MS, "ok": _pct(times, 95) < LIST_GOAL_MS}


def bench_profile(client: TestClient, reps: int = 10) -> dict[str, Any]:
    n = 10_000
    a = np.linspace(0.0, 90.0, n)
    body = {"name": "", "opening": {"angle_deg": a.tolist(),
                                    "torque_nm": (3000 + 1000 * np.cos(a / 30)).tolist()},
            "closing": {"angle_deg": a.tolist(),
                        "torque_nm": (2800 + 900 * np.cos(a / 30)).tolist()}}
    create, read, both = [], [], []
    for i in range(reps + 1):
        body["name"] = f"bench-10k-{uuid.uuid4().hex[:8]}"
        t = time.perf_counter()
        r = client.post("/api/v1/profiles", json=body)
        t1 = time.perf_counter()
        assert r.status_code == 201, r.text[:300]
        g = client.get(f"/api/v1/profiles/{r.json()['id']}")
        t2 = time.perf_counter()
        assert g.json()["opening"]["torque_nm"] == body["opening"]["torque_nm"]
        if i == 0:
            continue  # warm-up
        create.append((t1 - t) * 1000)
        read.append((t2 - t1) * 1000)
        both.append((t2 - t) * 1000)
    return {"points": n, "reps": reps, "create_median_ms": statistics.median(create),
            "read_median_ms": statistics.median(read),
            "create_and_read_median_ms": statistics.median(both),
            "create_and_read_max_ms": max(both), "goal_ms": PROFILE_GOAL_MS,
            "ok": statistics.median(both) < PROFILE_GOAL_MS}


def run_backend(kind: str, url: str, n_runs: int, n_requests: int) -> dict[str, Any]:
    t = time.perf_counter()
    token = fill_archive(url, n_runs)
    fill_s = time.perf_counter() - t
    app = create_app(Settings(database_url=url))
    with _client(app, token) as client:
        listing = bench_list(client, n_requests)
        profile = bench_profile(client)
    return {"backend": kind, "runs": n_runs, "fill_s": fill_s, "list": listing,
            "profile": profile}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--requests", type=int, default=300)
    ap.add_argument("--sqlite-only", action="store_true")
    args = ap.parse_args()
    results: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        results.append(run_backend("sqlite", f"sqlite:///{tmp}/bench.db", args.runs,
                                   args.requests))
    if not args.sqlite_only:
        schema = f"vr_bench_{uuid.uuid4().hex[:8]}"
        admin = make_engine(PG_URL, connect_args={"connect_timeout": 3})
        try:
            with admin.begin() as conn:
                conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        except Exception as err:  # no server: report it and go on with what we have
            print(f"PostgreSQL not reachable ({type(err).__name__}); skipped", file=sys.stderr)
        else:
            url = make_url(PG_URL).update_query_dict({"options": f"-csearch_path={schema}"})
            try:
                results.append(run_backend("postgresql", url.render_as_string(False),
                                           args.runs, args.requests))
            finally:
                with admin.begin() as conn:
                    conn.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        admin.dispose()
    print(f"{'backend':<11} {'runs':>6} {'GET /runs p50':>13} {'p95':>8} {'p99':>8} "
          f"{'max':>8}  {'10k profile create+read (median / max)':>40}")
    for r in results:
        li, pr = r["list"], r["profile"]
        print(f"{r['backend']:<11} {r['runs']:>6} {li['p50_ms']:>10.1f} ms {li['p95_ms']:>5.1f} ms "
              f"{li['p99_ms']:>5.1f} ms {li['max_ms']:>5.1f} ms  "
              f"{pr['create_and_read_median_ms']:>24.1f} ms / {pr['create_and_read_max_ms']:.1f} ms"
              f"  {'OK' if li['ok'] and pr['ok'] else 'MISSED'}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "benchmark": "api", "when": datetime.now(UTC).isoformat(),
        "python": platform.python_version(), "machine": platform.machine(),
        "cpus": os.cpu_count(), "results": results,
    }, indent=2) + "\n")
    print(f"written {RESULTS}")
    return 0 if all(r["list"]["ok"] and r["profile"]["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
