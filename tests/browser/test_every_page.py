"""Every page of the frontend, for each role, in a real headless Chromium against the real
service (issue 19, items 1 and 5): no "null" (or "undefined", "NaN") text anywhere, no
serious or critical accessibility violation found by axe-core, a text alternative (a caption
in words) for every plot, a skip link to the content. Any console error, page error or
undeclared HTTP error fails the test."""

from __future__ import annotations

import time

import pytest

from helpers.browser import (
    ADMIN_PASSWORD,
    ConsoleWatch,
    axe_violations,
    shot,
    sign_in,
    visible_text_has_null,
)

pytestmark = [pytest.mark.browser, pytest.mark.timeout(600)]

PASSWORD = "every-page-password-1"


def _wait_finished(api, run_id: int, timeout_s: float = 120.0) -> dict:
    end = time.monotonic() + timeout_s
    while True:
        run = api.get(f"/runs/{run_id}").json()
        if run["status"] in ("finished", "aborted", "cancelled"):
            return run
        assert time.monotonic() < end, f"run {run_id} still {run['status']}"
        time.sleep(0.3)


@pytest.fixture(scope="module")
def site(served_lockstep):
    """A finished run, a cancelled campaign and one account per role on the lockstep
    service; the paths of every page."""
    api = served_lockstep.api
    for role in ("viewer", "technician"):
        r = api.post("/users", json={"name": f"page-{role}", "role": role, "password": PASSWORD})
        assert r.status_code in (201, 409), r.text
    job = api.get("/jobs").json()["items"][0]
    run = api.post(f"/jobs/{job['id']}/runs", json={"rig": "sim-1"}).json()
    done = _wait_finished(api, run["id"])
    assert done["status"] == "finished", done["abort_reason"]
    c = api.post("/campaigns", json={"name": "every page", "samples_per_row": 1,
                                     "perturbations": ["IV-positioner-gains"],
                                     "sequence": [{"type": "ramp", "target_deg": 10.0}]})
    assert c.status_code == 201, c.text
    api.post(f"/campaigns/{c.json()['id']}/cancel")
    dev = job["device_id"]
    prof = job["profile_id"]
    common = ["/", "/archive", "/overview", "/overview?by=operator&days=7", "/profiles",
              f"/profiles/{prof}", "/devices", f"/devices/{dev}", f"/devices/{dev}/history",
              "/jobs", f"/jobs/{job['id']}", "/lots",
              "/campaigns", f"/campaigns/{c.json()['id']}", f"/runs/{run['id']}", "/signin"]
    writer = ["/profiles/new", "/profiles/import", f"/profiles/{prof}/edit", "/devices/new",
              "/jobs/new", f"/jobs/{job['id']}/edit"]
    return {"viewer": common, "technician": common + writer,
            "admin": common + writer + ["/rigs/new", "/rigs/sim-1/edit"]}


@pytest.mark.parametrize("role", ["viewer", "technician", "admin"])
def test_every_page_reads_well_and_passes_axe(served_lockstep, browser, site, role):
    base = served_lockstep.base
    watch = ConsoleWatch()
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    page = ctx.new_page()
    watch.attach(page)
    user, password = ("admin", ADMIN_PASSWORD) if role == "admin" else (f"page-{role}", PASSWORD)
    problems: list[str] = []
    try:
        sign_in(page, base, user, password)
        for path in site[role]:
            page.goto(base + path)
            page.wait_for_selector("main[data-ready='1']")
            if path.startswith("/runs/"):
                page.wait_for_selector("#run-plots[data-ready='1']")
            if path.startswith("/jobs/") and path[6:].isdigit() and role != "viewer":
                page.wait_for_selector("#checks, #checks-wrap .error")
            for line in visible_text_has_null(page):
                problems.append(f"{role} {path}: shows {line!r}")
            for v in axe_violations(page):
                problems.append(f"{role} {path}: axe {v['impact']} {v['id']} ({v['help']}) "
                                f"at {v['nodes']}")
            # every plot has its text alternative: a figure with a caption in words
            for fig in page.query_selector_all("canvas"):
                caption = fig.evaluate("c => (c.closest('figure')?.querySelector('figcaption')"
                                       "?.textContent || '').trim()")
                if len(caption) < 10:
                    problems.append(f"{role} {path}: a plot without a caption")
                    break
            if path.startswith("/runs/"):
                shot(page, f"run-{role}")
        assert not problems, "\n".join(problems)
        watch.check()
    finally:
        ctx.close()


def test_the_skip_link_is_first_and_moves_the_focus_to_the_content(served_lockstep, browser):
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    page = ctx.new_page()
    try:
        sign_in(page, served_lockstep.base, "admin", ADMIN_PASSWORD)
        page.goto(f"{served_lockstep.base}/archive")
        page.wait_for_selector("main[data-ready='1']")
        page.keyboard.press("Tab")
        assert page.evaluate("document.activeElement.id") == "skip-link"
        assert page.is_visible("#skip-link")
        page.keyboard.press("Enter")
        assert page.evaluate("document.activeElement.id") == "main"
        assert page.url.endswith("/archive")  # no navigation, no re-render
    finally:
        ctx.close()
