"""A unit's history and signature in a real headless Chromium against the real service and
its simulated rig in lockstep (issue 17, item 5): a technician marks a finished run as its
job's golden run on the run page (the golden badge appears); a later run of the job reports
its signature deviation; the unit's page lists both runs, plots a metric's trend, and draws
the later run's torque-against-angle signature over the golden run's (the golden run itself
over the profile's reference). No serious accessibility violation (axe-core); any console
error, page error or undeclared HTTP error fails the test."""

from __future__ import annotations

import time

import pytest

from helpers.browser import (
    ADMIN_PASSWORD,
    axe_violations,
    confirm_dialog,
    shot,
    sign_in,
    visible_text_has_null,
)

pytestmark = [pytest.mark.browser, pytest.mark.timeout(600)]


def _finished_run(api, job_id: int, timeout_s: float = 240.0) -> dict:
    r = api.post(f"/jobs/{job_id}/runs", json={"rig": "sim-1"})
    assert r.status_code == 202, r.text
    run_id = r.json()["id"]
    end = time.monotonic() + timeout_s
    while True:
        run = api.get(f"/runs/{run_id}").json()
        if run["status"] in ("finished", "aborted", "cancelled"):
            assert run["status"] == "finished", run["abort_reason"]
            return run
        assert time.monotonic() < end, f"run {run_id} still {run['status']}"
        time.sleep(0.3)


def _no_problems(page, where: str) -> None:
    problems = [f"{where}: shows {line!r}" for line in visible_text_has_null(page)]
    problems += [f"{where}: axe {v['impact']} {v['id']} ({v['help']}) at {v['nodes']}"
                 for v in axe_violations(page)]
    assert not problems, "\n".join(problems)


def test_golden_run_and_the_units_signature_in_the_browser(served_lockstep, blank_page, watch):
    page = blank_page
    base, api = served_lockstep.base, served_lockstep.api
    demo = api.get("/jobs/1").json()
    body = {k: demo[k] for k in ("profile_id", "device_id", "strategy", "sequence")}
    body.update(name="signature in the browser",
                criteria={"metrics": {"signature_deviation_pct": {"max": 2.0}}})
    r = api.post("/jobs", json=body)
    assert r.status_code == 201, r.text
    job_id, device_id = r.json()["id"], r.json()["device_id"]
    first = _finished_run(api, job_id)
    sign_in(page, base, "admin", ADMIN_PASSWORD)

    # the run page: mark it golden (confirmed), the badge appears and the button turns
    page.goto(f"{base}/runs/{first['id']}")
    page.wait_for_selector("#run-plots[data-ready='1']")
    assert page.query_selector("#run-golden") is None
    page.click("#mark-golden")
    confirm_dialog(page, title=f"Make run {first['id']} the golden run")
    page.wait_for_selector("#run-golden")
    page.wait_for_selector("#unmark-golden")
    assert api.get(f"/jobs/{job_id}").json()["golden_run_id"] == first["id"]
    page.wait_for_selector("#run-plots[data-ready='1']")
    _no_problems(page, "golden run page")
    shot(page, "run-golden")

    page.goto(f"{base}/jobs/{job_id}")
    page.wait_for_selector("#job-golden")
    assert page.inner_text("#job-golden") == f"run {first['id']}"

    second = _finished_run(api, job_id)
    # the same simulated unit and job: (close to) no deviation
    assert second["metrics"]["signature_deviation_pct"] < 0.5, second["metrics"]
    (c,) = [c for c in second["criteria_results"] if c["name"] == "signature_deviation_pct"]
    assert c["outcome"] == "pass" and second["verdict"] == "pass"
    page.goto(f"{base}/runs/{second['id']}")
    page.wait_for_selector("#run-plots[data-ready='1']")
    assert "Signature deviation from the golden run" in page.inner_text("#signature-deviation")
    assert page.query_selector("#mark-golden") is not None  # not golden: it may become so

    # the unit's page: every run, the trend, the signature over the golden run's
    page.goto(f"{base}/devices/{device_id}/history")
    page.wait_for_selector("main[data-ready='1']")
    page.wait_for_selector("#signature[data-ready='1']")
    rows = page.query_selector_all("#unit-runs tbody tr")
    listed = [int(r.get_attribute("data-run")) for r in rows]
    assert listed[:2] == [second["id"], first["id"]]  # newest first
    golden_row = page.query_selector(f"#unit-runs tr[data-run='{first['id']}']")
    assert "golden" in golden_row.inner_text()
    assert page.query_selector("#plot-trend canvas") is not None
    assert "signature_deviation_pct" in page.inner_text("#trend-metric")
    assert page.get_attribute("#signature", "data-run") == str(second["id"])
    assert page.get_attribute("#signature", "data-against") == "golden"
    assert page.query_selector("#plot-signature canvas") is not None
    caption = page.inner_text("#plot-signature-caption")
    assert f"golden run {first['id']}" in caption and "signature deviation" in caption
    _no_problems(page, "unit page")
    shot(page, "unit-history")

    # the golden run itself is drawn over the profile's reference Mref(angle)
    page.select_option("#signature-run", str(first["id"]))
    page.wait_for_selector(f"#signature[data-ready='1'][data-run='{first['id']}']")
    assert page.get_attribute("#signature", "data-against") == "reference"
    assert "reference of profile" in page.inner_text("#plot-signature-caption")
    # another metric's trend
    page.select_option("#trend-metric", "torque_rms_error_pct")
    page.wait_for_function("document.querySelector('#plot-trend-caption').textContent"
                           ".startsWith('torque_rms_error_pct')")
    _no_problems(page, "unit page, golden run's signature")

    # the device page links to the unit's history
    page.goto(f"{base}/devices/{device_id}")
    page.wait_for_selector("#device-history")
    page.click("#device-history")
    page.wait_for_selector("#signature[data-ready='1']")
    watch.check()
