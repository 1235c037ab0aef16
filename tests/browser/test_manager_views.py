"""The managers' views in a real headless Chromium against the real service (issue 19,
items 1, 6 and 7): the overview of a one-day archive spans the period chosen and its pass
rate 0-100 %, from GET /stats/runs (never the runs themselves), with aborted runs counted
and not judged; the archive says what an aborted run counts as and shows it no RMS error;
times are shown in the browser's zone or the one chosen, always with their offset."""

from __future__ import annotations

import re
import time
from datetime import UTC, datetime, timedelta
from urllib.parse import unquote
from zoneinfo import ZoneInfo

import pytest

from helpers.browser import ADMIN_PASSWORD, ConsoleWatch, parked_run, set_runs, shot, sign_in

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

METRICS = {"torque_rms_error_pct": 1.5, "torque_peak_error_pct": 8.0}


@pytest.fixture(scope="module")
def one_day(served):
    """Runs of one day (two hours ago) of a job of their own: 3 pass, 1 fail, 2 aborted
    (with partial metrics), 1 cancelled (copies of a run queued on the parked rig for the
    demo job, then cancelled)."""
    api = served.api
    job = api.get(f"/jobs/{api.get('/jobs').json()['items'][0]['id']}").json()
    r = api.post("/jobs", json={**{k: job[k] for k in ("profile_id", "device_id", "strategy",
                                                        "sequence", "criteria",
                                                        "controller_overrides")},
                               "name": "one-day overview"})
    assert r.status_code == 201, r.text
    jid = r.json()["id"]
    template = parked_run(api, job["id"])
    at = datetime.now(UTC) - timedelta(hours=2)
    rows = []
    kinds = [("finished", "pass", 1.0), ("finished", "pass", 2.0), ("finished", "pass", 3.0),
             ("finished", "fail", 9.0), ("aborted", None, 50.0), ("aborted", None, 70.0),
             ("cancelled", None, None)]
    for k, (status, verdict, rms) in enumerate(kinds):
        q = at + timedelta(minutes=k)
        rows.append({"job_id": jid, "status": status, "verdict": verdict, "queued_at": q,
                     "started_at": q, "finished_at": q + timedelta(seconds=30),
                     "metrics": {**METRICS, "torque_rms_error_pct": rms} if rms else None,
                     "abort_reason": "over-torque: 8100 N·m above the device's 7500 N·m"
                     if status == "aborted" else None})
    ids = set_runs(served.db_url, template["id"], rows)
    assert api.post(f"/runs/{template['id']}/cancel").status_code == 200
    return {"job": jid, "ids": ids, "template": template["id"]}


def test_overview_of_one_day_spans_the_period_and_reads_the_stats(served, browser, one_day):
    watch = ConsoleWatch()
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    page = ctx.new_page()
    watch.attach(page)
    asked: list[str] = []
    page.on("request", lambda q: asked.append(q.url) if "/api/v1/" in q.url else None)
    try:
        sign_in(page, served.base, "admin", ADMIN_PASSWORD)
        asked.clear()
        t_open = time.time()
        page.goto(f"{served.base}/overview?by=job&days=7")
        page.wait_for_selector("main[data-ready='1']")
        page.wait_for_selector("#plot-pass-rate .plot-canvas[data-x-max]")
        page.wait_for_selector("#plot-rms-error .plot-canvas[data-x-max]")
        # aggregated by the service: the overview never downloads the runs
        assert any("/api/v1/stats/runs?" in u for u in asked), asked
        assert not [u for u in asked if re.search(r"/api/v1/runs(\?|$)", u)], asked
        canvas = page.locator("#plot-pass-rate .plot-canvas")
        x0, x1 = (float(canvas.get_attribute(f"data-x-{k}")) for k in ("min", "max"))
        # the time axis spans the 7 days chosen (not years around one point)
        assert abs(x1 - t_open) < 120 and abs((x1 - x0) - 7 * 86400) < 120, (x0, x1, t_open)
        assert [float(canvas.get_attribute(f"data-y-{k}")) for k in ("min", "max")] == [0, 100]
        rms = page.locator("#plot-rms-error .plot-canvas")
        assert abs(float(rms.get_attribute("data-x-max")) - x1) < 1
        row = page.locator("#overview-table tr", has_text="one-day overview")
        cells = [c.strip() for c in row.locator("td").all_inner_texts()]
        # runs 7 (every status), finished 4, aborted 2, cancelled 1, pass 3, marginal 0,
        # fail 1, pass rate of the judged 75 %, RMS of the finished only: mean 3.75, max 9
        assert cells[:8] == ["7", "4", "2", "1", "3", "0", "1", "75 %"], cells
        assert cells[8] == "3.75" and cells[10] == "9", cells
        said = page.inner_text("#overview-period")
        assert "aborted or cancelled run is counted but not judged" in said
        caption = page.inner_text("#plot-pass-rate figcaption")
        assert "one-day overview" in caption and "75 %" in caption
        href = page.get_attribute("#export-stats-csv", "href")
        csv_text = page.request.get(served.base + href).text()
        assert csv_text.splitlines()[0].startswith("group,group_id,bucket_start")
        assert "one-day overview" in csv_text
        shot(page, "overview-one-day")
        watch.check()
    finally:
        ctx.close()


def test_archive_shows_an_aborted_run_unjudged_and_times_in_the_chosen_zone(served, browser,
                                                                            one_day):
    watch = ConsoleWatch()
    ctx = browser.new_context(viewport={"width": 1280, "height": 900},
                              timezone_id="America/New_York")
    page = ctx.new_page()
    watch.attach(page)
    try:
        sign_in(page, served.base, "admin", ADMIN_PASSWORD)
        page.goto(f"{served.base}/archive?job={one_day['job']}&status=aborted")
        page.wait_for_selector("#archive tbody tr")
        row = page.locator(f"#archive tr[data-run='{one_day['ids'][4]}']")
        cells = row.locator("td").all_inner_texts()
        assert cells[2].strip() == "not judged" and cells[-1].strip() == "–", cells
        assert "not judged" in page.inner_text("#archive-legend")
        # the browser's zone, with the offset (New York in winter or summer)
        assert re.search(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d -0[45]:00", cells[8]), cells[8]
        # another zone, chosen in the header: every time follows, with its offset
        page.select_option("#tz-select", "Asia/Tokyo")
        page.wait_for_selector(f"#archive tr[data-run='{one_day['ids'][4]}']")
        page.wait_for_selector("main[data-ready='1']")
        cells = page.locator(f"#archive tr[data-run='{one_day['ids'][4]}'] td").all_inner_texts()
        assert cells[8].strip().endswith("+09:00"), cells[8]
        queued = served.api.get(f"/runs/{one_day['ids'][4]}").json()["queued_at"]
        tokyo = datetime.fromisoformat(queued).astimezone(ZoneInfo("Asia/Tokyo"))
        assert cells[8].strip() == tokyo.strftime("%Y-%m-%d %H:%M:%S +09:00")
        # the filter's times are read in that zone too
        page.fill("[name=since]", tokyo.strftime("%Y-%m-%dT%H:%M"))
        page.click("#archive-apply")
        page.wait_for_url(re.compile(r"since="))
        since = re.search(r"since=([^&]+)", page.url).group(1)
        assert datetime.fromisoformat(unquote(since).replace("Z", "+00:00")) == \
            tokyo.replace(second=0, microsecond=0).astimezone(UTC)
        watch.expect(404, f"/api/v1/runs/{one_day['ids'][4]}/trace")  # set up without a trace
        page.goto(f"{served.base}/runs/{one_day['ids'][4]}")
        page.wait_for_selector("#abort-reason")
        assert "+09:00" in page.inner_text("#run-identity")
        watch.check()
    finally:
        ctx.close()
