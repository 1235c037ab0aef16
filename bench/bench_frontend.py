"""Frontend speed in the system's headless Chromium against the real service and its
simulated rig:

1. the run page draws a finished 30 s, 1 kHz run (lockstep; all channels) after its trace
   arrives: time from the trace response parsed to the plots painted (two animation
   frames), median of 5 page loads;
2. the live plot's update rate during a real-time run at 500 Hz (frames drawn per second
   from the SSE stream, worst 5 s window);
3. its JS heap during that live run (10 minutes by default), sampled every 30 s after a
   forced GC: growth from the first minute to the end.

Run: .venv/bin/python bench/bench_frontend.py [--live-s 600]   (writes
bench/results/frontend.json; a shorter --live-s says so in the row)
"""

from __future__ import annotations

import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
from playwright.sync_api import sync_playwright

from _common import free_port, write

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
PASSWORD = "bench-frontend-password"
# a 30 s run: hold 1 s, open and close at 180/27 deg/s, 2 s open
STROKE_30S = [{"type": "stroke", "speed_deg_s": 180 / 27, "start_hold_s": 1.0,
               "open_hold_s": 2.0}]
CYCLE_S = 24.0  # one default stroke cycle with its 1.5 s dwell lasts a little longer




def _wait_end(api: httpx.Client, rid: int, timeout: float = 300) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        run = api.get(f"/runs/{rid}").json()
        if run["status"] in ("finished", "aborted", "cancelled"):
            return run
        time.sleep(0.5)
    raise RuntimeError(f"run {rid} did not end")


@contextmanager
def serve(pacing: str, rate_hz: int) -> Iterator[tuple[str, httpx.Client]]:
    """``valverig serve`` with its embedded simulated worker on a fresh SQLite database."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-frontend-"))
    port = free_port()
    env = {**os.environ, "VALVERIG_DATABASE_URL": f"sqlite:///{tmp / 'v.db'}",
           "VALVERIG_ADMIN_PASSWORD": PASSWORD, "VALVERIG_SIM_PACING": pacing,
           "VALVERIG_CONTROL_RATE_HZ": str(rate_hz)}
    log = (tmp / "serve.log").open("wb")
    proc = subprocess.Popen([sys.executable, "-m", "valverig.cli", "serve", "--port", str(port)],
                            env=env, stdout=log, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(240):
            try:
                if httpx.get(f"{base}/api/v1/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.25)
        tok = httpx.post(f"{base}/api/v1/auth/token",
                         data={"username": "admin", "password": PASSWORD}).json()
        with httpx.Client(base_url=f"{base}/api/v1", timeout=30, headers={
                "Authorization": f"Bearer {tok['access_token']}"}) as api:
            yield base, api
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


def make_job(api: httpx.Client, name: str, seq: list) -> int:
    job = api.get("/jobs/1").json()
    body = {k: job[k] for k in ("profile_id", "device_id", "strategy", "criteria")}
    r = api.post("/jobs", json={**body, "name": name, "sequence": seq})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def signed_in_page(p, base: str):
    b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
    page = b.new_page(viewport={"width": 1280, "height": 800})
    page.goto(f"{base}/signin")
    page.fill("#username", "admin")
    page.fill("#password", PASSWORD)
    page.click("#signin-submit")
    page.wait_for_selector("#who-role")
    return b, page


def draw_time(p) -> dict:
    """A 30 s run at 1 kHz (lockstep, so the machine's two cores need not keep real time),
    then its page loaded 5 times."""
    with serve("lockstep", 1000) as (base, api):
        rid = api.post(f"/jobs/{make_job(api, 'bench 30 s', STROKE_30S)}/runs",
                       json={"rig": "sim-1"}).json()["id"]
        run = _wait_end(api, rid)
        samples = api.get(f"/runs/{rid}/trace", params={"max_points": 2}).json()["samples"]
        b, page = signed_in_page(p, base)
        draws = []
        for _ in range(5):
            page.goto(f"{base}/runs/{rid}")
            page.wait_for_selector("#run-plots[data-ready='1']", timeout=30_000)
            t = page.evaluate("window.__valverigRun")
            draws.append(t["drawn"] - t["arrived"])
        b.close()
    ms = statistics.median(draws)
    return {"figure": f"run page draws a finished 30 s, 1 kHz run ({samples} samples, all "
                      "channels), data arrived -> painted, median of 5",
            "value": f"{ms:.0f} ms (max {max(draws):.0f})", "goal": "< 1000 ms",
            "met": ms < 1000 and run["status"] == "finished" and samples >= 29_000}


def live(p, seconds: float) -> list[dict]:
    """A real-time run of about ``seconds`` at the default 500 Hz, watched live: frames per
    second in every 5 s window and the JS heap after a forced GC every 30 s."""
    seq = [{"type": "cycles", "count": max(1, math.ceil(seconds / CYCLE_S)), "dwell_s": 1.5}]
    with serve("realtime", 500) as (base, api):
        b, page = signed_in_page(p, base)
        cdp = page.context.new_cdp_session(page)
        cdp.send("Performance.enable")
        rid = api.post(f"/jobs/{make_job(api, 'bench live', seq)}/runs",
                       json={"rig": "sim-1"}).json()["id"]
        page.goto(f"{base}/runs/{rid}")
        page.wait_for_selector("#live-torque-time canvas", timeout=60_000)
        time.sleep(2)
        heap: list[tuple[float, float]] = []
        rates: list[float] = []
        start = time.monotonic()
        d_prev, t_prev = page.evaluate("window.__valverigLive.draws"), time.monotonic()
        last_heap = -1e9
        while api.get(f"/runs/{rid}").json()["status"] == "running":
            time.sleep(5)
            d, t = page.evaluate("window.__valverigLive.draws"), time.monotonic()
            if api.get(f"/runs/{rid}").json()["status"] == "running":
                rates.append((d - d_prev) / (t - t_prev))
            if t - last_heap >= 30:
                last_heap = t
                cdp.send("HeapProfiler.collectGarbage")
                m = {x["name"]: x["value"] for x in cdp.send("Performance.getMetrics")["metrics"]}
                heap.append((time.monotonic() - start, m["JSHeapUsedSize"] / 1e6))
            d_prev, t_prev = page.evaluate("window.__valverigLive.draws"), time.monotonic()
        run = api.get(f"/runs/{rid}").json()
        b.close()
    span = float(run.get("expected_duration_s") or (heap[-1][0] if heap else 0.0))
    worst_at = rates.index(min(rates)) * 5 if rates else 0
    after_1min = [h for h in heap if h[0] >= 60] or heap
    base_mb = after_1min[0][1] if after_1min else float("nan")
    peak_mb = max(h[1] for h in after_1min) if after_1min else float("nan")
    growth = heap[-1][1] - base_mb if heap else float("nan")
    rate = min(rates) if rates else 0.0
    ok = run["status"] == "finished"
    ended = "" if ok else f" - the run ended {run['status']}: {run.get('abort_reason')}"
    return [
        {"figure": f"live plot update rate, {span:.0f} s real-time run at 500 Hz (worst 5 s "
                   "window)", "value": f"{rate:.1f} updates/s (mean "
                   f"{statistics.fmean(rates) if rates else 0:.1f}, {len(rates)} windows; worst at "
                   f"~{worst_at} s){ended}",
         "goal": ">= 20 updates/s", "met": ok and rate >= 20.0},
        {"figure": f"live plot JS heap over the {span:.0f} s live run (after a forced GC, every "
                   "30 s; from the first minute to the end)",
         "value": f"{heap[0][1]:.1f} MB at start, {base_mb:.1f} MB at 1 min, peak "
                  f"{peak_mb:.1f}, {heap[-1][1]:.1f} MB at the end ({growth:+.1f} MB)",
         "goal": "no growth over 10 min (< 5 MB)",
         "met": ok and span >= 600 and abs(growth) < 5.0},
    ]


def main() -> int:
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--live-s", type=float, default=600.0, help="length of the live run")
    args = ap.parse_args()
    with sync_playwright() as p:
        rows = [draw_time(p), *live(p, args.live_s)]
    write("frontend", rows)
    return 0 if all(r["met"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
