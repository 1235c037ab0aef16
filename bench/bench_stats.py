"""Manager statistics and the archive over a generated archive (a script, not a test):
``GET /stats/runs`` and ``GET /runs`` with 1,000,000 runs on PostgreSQL and 100,000 on
SQLite.

    .venv/bin/python bench/bench_stats.py [--pg-runs 1000000] [--sqlite-runs 100000]
                                          [--requests 60] [--sqlite-only | --pg-only]

Goals (DESIGN.md sec. 6, issue 19): ``GET /stats/runs`` p95 < 200 ms, aggregated in the
database; the archive list (filtered and paged) p95 < 50 ms, at those sizes. Requests go
through the whole ASGI app in-process (httpx, no network hop): routing, validation, the
database, serialisation.

The archive: 240 devices of 12 models, 20 profiles of 2 versions, 600 jobs, 8 rigs, 25
operators, runs spread evenly over 4 years up to now (about 685 a day at 1,000,000); 90 %
finished (pass 78 %, marginal 12 %, fail 7 %, no criteria 3 %), 6 % aborted (half with partial
metrics), 3.5 % cancelled, the rest queued or running in the last day. Every run has the
real metrics layout (about 1.4 kB of JSON) and criteria results; the snapshot is the real
one (about 15 kB) on SQLite, where the row layout decides what a read touches, and a
shortened one (about 2 kB) on PostgreSQL, which stores it out of line (TOAST) and never
reads it for either query. PostgreSQL runs in its own schema (created here, dropped after);
its planner statistics and visibility map are made fresh (VACUUM ANALYZE), as autovacuum
keeps them in a long-lived archive.

Prints a table and writes bench/results/stats.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import Engine, select, text
from sqlalchemy.engine import make_url

from _common import machine
from valverig.api.app import create_app
from valverig.config import Settings
from valverig.db import migrate
from valverig.db.devices import serial_key
from valverig.db.models import Device, DeviceModel, Job, Profile, Rig, utcnow
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.demo import seed
from valverig.services import run_queue as runs_svc

RESULTS = Path(__file__).resolve().parent / "results" / "stats.json"
PG_URL = os.environ.get("VALVERIG_TEST_POSTGRES_URL",
                        "postgresql+psycopg://postgres@127.0.0.1:5432/test")
STATS_GOAL_MS = 200.0
LIST_GOAL_MS = 50.0
N_DEVICES, N_MODELS, N_PROFILES, N_JOBS, N_RIGS, N_OPERATORS = 240, 12, 20, 600, 8, 25
SPAN_DAYS = 4 * 365
RUN_COLUMNS = ("job_id", "profile_id", "device_id", "rig_id", "status", "verdict", "strategy",
               "cancel_requested", "queued_at", "started_at", "finished_at", "operator",
               "software_version", "expected_duration_s", "metrics", "criteria_results",
               "abort_reason", "snapshot")


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


# --- the archive --------------------------------------------------------------------------

def _references(engine: Engine) -> tuple[list[tuple[int, int, int, str]], list[int], str]:
    """Devices, profiles, jobs, rigs of the generated archive: (job id, profile id, device id,
    strategy) per job, the rig ids, and a real snapshot (JSON text)."""
    factory = make_sessionmaker(engine)
    with transaction(factory) as s:
        seed(s)
    with transaction(factory) as s:
        demo_job = s.scalar(select(Job).order_by(Job.id))
        snapshot = runs_svc.queue(s, job_id=demo_job.id, rig_name="sim-1",
                                  control_rate_hz=500.0).snapshot
        s.rollback()
    now = utcnow()
    with transaction(factory) as s:
        tmpl = s.scalar(select(Profile).where(Profile.name == "paper-nominal"))
        assert tmpl is not None
        profile_ids = []
        for k in range(N_PROFILES):
            for version in (1, 2):
                p = Profile(name=f"bench-profile-{k:02d}", version=version,
                            description="", valve_type=("ball", "butterfly", "plug")[k % 3],
                            source="json", run_deg=tmpl.run_deg,
                            max_torque_nm=tmpl.max_torque_nm, six_points_nm=tmpl.six_points_nm,
                            n_points_opening=tmpl.n_points_opening,
                            n_points_closing=tmpl.n_points_closing,
                            opening_data=tmpl.opening_data, closing_data=tmpl.closing_data,
                            created_at=now)
                s.add(p)
                s.flush()
                profile_ids.append(p.id)
        models = []
        for k in range(N_MODELS):
            m = DeviceModel(model=f"SY-{1000 * (1 + k)}", manufacturer="bench",
                            actuator_type="scotch_yoke", description="", rated_torque_nm=7000.0,
                            max_allowable_torque_nm=7500.0, supply_pressure_bar=6.0,
                            simulation=None, created_at=now, updated_at=now)
            s.add(m)
            s.flush()
            models.append(m.id)
        device_ids, device_models = [], {}
        for k in range(N_DEVICES):
            serial = f"GEN-{k:05d}"
            d = Device(serial=serial, serial_key=serial_key(serial),
                       device_model_id=models[k % N_MODELS], created_at=now, updated_at=now)
            s.add(d)
            s.flush()
            device_ids.append(d.id)
            device_models[d.id] = d.device_model_id
        rng = np.random.default_rng(7)
        jobs = []
        for k in range(N_JOBS):
            strategy = "pressure_limitation" if k % 4 else "flow_control"
            j = Job(name=f"bench job {k:03d}", description="",
                    profile_id=int(rng.choice(profile_ids)),
                    device_id=int(device_ids[k % N_DEVICES]),
                    device_model_id=device_models[int(device_ids[k % N_DEVICES])],
                    strategy=strategy,
                    sequence=[{"type": "stroke"}], sequence_steps=1, sequence_segments=4,
                    sequence_duration_s=25.0, criteria={}, controller_overrides={},
                    created_at=now, updated_at=now)
            s.add(j)
            s.flush()
            jobs.append((j.id, j.profile_id, j.device_id, strategy))
        rig_ids = [s.scalar(select(Rig.id).where(Rig.name == "sim-1"))]
        for k in range(1, N_RIGS):
            r = Rig(name=f"rig-{k + 1}", description="", simulated=True, parameters={},
                    status="idle", created_at=now, updated_at=now)
            s.add(r)
            s.flush()
            rig_ids.append(r.id)
    return jobs, rig_ids, json.dumps(snapshot)


_METRICS = ('{{"torque_rms_error_nm": {nm:.3f}, "torque_rms_error_pct": {pct:.5f}, '
            '"torque_peak_error_pct": {peak:.4f}, "stroke_times_s": [{t1:.3f}, {t2:.3f}], '
            '"final_position_error_deg": {fpe:.4f}, "overshoot_deg": 2.417, '
            '"peak_pressure_bar": 155.28, "stable": true, "steps": [], "loops": [], '
            '"strokes": [{{"t0_s": 1.0, "direction": "open", "stroke_time_s": {t1:.3f}, '
            '"break_away_delay_s": 0.172, "torque_rms_error_pct": 0.929, '
            '"torque_margin_min": 1.5905, "torque_margin_min_at_deg": 88.98}}, '
            '{{"t0_s": 13.98, "direction": "close", "stroke_time_s": {t2:.3f}, '
            '"break_away_delay_s": 0.285, "torque_rms_error_pct": 1.8635, '
            '"torque_margin_min": 1.7043, "torque_margin_min_at_deg": 0.489}}], '
            '"step_dead_time_max_s": null, "step_t63_max_s": null, "step_t86_max_s": null, '
            '"step_overshoot_max_pct": null, "step_travel_gain_min": null, '
            '"step_travel_gain_max": null, "step_settling_time_max_s": null, '
            '"step_time_constant_median_s": null, "dead_band_hysteresis_pct": null, '
            '"dynamic_error_band_pct": null, "stroke_time_max_s": {t1:.3f}, '
            '"break_away_delay_max_s": 0.2854, "stroke_torque_error_max_pct": 1.8635, '
            '"torque_margin_min": 1.5905, "endurance": {{}}, "cycles_completed": null, '
            '"stroke_time_drift_s": null, "torque_margin_drift": null}}')
_CRITERIA = ('[{{"name": "torque_rms_error_pct", "limit": {{"max": 5.0, "marginal_above": 4.0}}, '
             '"value": {pct:.5f}, "outcome": "{v}", "description": "torque RMS error <= 5 % of '
             'max (marginal above 4 %)"}}, {{"name": "torque_peak_error_pct", "limit": '
             '{{"max": 15.0}}, "value": {peak:.4f}, "outcome": "pass", "description": "torque '
             'peak error <= 15 % of max"}}, {{"name": "stroke_time_s", "limit": {{"min": 8.0, '
             '"max": 14.0}}, "value": {t1:.3f}, "outcome": "pass", "description": "each stroke '
             '8-14 s"}}, {{"name": "final_position_error_deg", "limit": {{"max": 1.0}}, '
             '"value": {fpe:.4f}, "outcome": "pass", "description": "final position within '
             '+-1 deg"}}]')


def generate_runs(n: int, jobs: list[tuple[int, int, int, str]], rig_ids: list[int],
                  snapshot: str, *, seed_: int = 11, block: int = 50_000):
    """The runs, ``block`` rows at a time: tuples in RUN_COLUMNS order (JSON as text)."""
    rng = np.random.default_rng(seed_)
    now = datetime.now(UTC).replace(microsecond=0)
    t_first = now - timedelta(days=SPAN_DAYS)
    span_s = SPAN_DAYS * 86400.0
    for start in range(0, n, block):
        m = min(block, n - start)
        idx = np.arange(start, start + m)
        # evenly spread and in queue order (ids grow with time, as in a real archive)
        offs = (idx + rng.random(m)) * (span_s / n)
        job_k = rng.integers(0, len(jobs), m)
        rig_k = rng.integers(0, len(rig_ids), m)
        op_k = rng.integers(0, N_OPERATORS, m)
        u = rng.random(m)
        status = np.where(u < 0.90, "finished", np.where(u < 0.96, "aborted", "cancelled"))
        recent = offs > span_s - 86400.0
        w = rng.random(m)
        status = np.where(recent & (w < 0.02), "queued", np.where(recent & (w < 0.03),
                                                                     "running", status))
        v = rng.random(m)
        verdict = np.where(v < 0.78, "pass", np.where(v < 0.90, "marginal",
                                                       np.where(v < 0.97, "fail", "")))
        pct = np.exp(rng.normal(0.3, 0.5, m))
        peak = pct * 5.0
        t1 = rng.normal(11.0, 0.4, m)
        t2 = rng.normal(10.9, 0.4, m)
        fpe = np.abs(rng.normal(0.3, 0.2, m))
        partial = rng.random(m) < 0.5
        rows = []
        for i in range(m):
            j = jobs[int(job_k[i])]
            st = str(status[i])
            q = t_first + timedelta(seconds=float(offs[i]))
            vals = {"nm": pct[i] * 50.0, "pct": pct[i], "peak": peak[i], "t1": t1[i],
                    "t2": t2[i], "fpe": fpe[i]}
            finished = st == "finished"
            verd = str(verdict[i]) if finished and verdict[i] else None
            metrics = _METRICS.format(**vals) if finished or (st == "aborted" and partial[i]) \
                else None
            crit = _CRITERIA.format(v=verd, **vals) if verd else None
            ended = st in ("finished", "aborted", "cancelled")
            rows.append((j[0], j[1], j[2], int(rig_ids[int(rig_k[i])]), st, verd, j[3], False,
                         q, q + timedelta(seconds=4) if st != "queued" else None,
                         q + timedelta(seconds=33) if ended else None,
                         f"operator-{int(op_k[i]):02d}", "0.1.0", 25.0, metrics, crit,
                         "over-torque: 8000 N·m above the device's 7500 N·m"
                         if st == "aborted" else None, snapshot))
        yield rows


def fill(engine: Engine, n: int, *, short_snapshot: bool) -> None:
    migrate.upgrade(engine)
    jobs, rig_ids, snapshot = _references(engine)
    if short_snapshot:
        snap = json.loads(snapshot)
        for side in ("opening", "closing"):
            snap["profile"].pop(side, None)
        snapshot = json.dumps(snap)
    t = time.perf_counter()
    if engine.dialect.name == "postgresql":
        raw = engine.raw_connection()
        try:
            cur = raw.cursor()
            cols = ", ".join(RUN_COLUMNS)
            for rows in generate_runs(n, jobs, rig_ids, snapshot):
                with cur.copy(f"COPY runs ({cols}) FROM STDIN") as copy:
                    for r in rows:
                        copy.write_row(r)
                raw.commit()
        finally:
            raw.close()
        with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
            conn.execute(text("VACUUM ANALYZE"))
    else:
        raw = engine.raw_connection()
        try:
            marks = ", ".join("?" * len(RUN_COLUMNS))
            sql = f"INSERT INTO runs ({', '.join(RUN_COLUMNS)}) VALUES ({marks})"
            iq, i_s, i_f = (RUN_COLUMNS.index(c) for c in ("queued_at", "started_at",
                                                             "finished_at"))
            cur = raw.cursor()
            for rows in generate_runs(n, jobs, rig_ids, snapshot):
                # as SQLAlchemy stores them on SQLite: UTC text, booleans as 0/1
                out = []
                for r in rows:
                    r = list(r)
                    for k in (iq, i_s, i_f):
                        if r[k] is not None:
                            r[k] = r[k].strftime("%Y-%m-%d %H:%M:%S.%f")
                    r[7] = 0
                    out.append(r)
                cur.executemany(sql, out)
                raw.commit()
            cur.execute("ANALYZE")
            raw.commit()
        finally:
            raw.close()
    print(f"  filled {n} runs in {time.perf_counter() - t:.0f} s")


# --- the requests ---------------------------------------------------------------------------

PERIODS = (("7 days", 7, "day"), ("30 days", 30, "day"), ("90 days", 90, "week"),
           ("1 year", 365, "month"))
GROUPS = ("device_model", "profile", "job", "rig", "operator", "serial", None)


def _token(url: str) -> str:
    from bench_api import bench_token

    return bench_token(url)


def _time(client: TestClient, path: str, params: dict[str, Any]) -> float:
    t = time.perf_counter()
    r = client.get(path, params=params)
    dt = (time.perf_counter() - t) * 1000
    assert r.status_code == 200, (path, params, r.text[:300])
    return dt


def bench_stats(client: TestClient, reps: int) -> dict[str, Any]:
    """Each period of the overview (7, 30, 90 days, 1 year, with its bucket) for every
    group_by, ``reps`` times; and the whole archive by month."""
    now = datetime.now(UTC)
    out: dict[str, Any] = {"periods": {}}
    every: list[float] = []
    for label, days, bucket in PERIODS:
        since = (now - timedelta(days=days)).isoformat()
        params = [{"since": since, "bucket": bucket, **({"group_by": g} if g else {})}
                  for g in GROUPS]
        for p in params:  # warm caches and the pool
            _time(client, "/api/v1/stats/runs", p)
        times = [_time(client, "/api/v1/stats/runs", params[i % len(params)])
                 for i in range(reps)]
        every += times
        out["periods"][label] = {"bucket": bucket, "requests": reps,
                                 "p50_ms": _pct(times, 50), "p95_ms": _pct(times, 95),
                                 "max_ms": max(times)}
    out["p50_ms"], out["p95_ms"] = _pct(every, 50), _pct(every, 95)
    whole = [_time(client, "/api/v1/stats/runs", {"bucket": "month", "group_by": g})
             for g in ("device_model", "operator", "rig") for _ in range(3)]
    out["whole_archive"] = {"bucket": "month", "requests": len(whole),
                            "p50_ms": _pct(whole, 50), "p95_ms": _pct(whole, 95),
                            "max_ms": max(whole)}
    out["ok"] = out["p95_ms"] < STATS_GOAL_MS
    out["whole_ok"] = out["whole_archive"]["p95_ms"] < STATS_GOAL_MS
    return out


def bench_archive(client: TestClient, reps: int, n_runs: int) -> dict[str, Any]:
    """The archive list, filtered and paged (the mix of bench_api.py, at this size)."""
    rng = np.random.default_rng(2)
    now = datetime.now(UTC)
    queries = [
        lambda: {"status": "finished", "verdict": "pass", "limit": 50,
                 "offset": int(rng.integers(0, 5000))},
        lambda: {"rig": "sim-1", "sort": "-queued_at", "limit": 50,
                 "offset": int(rng.integers(0, 3000))},
        lambda: {"since": (now - timedelta(days=120)).isoformat(),
                 "until": (now - timedelta(days=30)).isoformat(), "limit": 50},
        lambda: {"verdict": "fail", "job": 3, "sort": "-finished_at", "limit": 50},
        lambda: {"limit": 50, "offset": int(rng.integers(0, min(n_runs, 10_000) - 100))},
        lambda: {"status": "queued,aborted", "device": 3, "limit": 100},
        lambda: {"device": 5, "sort": "-queued_at", "limit": 25},
        lambda: {"since": (now - timedelta(days=7)).isoformat(), "status": "finished",
                 "limit": 25},
    ]
    for q in queries:
        _time(client, "/api/v1/runs", q())
    times = [_time(client, "/api/v1/runs", queries[i % len(queries)]()) for i in range(reps)]
    per = {}
    for k in range(len(queries)):
        mine = times[k::len(queries)]
        per[f"q{k + 1}"] = {"p50_ms": _pct(mine, 50), "max_ms": max(mine)}
    return {"requests": reps, "p50_ms": _pct(times, 50), "p95_ms": _pct(times, 95),
            "max_ms": max(times), "per_query": per, "ok": _pct(times, 95) < LIST_GOAL_MS}


def run_backend(kind: str, url: str, n_runs: int, reps: int, *, fill_it: bool = True
                ) -> dict[str, Any]:
    t = time.perf_counter()
    if fill_it:
        fill(make_engine(url), n_runs, short_snapshot=kind == "postgresql")
    fill_s = time.perf_counter() - t
    token = _token(url)
    app = create_app(Settings(database_url=url))
    with TestClient(app, headers={"Authorization": f"Bearer {token}"}) as client:
        total = client.get("/api/v1/runs", params={"limit": 1}).json()["total"]
        stats = bench_stats(client, reps)
        archive = bench_archive(client, reps, total)
    return {"backend": kind, "runs": total, "fill_s": round(fill_s, 1), "stats": stats,
            "archive": archive}


def _rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for r in results:
        b, n, st, ar = r["backend"], f"{r['runs']:,}", r["stats"], r["archive"]
        rows.append({"figure": f"GET /stats/runs, {n} runs ({b}), overview periods, p95",
                     "value": f"{st['p95_ms']:.0f} ms (p50 {st['p50_ms']:.0f})",
                     "goal": "< 200 ms", "met": st["ok"]})
        for label, p in st["periods"].items():
            rows.append({"figure": f"GET /stats/runs, {n} runs ({b}), last {label} by "
                                   f"{p['bucket']}, p95",
                         "value": f"{p['p95_ms']:.0f} ms (p50 {p['p50_ms']:.0f})",
                         "goal": "< 200 ms", "met": p["p95_ms"] < STATS_GOAL_MS})
        w = st["whole_archive"]
        rows.append({"figure": f"GET /stats/runs, {n} runs ({b}), whole archive by month, p95",
                     "value": f"{w['p95_ms']:.0f} ms (p50 {w['p50_ms']:.0f})",
                     "goal": "< 200 ms", "met": st["whole_ok"]})
        rows.append({"figure": f"GET /runs, {n} runs ({b}), filtered and paged, p95",
                     "value": f"{ar['p95_ms']:.1f} ms (p50 {ar['p50_ms']:.1f})",
                     "goal": "< 50 ms", "met": ar["ok"]})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pg-runs", type=int, default=1_000_000)
    ap.add_argument("--sqlite-runs", type=int, default=100_000)
    ap.add_argument("--requests", type=int, default=70,
                    help="requests per stats period and for the archive mix")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--sqlite-only", action="store_true")
    group.add_argument("--pg-only", action="store_true")
    ap.add_argument("--reuse", metavar="URL",
                    help="measure an archive filled before (no fill, nothing dropped)")
    args = ap.parse_args()
    results: list[dict[str, Any]] = []
    if args.reuse:
        kind = make_url(args.reuse).get_backend_name()
        results.append(run_backend(kind, args.reuse, 0, args.requests, fill_it=False))
    else:
        if not args.pg_only:
            with tempfile.TemporaryDirectory() as tmp:
                results.append(run_backend("sqlite", f"sqlite:///{tmp}/bench.db",
                                           args.sqlite_runs, args.requests))
        if not args.sqlite_only:
            results.extend(_postgres(args.pg_runs, args.requests))
    rows = _rows(results)
    for r in rows:
        print(f"{r['figure']:<78} {r['value']:<24} goal {r['goal']:<9} "
              f"{'MET' if r['met'] else 'NOT MET'}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "benchmark": "stats", "when": datetime.now(UTC).isoformat(), "machine": machine(),
        "load_average": os.getloadavg(), "rows": rows, "results": results}, indent=2) + "\n")
    print(f"written {RESULTS}")
    return 0 if all(r["met"] for r in rows) else 1


def _postgres(n_runs: int, reps: int) -> list[dict[str, Any]]:
    schema = f"vr_bench_stats_{uuid.uuid4().hex[:8]}"
    admin = make_engine(PG_URL, connect_args={"connect_timeout": 3})
    try:
        with admin.begin() as conn:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    except Exception as err:  # no server: say so, measure what we have
        print(f"PostgreSQL not reachable ({type(err).__name__}): skipped", file=sys.stderr)
        admin.dispose()
        return []
    url = make_url(PG_URL).update_query_dict({"options": f"-csearch_path={schema}"})
    try:
        return [run_backend("postgresql", url.render_as_string(False), n_runs, reps)]
    finally:
        with admin.begin() as conn:
            conn.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        admin.dispose()


if __name__ == "__main__":
    sys.exit(main())
