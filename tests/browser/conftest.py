"""Browser-test fixtures: the real service (``valverig serve`` with its embedded simulated
worker, real-time pacing, a temporary SQLite database) and the system's headless Chromium
driven by Playwright. Never a browser download: without /usr/bin/chromium the tests are
skipped with the reason, or fail when ``VALVERIG_REQUIRE_BROWSER=1`` (CI)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from helpers.browser import (
    ADMIN_PASSWORD,
    CHROMIUM,
    CHROMIUM_ARGS,
    REPO,
    ConsoleWatch,
    sign_in,
)
from helpers.served import serve


def _unavailable(reason: str) -> None:
    if os.environ.get("VALVERIG_REQUIRE_BROWSER") == "1":
        pytest.fail(f"the browser tests are required (VALVERIG_REQUIRE_BROWSER=1): {reason}")
    pytest.skip(f"browser tests skipped: {reason}")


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
    with serve(tmp_path_factory.mktemp("served"), worker=True, pacing=pacing) as app:
        api = httpx.Client(base_url=app.api, timeout=20,
                           headers={"Authorization": f"Bearer {app.admin_token()}"})
        yield Served(app.base, api, app.log_path, app.database_url)
        api.close()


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


@pytest.fixture()
def watch() -> ConsoleWatch:
    """Every console error and page error of the test's pages (it fails the test)."""
    return ConsoleWatch()


@contextlib.contextmanager
def _new_page(browser, watch: ConsoleWatch) -> Iterator[object]:
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    p = ctx.new_page()
    watch.attach(p)
    try:
        yield p
    finally:
        # a poll caught in a route handler as the page closes must not fail the next test
        p.unroute_all(behavior="ignoreErrors")
        ctx.close()


@pytest.fixture()
def page(browser, served, watch):
    """A page of the served app signed in as the admin (a test file may define its own)."""
    with _new_page(browser, watch) as p:
        sign_in(p, served.base, "admin", ADMIN_PASSWORD)
        yield p


@pytest.fixture()
def lockstep_page(browser, served_lockstep, watch):
    """A page of the lockstep served app signed in as the admin."""
    with _new_page(browser, watch) as p:
        sign_in(p, served_lockstep.base, "admin", ADMIN_PASSWORD)
        yield p


@pytest.fixture()
def blank_page(browser, watch):
    """A page nobody is signed in on (the test signs in where and as whom it needs)."""
    with _new_page(browser, watch) as p:
        yield p
