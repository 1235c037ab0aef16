"""Load on loopback (issue 9): 3 real-time simulated rigs running, 50 clients polling
GET /runs/{id} at 2 Hz and one SSE viewer. Goals: p99 under 100 ms; SSE latency (sample time
to receipt) under 500 ms. Bounded in count and time; talks to 127.0.0.1 only.

    .venv/bin/python bench/load.py [--seconds 30] [--clients 50]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

import aiohttp
import httpx
import numpy as np

from _common import free_port, write

PASSWORD = "load-bench-password"




def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--clients", type=int, default=50)
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="valverig-load-")
    port = free_port()
    env = {**os.environ, "VALVERIG_DATABASE_URL": f"sqlite:///{tmp}/load.db",
           "VALVERIG_ADMIN_PASSWORD": PASSWORD}
    py = [sys.executable, "-m", "valverig.cli"]
    procs = [subprocess.Popen([*py, "serve", "--no-worker", "--port", str(port)], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    base = f"http://127.0.0.1:{port}/api/v1"
    try:
        for _ in range(240):
            try:
                if httpx.get(f"{base}/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.25)
        tok = httpx.post(f"{base}/auth/token", data={"username": "admin",
                                                     "password": PASSWORD}).json()
        h = {"Authorization": f"Bearer {tok['access_token']}"}
        c = httpx.Client(base_url=base, headers=h, timeout=10)
        job = c.get("/jobs/1").json()
        body = {k: job[k] for k in ("profile_id", "device_id", "strategy", "criteria")}
        body.update(name="load", sequence=[{"type": "hold", "duration_s": args.seconds + 20}])
        jid = c.post("/jobs", json=body).json()["id"]
        rigs = ["sim-1", "sim-2", "sim-3"]
        for r in rigs[1:]:
            c.put(f"/rigs/{r}", json={})
        runs = [c.post(f"/jobs/{jid}/runs", json={"rig": r}).json()["id"] for r in rigs]
        for r in rigs:
            procs.append(subprocess.Popen([*py, "worker", "--rig", r, "--simulated",
                                           "--realtime"], env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        # the load starts once all three loops have run for a second: a worker's start-up
        # (imports, compiled code loaded, the run prepared) is not "3 rigs running"
        for _ in range(480):
            tr = [c.get(f"/runs/{i}/trace", params={"channels": "time_s", "max_points": 2})
                  for i in runs]
            if all(r.status_code == 200 and (r.json()["t1_s"] or 0.0) >= 1.0 for r in tr):
                break
            time.sleep(0.25)
        else:
            raise SystemExit("the three rigs did not start sampling within 120 s")
        t_end = time.monotonic() + args.seconds
        lat: list[float] = []
        errors: list[int] = []
        sse: list[tuple[float, float]] = []

        # the clients are asyncio tasks on one event loop in their own thread (50 client
        # threads would measure this process' GIL as much as the service), each with its
        # own keep-alive connection, on aiohttp: httpx's pool costs ~5 ms of CPU per request
        # here, and that CPU is taken from the service and the rigs on a 2-core machine
        async def poller(i: int) -> None:
            rid = runs[i % len(runs)]
            await asyncio.sleep(0.5 * i / args.clients)  # spread over the 0.5 s period
            conn = aiohttp.TCPConnector(limit=1)
            async with aiohttp.ClientSession(base_url=f"http://127.0.0.1:{port}",
                                             headers=h, connector=conn) as cl:
                nxt = time.monotonic()
                while time.monotonic() < t_end:
                    t0 = time.perf_counter()
                    async with cl.get(f"/api/v1/runs/{rid}") as r:
                        await r.read()
                        dt = time.perf_counter() - t0
                        if r.status == 200:
                            lat.append(dt)
                        else:
                            errors.append(r.status)
                    nxt += 0.5
                    await asyncio.sleep(max(0.0, nxt - time.monotonic()))

        async def clients() -> None:
            await asyncio.gather(*(poller(i) for i in range(args.clients)))

        def viewer() -> None:
            with httpx.stream("GET", f"{base}/runs/{runs[0]}/events", headers=h,
                              timeout=30) as r:
                ev = None
                for line in r.iter_lines():
                    if time.monotonic() > t_end:
                        return
                    if line.startswith("event:"):
                        ev = line[6:].strip()
                    elif line.startswith("data:") and ev == "samples":
                        sse.append((time.time(), json.loads(line[5:])["channels"]["time_s"][-1]))

        threads = [threading.Thread(target=lambda: asyncio.run(clients()), daemon=True),
                   threading.Thread(target=viewer, daemon=True)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=args.seconds + 30)
        for i in runs:
            c.post(f"/runs/{i}/cancel")
        ends = {}
        for _ in range(120):  # the start time is stored with the run's outcome
            ends = {i: c.get(f"/runs/{i}").json() for i in runs}
            if all(e["status"] in ("finished", "aborted", "cancelled") for e in ends.values()):
                break
            time.sleep(0.25)
        t0 = (ends[runs[0]].get("loop_timing") or {}).get("t0_unix_s")
        loops = [e.get("loop_timing") or {} for e in ends.values()]
        a = np.array(lat)
        rows = [{"figure": f"GET /runs/{{id}}, {args.clients} clients at 2 Hz, 3 real-time "
                           "rigs, p99", "value": f"{np.percentile(a, 99) * 1e3:.1f} ms (p50 "
                           f"{np.percentile(a, 50) * 1e3:.1f}, {len(a)} requests, "
                                    f"{len(errors)} errors)",
                 "goal": "< 100 ms", "met": bool(np.percentile(a, 99) < 0.1 and not errors)}]
        if t0 and len(sse) > 4:
            s = np.array([got - (t0 + t) for got, t in sse[2:]])
            rows.append({"figure": "SSE latency under that load, p95",
                         "value": f"{np.percentile(s, 95) * 1e3:.0f} ms (median "
                                  f"{np.median(s) * 1e3:.0f})",
                         "goal": "< 500 ms", "met": bool(np.percentile(s, 95) < 0.5)})
        else:
            rows.append({"figure": "SSE latency under that load", "value": "not measured "
                         "(the run's start time was not recorded)", "goal": "< 500 ms",
                         "met": False})
        if all(lt.get("periods") for lt in loops):
            # the rigs must keep their period while the service is loaded: 2 cores for three
            # rigs, the service and the clients is a crowded machine
            over = sum(lt["overruns"] for lt in loops) / sum(lt["periods"] for lt in loops)
            rows.append({"figure": "the 3 rigs' loops under that load: error p99, overruns",
                         "value": f"{max(lt['error_p99_ms'] for lt in loops):.2f} ms, "
                                  f"{100 * over:.2f} % of periods",
                         "goal": "reported (see worker)", "met": True})
        write("load", rows)
    finally:
        for p in procs[1:] + procs[:1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


if __name__ == "__main__":
    main()
