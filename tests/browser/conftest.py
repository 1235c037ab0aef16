"""Browser-test fixtures: the real service (``valverig serve`` with its embedded simulated
worker, real-time pacing, a temporary SQLite database) and the system's headless Chromium
driven by Playwright. Never a browser download: without /usr/bin/chromium the tests are
skipped with the reason, or fail when ``VALVERIG_REQUIRE_BROWSER=1`` (CI)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from browser_kit import ADMIN_PASSWORD, CHROMIUM, CHROMIUM_ARGS, REPO


def _unavailable(reason: str) -> None:
    if os.environ.get("VALVERIG_REQUIRE_BROWSER") == "1":
        pytest.fail(f"the browser tests are required (VALVERIG_REQUIRE_BROWSER=1): {reason}")
    pytest.skip(f"browser tests skipped: {reason}")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Served:
    base: str
    api: httpx.Client
    log: Path
    db_url: str  # the service's SQLite database, for tests that set up state directly


@pytest.fixture(scope="session")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    yield from _serve(tmp_path_factory, "realtime")


@pytest.fixture(scope="session")
def served_lockstep(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    """The same service with its simulated worker in lockstep: long test-type runs finish as
    fast as the CPU allows and cannot go stale on a loaded machine."""
    yield from _serve(tmp_path_factory, "lockstep")


def _serve(tmp_path_factory: pytest.TempPathFactory, pacing: str) -> Iterator[Served]:
    if not (REPO / "frontend" / "node_modules" / "uplot" / "dist").is_dir():
        _unavailable("uPlot is not installed in frontend/node_modules (run `make install`)")
    tmp = tmp_path_factory.mktemp("served")
    port = _free_port()
    db_url = f"sqlite:///{tmp / 'v.db'}"
    env = {**os.environ, "VALVERIG_DATABASE_URL": db_url,
           "VALVERIG_ADMIN_PASSWORD": ADMIN_PASSWORD, "VALVERIG_SIM_PACING": pacing}
    log = tmp / "serve.log"
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "valverig.cli", "serve", "--port",
                                 str(port)], env=env, stdout=out, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        end = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{base}/api/v1/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > end or proc.poll() is not None:
                raise AssertionError("the service did not start:\n" + log.read_text()[-3000:])
            time.sleep(0.25)
        tok = httpx.post(f"{base}/api/v1/auth/token",
                         data={"username": "admin", "password": ADMIN_PASSWORD}).json()
        api = httpx.Client(base_url=f"{base}/api/v1", timeout=20,
                           headers={"Authorization": f"Bearer {tok['access_token']}"})
        yield Served(base, api, log, db_url)
        api.close()
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    if not os.path.exists(CHROMIUM):
        _unavailable(f"{CHROMIUM} is missing (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as err:
        _unavailable(f"the playwright package is missing: {err}")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()
