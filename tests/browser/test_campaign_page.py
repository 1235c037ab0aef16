"""The campaign page in a real headless Chromium against the real service, whose embedded
compute worker runs the campaign: "check robustness first" on a job starts a campaign for its
profile and device (cancelled here, to keep the suite short); a small campaign runs to the end
and its page shows Tables IV and V in the paper's layout with colour-coded verdicts beside
the paper's, box plots of the degradation, the nominal traces and the PDF report."""

from __future__ import annotations

import io
import json
import re
import time

import pytest
from pypdf import PdfReader

from helpers.browser import ADMIN_PASSWORD, ConsoleWatch, shot, sign_in

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

SHORT = [{"type": "ramp", "target_deg": 15.0}]


@pytest.fixture()
def page(browser):
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    p = ctx.new_page()
    yield p
    ctx.close()


def test_campaign_page(served, page):
    watch = ConsoleWatch()
    watch.attach(page)
    base = served.base
    sign_in(page, base, "admin", ADMIN_PASSWORD)
    job = served.api.get("/jobs").json()["items"][0]
    # "check robustness first" on the job page
    page.goto(f"{base}/jobs/{job['id']}")
    page.click("#check-robustness")
    page.wait_for_url(f"{base}/campaigns/*")
    page.wait_for_selector("#table-IV")
    cid = int(page.url.rstrip("/").rsplit("/", 1)[1])
    c = served.api.get(f"/campaigns/{cid}").json()
    assert c["job_id"] == job["id"] and c["device_id"] == job["device_id"]
    assert c["profile_id"] == job["profile_id"]
    assert page.locator("#table-IV tbody tr").count() == 4
    assert page.locator("#table-V tbody tr").count() == 4
    assert page.locator("#campaign-progress").is_visible()
    page.click("#campaign-cancel")
    page.wait_for_selector(".badge.cancelled")
    # a small campaign, run by the service's compute worker
    r = served.api.post("/campaigns", json={
        "name": "browser", "perturbations": ["IV-positioner-gains", "V-valve-bandwidth"],
        "samples_per_row": 3, "sequence": SHORT, "chunk_size": 6})
    assert r.status_code == 201, r.text
    cid = r.json()["id"]
    reloads: list[float] = []
    page.on("request", lambda q: reloads.append(time.monotonic())
            if q.method == "GET" and q.url.endswith(f"/api/v1/campaigns/{cid}") else None)
    t_open = time.monotonic()
    page.goto(f"{base}/campaigns/{cid}")
    page.wait_for_selector("#table-IV")
    text = page.inner_text("#campaign-progress")
    assert "simulations" in text and " runs" not in text, text  # the units are simulations
    end = time.monotonic() + 180
    while served.api.get(f"/campaigns/{cid}").json()["status"] != "finished":
        assert time.monotonic() < end, "the campaign did not finish"
        time.sleep(0.5)
    # the page follows the SSE progress to the end by itself
    page.wait_for_selector(".badge.finished", timeout=30_000)
    # progress events move the bar; the whole campaign is reloaded at most every 5 s and
    # once at the end (not for every event)
    elapsed = time.monotonic() - t_open
    assert len(reloads) <= 2 + elapsed / 5.0, (len(reloads), elapsed)
    page.wait_for_selector("#nominal-traces .uplot")
    assert page.locator("#nominal-traces .uplot").count() == 2
    row = page.locator("#table-IV tr[data-row='IV-positioner-gains']")
    cells = row.locator("td.band")
    assert cells.count() == 4  # ours and the paper's, per strategy
    classes = [cells.nth(i).get_attribute("class") for i in range(4)]
    assert all("band-pending" not in k for k in classes), classes
    assert "band-very_sensitive" in classes[1] and "band-robust" in classes[3]  # the paper
    assert page.locator(".boxplot[data-table='IV'] g.box").count() == 2
    assert page.locator(".boxplot[data-table='V'] g.box").count() == 2
    done = page.locator("#campaign-progress").inner_text()
    assert "3 runs" not in done and "simulations" in done
    # finished: no ETA at all (not "ETA 0.0 s")
    assert "ETA" not in done and "left" not in done and "finishing" not in done, done
    # while one runs, its ETA counts down between the server's updates (here: none come)
    running = served.api.get(f"/campaigns/{cid}").json()
    running.update(status="running", finished_at=None, progress={
        **running["progress"], "units_done": 2, "fraction": 2 / running["progress"]["units_total"],
        "eta_s": 100.0, "status": "running"})
    page.route(f"{base}/api/v1/campaigns/{cid}", lambda r: r.fulfill(
        status=200, content_type="application/json", body=json.dumps(running)))
    page.route(f"{base}/api/v1/campaigns/{cid}/events", lambda r: r.fulfill(status=204))
    page.goto(f"{base}/campaigns/{cid}")
    page.wait_for_selector("#campaign-progress [data-role=eta]:text('left')")
    first = page.inner_text("#campaign-progress [data-role=eta]")
    time.sleep(2.5)
    later = page.inner_text("#campaign-progress [data-role=eta]")
    seconds = [float(re.search(r"([\d.]+) s left", t).group(1)) for t in (first, later)]
    assert seconds[1] < seconds[0] - 1, (first, later)
    page.unroute(f"{base}/api/v1/campaigns/{cid}")
    page.unroute(f"{base}/api/v1/campaigns/{cid}/events")
    shot(page, "campaign")
    href = page.get_attribute("#campaign-report", "href")
    pdf = page.request.get(f"{base}{href}")
    assert pdf.status == 200
    text = "\n".join(p.extract_text() for p in PdfReader(io.BytesIO(pdf.body())).pages)
    assert "Table IV" in text and "Table V" in text
    # the list shows both campaigns
    page.goto(f"{base}/campaigns")
    page.wait_for_selector("#campaigns")
    assert page.locator("#campaigns tbody tr").count() >= 2
    watch.check()
