"""Make ``docs/img/run-page.png``: the run page of a finished demo run, as a technician sees it.

    .venv/bin/python docs/tools/screenshot.py [--out docs/img/run-page.png]

It starts ``valverig serve`` on a free loopback port with a temporary SQLite database and the
embedded simulated rig in lockstep (so the demo run takes seconds, not its 25 s of real
time), queues the seeded acceptance job on ``sim-1`` through the REST API, waits for the
run to finish, then opens the run page in the system's headless Chromium through
Playwright's Python API (``/usr/bin/chromium``; never a browser download) and saves a
screenshot of the page's first screen. Nothing here is reachable from the network.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
ADMIN_PASSWORD = "screenshot-admin-password"
DEMO_JOB_ID = 1  # the seeded acceptance job (paper-nominal, strategy B, with criteria)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(what: str, probe, timeout_s: float) -> object:
    """Poll ``probe()`` until it returns something truthy; fail naming ``what``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = probe()
        if value:
            return value
        time.sleep(0.5)
    raise SystemExit(f"screenshot: timed out waiting for {what}")


def healthy(api: str) -> bool:
    try:
        return httpx.get(f"{api}/health", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


def finished_run(api: httpx.Client) -> int:
    """Queue the demo job on sim-1 and wait until its run has ended; its id."""
    r = api.post(f"/jobs/{DEMO_JOB_ID}/runs", json={"rig": "sim-1"})
    r.raise_for_status()
    run_id = int(r.json()["id"])

    def ended() -> bool:
        return api.get(f"/runs/{run_id}").json()["status"] not in ("queued", "running")

    wait_for(f"run {run_id} to end", ended, timeout_s=300)
    run = api.get(f"/runs/{run_id}").json()
    if run["status"] != "finished":
        raise SystemExit(f"screenshot: run {run_id} ended {run['status']}: {run['abort_reason']}")
    return run_id


def capture(base: str, run_id: int, out: Path) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 1000})
        page.goto(f"{base}/signin")
        page.fill("#username", "admin")
        page.fill("#password", ADMIN_PASSWORD)
        page.click("#signin-submit")
        page.wait_for_selector("#who-role")
        page.goto(f"{base}/runs/{run_id}")
        page.wait_for_selector("#run-verdict", timeout=60_000)
        page.wait_for_selector("#run-plots[data-ready='1']", timeout=60_000)
        out.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(out), full_page=False)
        browser.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "img" / "run-page.png")
    args = parser.parse_args()
    if not os.path.exists(CHROMIUM):
        raise SystemExit(f"screenshot: {CHROMIUM} is missing (apt-get install chromium)")
    with tempfile.TemporaryDirectory(prefix="valverig-shot-") as tmp:
        port = free_port()
        base = f"http://127.0.0.1:{port}"
        env = {**os.environ, "VALVERIG_DATABASE_URL": f"sqlite:///{tmp}/shot.db",
               "VALVERIG_ADMIN_PASSWORD": ADMIN_PASSWORD, "VALVERIG_SIM_PACING": "lockstep",
               "VALVERIG_SPOOL_DIR": f"{tmp}/spool"}
        log_path = Path(tmp) / "serve.log"
        with log_path.open("wb") as log:
            # a session of its own, so that stopping it stops its embedded workers too
            proc = subprocess.Popen(
                [sys.executable, "-m", "valverig.cli", "serve", "--host", "127.0.0.1",
                 "--port", str(port)], env=env, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True)
        try:
            wait_for("the service to answer /health", lambda: healthy(f"{base}/api/v1"), 120)
            token = httpx.post(f"{base}/api/v1/auth/token", timeout=30, data={
                "username": "admin", "password": ADMIN_PASSWORD}).json()["access_token"]
            with httpx.Client(base_url=f"{base}/api/v1", timeout=30,
                              headers={"Authorization": f"Bearer {token}"}) as api:
                run_id = finished_run(api)
            capture(base, run_id, args.out)
            print(f"wrote {args.out} (run {run_id})")
        except BaseException:
            print(log_path.read_text(errors="replace")[-3000:], file=sys.stderr)
            raise
        finally:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)


if __name__ == "__main__":
    main()
