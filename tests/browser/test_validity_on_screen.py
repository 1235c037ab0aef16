"""Issue 18 item 1 on screen, in a real headless Chromium: a degraded run's verdict is never
a bare PASS on its page (the validity beside it, a banner listing the reasons) or in the
archive (beside the verdict, and a filter); the page passes axe."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest

from helpers.browser import axe_violations, parked_run, set_runs

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

REASONS = ["653 control-loop overruns (1.1 % of 60000 periods)",
           "worst control period 165.0 ms"]


def test_a_degraded_pass_says_so_on_its_page_and_in_the_archive(served, page, watch):
    api = served.api
    job = api.get("/jobs").json()["items"][0]
    template = parked_run(api, job["id"])
    now = datetime.now(UTC)
    degraded, valid = set_runs(served.db_url, template["id"], [
        {"status": "finished", "verdict": "pass", "validity": "degraded",
         "validity_reasons": REASONS, "started_at": now, "finished_at": now,
         "metrics": {"torque_rms_error_pct": 1.2}},
        {"status": "finished", "verdict": "pass", "validity": "valid", "validity_reasons": [],
         "started_at": now, "finished_at": now, "metrics": {"torque_rms_error_pct": 1.1}}])
    api.post(f"/runs/{template['id']}/cancel")
    for run_id in (degraded, valid):
        watch.expect(404, f"/api/v1/runs/{run_id}/trace")
    page.goto(f"{served.base}/runs/{degraded}")
    page.wait_for_selector("main[data-ready='1']")
    heading = page.inner_text("h1")
    assert "PASS" in heading and "degraded" in page.inner_text("#run-validity")
    banner = page.inner_text("#validity-banner")
    assert f"PASS — degraded: {REASONS[0]}; {REASONS[1]}" in banner
    assert [li.inner_text() for li in page.query_selector_all("#validity-reasons li")] == \
        REASONS
    assert axe_violations(page) == []
    page.goto(f"{served.base}/runs/{valid}")
    page.wait_for_selector("main[data-ready='1']")
    assert page.query_selector("#validity-banner") is None
    assert page.query_selector("#run-validity") is None
    # the archive: the validity beside the verdict, and its filter
    page.goto(f"{served.base}/archive?validity=degraded")
    page.wait_for_selector("main[data-ready='1']")
    rows = page.query_selector_all("tr[data-run]")
    assert [r.get_attribute("data-run") for r in rows] == [str(degraded)]
    assert "degraded" in rows[0].inner_text()
    assert page.input_value("select[name=validity]") == "degraded"
    watch.check()
