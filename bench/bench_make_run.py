"""The ``make run`` demo as a person uses it (issue 15): ``valverig serve`` with its embedded
simulated rig (a rig-node process and its worker, real time), a headless Chromium watching
the live run page, and the demo job run 10 times in a row. Goal: 0 aborts; the loop's period
p99 error and overruns of each run are reported. Loopback only; about 5 minutes.

    .venv/bin/python bench/bench_make_run.py [--runs 10]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time

import httpx

from _common import free_port, write

PASSWORD = "make-run-bench-password"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]




def main() -> None:
    from playwright.sync_api import sync_playwright

    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="valverig-make-run-")
    port = free_port()
    env = {**os.environ, "VALVERIG_DATABASE_URL": f"sqlite:///{tmp}/demo.db",
           "VALVERIG_ADMIN_PASSWORD": PASSWORD, "VALVERIG_SIM_PACING": "realtime",
           "VALVERIG_SPOOL_DIR": f"{tmp}/spool"}
    base = f"http://127.0.0.1:{port}"
    with open(f"{tmp}/serve.log", "wb") as log:
        serve = subprocess.Popen([sys.executable, "-m", "valverig.cli", "serve", "--port",
                                  str(port)], env=env, stdout=log, stderr=subprocess.STDOUT,
                                 start_new_session=True)
    results: list[dict] = []
    try:
        for _ in range(480):
            try:
                if httpx.get(f"{base}/api/v1/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.25)
        tok = httpx.post(f"{base}/api/v1/auth/token", data={"username": "admin",
                                                            "password": PASSWORD}).json()
        c = httpx.Client(base_url=f"{base}/api/v1", timeout=30,
                         headers={"Authorization": f"Bearer {tok['access_token']}"})
        for _ in range(240):  # the rig worker holds the rig
            if c.get("/rigs/sim-1").json()["status"] != "offline":
                break
            time.sleep(0.5)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page()
            page.goto(f"{base}/signin")
            page.fill("#username", "admin")
            page.fill("#password", PASSWORD)
            page.click("#signin-submit")
            page.wait_for_selector("#who-role")
            for i in range(args.runs):
                r = c.post("/jobs/1/runs", json={})
                r.raise_for_status()
                rid = r.json()["id"]
                page.goto(f"{base}/runs/{rid}")  # the live page, as a technician watches
                end = time.monotonic() + 180
                run = {}
                while time.monotonic() < end:
                    run = c.get(f"/runs/{rid}").json()
                    if run["status"] in ("finished", "aborted", "cancelled"):
                        break
                    time.sleep(1.0)
                lt = run.get("loop_timing") or {}
                results.append({"run": rid, "status": run["status"],
                                "reason": run.get("abort_reason"),
                                "p99_ms": lt.get("error_p99_ms"),
                                "max_ms": lt.get("error_max_ms"),
                                "overruns": lt.get("overruns"), "periods": lt.get("periods")})
                print(i + 1, results[-1], flush=True)
            browser.close()
    finally:
        os.killpg(serve.pid, signal.SIGTERM)
        try:
            serve.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(serve.pid, signal.SIGKILL)
    aborts = [r for r in results if r["status"] != "finished"]
    p99 = [r["p99_ms"] for r in results if r["p99_ms"] is not None]
    over = sum(r["overruns"] or 0 for r in results)
    periods = sum(r["periods"] or 0 for r in results)
    rows = [
        {"figure": f"make run demo, real time, a headless browser on the live page: aborts "
                   f"in {len(results)} consecutive runs",
         "value": f"{len(aborts)} aborted" + (f" ({aborts[0]['reason']})" if aborts else ""),
         "goal": "0 in 10", "met": not aborts and len(results) >= 10},
        {"figure": "those runs' loop: period error p99 (worst run), overruns",
         "value": (f"{max(p99):.2f} ms, {over} of {periods} periods" if p99 else
                   "not measured"), "goal": "reported", "met": True},
    ]
    write("make_run", rows)


if __name__ == "__main__":
    main()
