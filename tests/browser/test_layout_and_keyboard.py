"""Empty, loading and small screens, and the keyboard, in a real headless Chromium against the
real service (issue 19, items 4 and 5): the run page at 390 px wide does not scroll sideways
(its SHA-256 lines wrap) and the archive's table scrolls inside its card; the archive and the
campaign list say when they are empty; a request slower than 300 ms shows that it is loading;
the archive's sort headers are buttons a keyboard operates, with aria-sort."""

from __future__ import annotations

import re
import time

import pytest

from helpers.browser import ADMIN_PASSWORD, ConsoleWatch, shot, sign_in

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def finished_run(served_lockstep) -> int:
    api = served_lockstep.api
    job = api.get("/jobs").json()["items"][0]
    run = api.post(f"/jobs/{job['id']}/runs", json={"rig": "sim-1"}).json()
    end = time.monotonic() + 120
    while api.get(f"/runs/{run['id']}").json()["status"] not in ("finished", "aborted",
                                                                  "cancelled"):
        assert time.monotonic() < end
        time.sleep(0.3)
    # the PDF report makes one more artifact with its SHA-256
    assert api.get(f"/runs/{run['id']}/report.pdf").status_code == 200
    return run["id"]


def _page(browser, served, width: int, height: int = 844):
    ctx = browser.new_context(viewport={"width": width, "height": height})
    page = ctx.new_page()
    watch = ConsoleWatch()
    watch.attach(page)
    sign_in(page, served.base, "admin", ADMIN_PASSWORD)
    return ctx, page, watch


def _sideways(page) -> int:
    return page.evaluate("document.documentElement.scrollWidth"
                         " - document.documentElement.clientWidth")


def test_a_phone_width_run_page_and_archive_do_not_scroll_sideways(served_lockstep, browser,
                                                                   finished_run):
    ctx, page, watch = _page(browser, served_lockstep, 390)
    try:
        page.goto(f"{served_lockstep.base}/runs/{finished_run}")
        page.wait_for_selector("#run-plots[data-ready='1']")
        page.wait_for_selector("#artifact-hashes code[data-kind='report.pdf']")
        assert _sideways(page) <= 0, f"the run page scrolls sideways by {_sideways(page)} px"
        code = page.query_selector("#artifact-hashes code[data-kind='report.pdf']")
        box = code.bounding_box()
        assert box["x"] + box["width"] <= 390, box  # the 64 hex digits wrap
        shot(page, "run-390px")
        page.goto(f"{served_lockstep.base}/archive")
        page.wait_for_selector("#archive tbody tr")
        assert _sideways(page) <= 0, f"the archive scrolls sideways by {_sideways(page)} px"
        wrap = page.query_selector(".table-card .table-wrap")
        assert wrap.evaluate("w => w.scrollWidth > w.clientWidth")  # it scrolls inside its card
        assert wrap.get_attribute("tabindex") == "0"  # and a keyboard can scroll it
        shot(page, "archive-390px")
        watch.check()
    finally:
        ctx.close()


def test_empty_lists_say_so(served_lockstep, browser):
    ctx, page, watch = _page(browser, served_lockstep, 1280, 900)
    try:
        page.goto(f"{served_lockstep.base}/archive?job=2147483647")
        page.wait_for_selector("#archive-empty")
        assert "No run matches these filters" in page.inner_text("#archive-empty")
        assert page.query_selector("#archive") is None
        assert page.query_selector("#export-csv") is None

        def empty(route):
            route.fulfill(status=200, content_type="application/json",
                          body='{"items": [], "total": 0, "limit": 100, "offset": 0}')
        page.route(re.compile(r"/api/v1/campaigns\?limit=100$"), empty)
        page.goto(f"{served_lockstep.base}/campaigns")
        page.wait_for_selector("#campaigns-empty")
        assert "No campaign yet" in page.inner_text("#campaigns-empty")
        assert page.query_selector("#campaigns") is None
        watch.check()
    finally:
        ctx.close()


class _Held:
    """A route handler that holds the requests until :meth:`release` (never a sleep in the
    handler: it runs in the test's own thread, which would then see the answer arrive before
    it looked at the loading state)."""

    def __init__(self) -> None:
        self.routes: list = []
        self.released = False

    def __call__(self, route) -> None:
        if self.released:
            route.continue_()
        else:
            self.routes.append(route)

    def release(self) -> None:
        self.released = True
        for r in self.routes:
            r.continue_()
        self.routes.clear()


def test_slow_requests_show_that_they_are_loading(served_lockstep, browser):
    ctx, page, watch = _page(browser, served_lockstep, 1280, 900)
    try:
        job = served_lockstep.api.get("/jobs").json()["items"][0]
        checks = _Held()
        page.route(re.compile(r"/api/v1/jobs/\d+/checks\?"), checks)
        page.goto(f"{served_lockstep.base}/jobs/{job['id']}")
        loading = page.wait_for_selector("#checks-loading:not([hidden])", timeout=20_000)
        assert "Checking the job on sim-1" in loading.inner_text()
        assert page.get_attribute("#checks-wrap", "aria-busy") == "true"
        checks.release()
        page.wait_for_selector("#checks")
        assert page.query_selector("#checks-loading") is None
        assert page.get_attribute("#checks-wrap", "aria-busy") is None
        page.unroute(re.compile(r"/api/v1/jobs/\d+/checks\?"))
        # any page's own request: the page-wide indicator
        runs = _Held()
        page.route(re.compile(r"/api/v1/runs\?"), runs)
        page.goto(f"{served_lockstep.base}/archive")
        page.wait_for_selector("#busy:not([hidden])", timeout=20_000)
        runs.release()
        page.wait_for_selector("main[data-ready='1']")
        page.wait_for_selector("#busy", state="hidden")
        watch.check()
    finally:
        page.unroute_all(behavior="ignoreErrors")
        ctx.close()


def test_archive_sorts_from_the_keyboard(served_lockstep, browser, finished_run):
    ctx, page, watch = _page(browser, served_lockstep, 1280, 900)
    try:
        page.goto(f"{served_lockstep.base}/archive")
        page.wait_for_selector("#archive tbody tr")
        heads = page.query_selector_all("#archive th.sortable")
        assert len(heads) == 6
        for th in heads:
            assert th.query_selector("button.sort") is not None
            assert th.get_attribute("aria-sort") in ("none", "ascending", "descending")
        assert page.get_attribute("th[data-sort=queued_at]", "aria-sort") == "descending"
        page.focus("th[data-sort=id] button")
        page.keyboard.press("Enter")
        page.wait_for_url(re.compile(r"sort=-id"))
        page.wait_for_selector("th[data-sort=id][aria-sort=descending]")
        assert page.get_attribute("th[data-sort=queued_at]", "aria-sort") == "none"
        page.focus("th[data-sort=id] button")
        page.keyboard.press("Space")
        page.wait_for_url(re.compile(r"sort=id(&|$)"))
        page.wait_for_selector("th[data-sort=id][aria-sort=ascending]")
        ids = [int(r.get_attribute("data-run"))
               for r in page.query_selector_all("#archive tbody tr")]
        assert ids == sorted(ids)
        watch.check()
    finally:
        ctx.close()
