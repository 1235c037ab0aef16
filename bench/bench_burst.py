"""A burst against the service (issue 14): 200 concurrent requests with made-up bearer tokens
and 150 SSE clients on a run that is being written, at once, while a signed-in viewer polls
``GET /runs``. Goal: the viewer answered within 3 s, no 5xx. On SQLite, and on PostgreSQL
when one is reachable (``VALVERIG_TEST_POSTGRES_URL``, default the local test server).
Bounded in count and time; talks to 127.0.0.1 only.

    .venv/bin/python bench/bench_burst.py [--rounds 3]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter

import aiohttp
import httpx
import numpy as np

from _common import free_port, write

PASSWORD = "burst-bench-password"
BOGUS = 200
STREAMS = 150
PG_URL = os.environ.get("VALVERIG_TEST_POSTGRES_URL",
                        "postgresql+psycopg://postgres@127.0.0.1:5432/test")




def _pg_schema() -> tuple[str, str] | None:
    from sqlalchemy import text
    from sqlalchemy.engine import make_url

    from valverig.db.session import make_engine

    try:
        eng = make_engine(PG_URL, connect_args={"connect_timeout": 3})
        schema = f"vr_bench_{uuid.uuid4().hex[:8]}"
        with eng.begin() as conn:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        eng.dispose()
    except Exception as err:
        print(f"PostgreSQL not reachable ({type(err).__name__}): SQLite only")
        return None
    url = make_url(PG_URL).update_query_dict({"options": f"-csearch_path={schema}"})
    return url.render_as_string(hide_password=False), schema


def _drop(schema: str) -> None:
    from sqlalchemy import text

    from valverig.db.session import make_engine

    eng = make_engine(PG_URL)
    with eng.begin() as conn:
        conn.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
    eng.dispose()


def _writer(url: str, stop: threading.Event, ready: threading.Event) -> None:
    """The rig's worker as far as the service can tell: chunks at 10 Hz."""
    from valverig.db.session import make_engine
    from valverig.worker.store import RunStore

    eng = make_engine(url)
    store = RunStore(eng, worker_id="burst-bench", lease_s=30)
    store.register_rig("sim-1")
    claimed = None
    while claimed is None:
        claimed = store.claim_next("sim-1")
        time.sleep(0.05)
    w = store.trace_writer(claimed.run_id, ["time_s", "torque_nm"], {})
    ready.set()
    k = 0
    while not stop.wait(0.1):
        t = (k * 50 + np.arange(50)) / 500.0
        w.put({"time_s": t, "torque_nm": 1000 * np.sin(t)})
        k += 1
        if k % 10 == 0:
            store.renew(claimed.run_id)
    w.close()
    store.finish(claimed.run_id, status="aborted", metrics=None, criteria_results=[],
                 verdict=None, abort_reason="bench over", loop_stats=None)
    eng.dispose()


async def _round(api: str, run_id: int, viewer: str) -> dict:
    st: Counter = Counter()
    lat: list[float] = []
    go = asyncio.Event()
    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=0)) as cs:
        async def bogus(i: int) -> None:
            await go.wait()
            try:
                async with cs.get(f"{api}/runs/{run_id}", timeout=aiohttp.ClientTimeout(60),
                                  headers={"Authorization": f"Bearer vr_bench{i:05d}"}) as r:
                    await r.read()
                    st[f"bogus {r.status}"] += 1
            except (aiohttp.ClientError, TimeoutError) as e:
                st[f"bogus {type(e).__name__}"] += 1

        async def stream() -> None:
            await go.wait()
            try:
                async with cs.get(f"{api}/runs/{run_id}/events",
                                  timeout=aiohttp.ClientTimeout(60, sock_read=20),
                                  headers={"Authorization": f"Bearer {viewer}"}) as r:
                    st[f"sse {r.status}"] += 1
                    end = time.monotonic() + 4
                    while r.status == 200 and time.monotonic() < end:
                        if not await r.content.readline():
                            break
            except (aiohttp.ClientError, TimeoutError) as e:
                st[f"sse {type(e).__name__}"] += 1

        async def poll() -> None:
            await go.wait()
            for _ in range(10):
                t = time.monotonic()
                async with cs.get(f"{api}/runs", headers={"Authorization": f"Bearer {viewer}"},
                                  timeout=aiohttp.ClientTimeout(30)) as r:
                    await r.read()
                    st[f"viewer {r.status}"] += 1
                lat.append(time.monotonic() - t)
                await asyncio.sleep(0.25)

        tasks = [asyncio.create_task(bogus(i)) for i in range(BOGUS)]
        tasks += [asyncio.create_task(stream()) for _ in range(STREAMS)]
        tasks.append(asyncio.create_task(poll()))
        await asyncio.sleep(0.05)
        go.set()
        await asyncio.gather(*tasks)
    return {"statuses": st, "viewer_s": lat}


def run_backend(url: str, label: str, rounds: int) -> dict:
    port = free_port()
    env = {**os.environ, "VALVERIG_DATABASE_URL": url, "VALVERIG_ADMIN_PASSWORD": PASSWORD}
    proc = subprocess.Popen([sys.executable, "-m", "valverig.cli", "serve", "--no-worker",
                             "--port", str(port)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    api = f"http://127.0.0.1:{port}/api/v1"
    stop = threading.Event()
    try:
        for _ in range(480):
            try:
                if httpx.get(f"{api}/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.25)
        tok = httpx.post(f"{api}/auth/token", data={"username": "admin",
                                                    "password": PASSWORD}).json()["access_token"]
        h = {"Authorization": f"Bearer {tok}"}
        run_id = httpx.post(f"{api}/jobs/1/runs", headers=h, json={}).json()["id"]
        ready = threading.Event()
        t = threading.Thread(target=_writer, args=(url, stop, ready), daemon=True)
        t.start()
        ready.wait(60)
        out = [asyncio.run(_round(api, run_id, tok)) for _ in range(rounds)]
        stop.set()
        t.join(30)
    finally:
        stop.set()
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
    statuses: Counter = Counter()
    for o in out:
        statuses.update(o["statuses"])
    worst = max(max(o["viewer_s"]) for o in out)
    server_errors = sum(v for k, v in statuses.items()
                        if k.split()[-1].isdigit() and int(k.split()[-1]) >= 500)
    failed = sum(v for k, v in statuses.items() if not k.split()[-1].isdigit())
    print(label, dict(statuses), f"viewer worst {worst:.3f} s")
    return {"figure": f"burst of {BOGUS} bogus-token requests + {STREAMS} SSE clients "
                      f"({label}, {rounds} rounds): viewer's GET /runs, worst",
            "value": f"{worst * 1e3:.0f} ms, {server_errors} 5xx, {failed} failed "
                     f"(429: {sum(v for k, v in statuses.items() if k.endswith(' 429'))})",
            "goal": "< 3 s, no 5xx", "met": bool(worst < 3.0 and not server_errors
                                               and not failed)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    rows = [run_backend(f"sqlite:///{tempfile.mkdtemp(prefix='valverig-burst-db-')}/b.db",
                        "SQLite", args.rounds)]
    pg = _pg_schema()
    if pg is not None:
        try:
            rows.append(run_backend(pg[0], "PostgreSQL", args.rounds))
        finally:
            _drop(pg[1])
    write("burst", rows)


if __name__ == "__main__":
    main()
