"""Issue 7 in a real headless Chromium against the real service and its simulated rig: the
job editor's test-type templates with the expanded sequence and its duration previewed; the
sizing and stability checks on the job page (an undersized device refused, then overridden
with a reason); calibrations and their due dates on the rig page (added through the form);
step-response, hysteresis-loop and endurance-trend results on the run page (the service's
simulated worker in lockstep); the calibration
state on the run page and in the PDF report. Any console error, page error, dialog or
undeclared HTTP error fails the test."""

from __future__ import annotations

import io
import json
import re
import time
from datetime import UTC, datetime, timedelta

import pytest
from pypdf import PdfReader

from helpers.browser import ADMIN_PASSWORD, confirm_dialog, shot, sign_in

pytestmark = [pytest.mark.browser, pytest.mark.timeout(400)]

STEPS = [{"type": "step_series", "positions_deg": [45.0], "step_sizes_pct": [2.0, 5.0],
          "directions": ["up"], "settle_s": 2.0, "reversal_s": 1.5}]
LOOP = [{"type": "ramp_loop", "from_deg": 40.0, "to_deg": 50.0, "speed_deg_s": 2.0,
         "hold_s": 1.5}]
ENDURANCE = [{"type": "cycles", "count": 3, "dwell_s": 1.5, "steps": [
    {"type": "ramp", "target_deg": 90.0, "speed_deg_s": 12.0},
    {"type": "hold", "duration_s": 1.5},
    {"type": "ramp", "target_deg": 0.0, "speed_deg_s": 12.0}]}]


@pytest.fixture()
def page(browser, watch):
    ctx = browser.new_context(viewport={"width": 1280, "height": 900}, accept_downloads=True)
    p = ctx.new_page()
    watch.attach(p)
    yield p
    ctx.close()


def _ids(api) -> tuple[int, int]:
    prof = next(p for p in api.get("/profiles", params={"limit": 500}).json()["items"]
                if p["name"] == "paper-nominal")
    dev = next(d for d in api.get("/devices", params={"limit": 500}).json()["items"]
               if d["serial"] == "DEMO-SY-5000")
    return prof["id"], dev["id"]


def _job(api, name: str, sequence: list, profile: int, device: int) -> int:
    r = api.post("/jobs", json={"name": name, "profile_id": profile, "device_id": device,
                                "strategy": "pressure_limitation", "sequence": sequence,
                                "criteria": {"metrics": {"torque_margin_min": {"min": 1.0}}}
                                if name == "ui endurance" else {}})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _wait_finished(api, run_id: int, timeout_s: float = 150.0) -> dict:
    end = time.monotonic() + timeout_s
    while True:
        run = api.get(f"/runs/{run_id}").json()
        if run["status"] in ("finished", "aborted", "cancelled"):
            assert run["status"] == "finished", run["abort_reason"]
            return run
        assert time.monotonic() < end, f"run {run_id} still {run['status']}"
        time.sleep(0.5)


def test_test_types_checks_and_calibrations_in_the_browser(served_lockstep, page, watch):
    served = served_lockstep
    base, api = served.base, served.api
    profile, device = _ids(api)
    sign_in(page, base, "admin", ADMIN_PASSWORD)

    # the job editor: a template, its expanded sequence and duration previewed
    page.goto(f"{base}/jobs/new")
    page.wait_for_selector("#job-form")
    page.select_option("[name=profile_id]", str(profile))
    page.fill("[name=sequence]", "[]")
    expected = api.post("/jobs/sequence-preview", json={
        "profile_id": profile, "sequence": [{"type": "ramp_loop", "from_deg": 20,
                                             "to_deg": 70, "speed_deg_s": 0.5,
                                             "hold_s": 2}]}).json()
    page.click("#sequence-templates [data-template=ramp_loop]")
    # the preview of the sequence before the template may still be shown: wait for this one
    page.wait_for_function("([sel, text]) => (document.querySelector(sel)?.textContent || '')"
                           ".includes(text)",
                           arg=["#preview-duration", f"{expected['duration_s']:.6g} s"],
                           timeout=60_000)
    page.wait_for_selector("#preview-plot canvas")
    assert f"{expected['duration_s']:.6g} s" in page.inner_text("#preview-duration")
    assert "loop" in page.text_content("#preview-segments")
    shot(page, "job-editor-preview")
    watch.expect(422, "/api/v1/jobs/sequence-preview")
    page.fill("[name=sequence]", '[{"type": "ramp_loop", "from_deg": 50, "to_deg": 120}]')
    page.wait_for_selector("#preview-error")
    assert "to_deg" in page.inner_text("#preview-error")
    page.fill("[name=name]", "ui steps")
    page.fill("[name=sequence]", json.dumps(STEPS))
    page.fill("[name=criteria]", "{}")
    page.click("#job-save")
    page.wait_for_url(re.compile(r"/jobs/\d+$"))
    steps_job = int(page.url.rsplit("/", 1)[1])
    page.wait_for_selector("#checks #sizing-verdict")
    assert page.inner_text("#sizing-verdict") == "OK"
    assert page.inner_text("#reach-verdict") == "OK"
    assert page.inner_text("#stability-verdict") in ("STABLE", "MARGINAL")
    assert len(page.query_selector_all("#sizing-points tbody tr")) == 6
    assert page.is_hidden("#override")
    shot(page, "job-checks")

    # calibrations on the rig page: one through the form, then an expired one
    today = datetime.now(UTC).date()
    page.goto(f"{base}/")
    form = page.wait_for_selector("#cal-form-sim-1")
    form.query_selector("[name=sensor]").select_option("torque_transducer")
    form.query_selector("[name=certificate_id]").fill("TT-2026-001")
    form.query_selector("[name=calibrated_on]").fill(str(today - timedelta(days=30)))
    form.query_selector("[name=due_on]").fill(str(today + timedelta(days=335)))
    form.query_selector("button[type=submit]").click()
    page.wait_for_selector(".calibrations[data-rig=sim-1] td:text('TT-2026-001')")
    assert "incomplete" in page.inner_text(".calibrations[data-rig=sim-1] [data-role=cal-state]")
    r = api.post("/rigs/sim-1/calibrations", json={
        "sensor": "angle_encoder", "certificate_id": "AE-OLD",
        "calibrated_on": str(today - timedelta(days=400)),
        "due_on": str(today - timedelta(days=2))})
    assert r.status_code == 201, r.text
    page.reload()
    page.wait_for_selector(".calibrations[data-rig=sim-1] td:text('AE-OLD')")
    assert page.inner_text(".calibrations[data-rig=sim-1] [data-role=cal-state]") == "expired"
    shot(page, "rig-calibrations")

    # an undersized device: refused on the job page, then queued with an override and reason
    small = api.post("/devices", json={
        "serial": "UI-SMALL", "model": "SY-4000", "manufacturer": "ACME",
        "actuator_type": "scotch_yoke", "rated_torque_nm": 4000.0,
        "max_allowable_torque_nm": 7500.0, "supply_pressure_bar": 6.0,
        "simulation": {}}).json()["id"]
    small_job = _job(api, "ui undersized", [{"type": "hold", "duration_s": 0.5}], profile,
                     small)
    page.goto(f"{base}/jobs/{small_job}")
    page.wait_for_selector("#sizing-verdict")
    assert page.inner_text("#sizing-verdict") == "UNDERSIZED"
    assert page.is_visible("#override") and "sizing" in page.inner_text("#override-why")
    assert page.query_selector_all("#sizing-points tr.fail")
    watch.expect(422, f"/api/v1/jobs/{small_job}/runs")
    page.select_option("#run-rig", "sim-1")
    page.click("#start-run")
    confirm_dialog(page)
    page.wait_for_selector("#banner:not([hidden])")
    assert "undersized" in page.inner_text("#banner")
    page.check("#override-check")
    page.fill("#override-reason", "browser test waiver")
    page.click("#start-run")
    confirm_dialog(page)
    page.wait_for_url(re.compile(r"/runs/\d+$"))
    small_run = int(page.url.rsplit("/", 1)[1])
    page.wait_for_selector("#run-overridden")
    assert "browser test waiver" in page.inner_text("#run-overridden")
    _wait_finished(api, small_run)

    # the three test types run on the simulated rig (real time), then their results
    loop_job = _job(api, "ui loop", LOOP, profile, device)
    end_job = _job(api, "ui endurance", ENDURANCE, profile, device)
    runs = [api.post(f"/jobs/{j}/runs", json={"rig": "sim-1"}).json()["id"]
            for j in (steps_job, loop_job, end_job)]
    done = [_wait_finished(api, r) for r in runs]
    assert len(done[0]["metrics"]["steps"]) == 4
    assert done[1]["metrics"]["dead_band_hysteresis_pct"] is not None
    assert done[2]["metrics"]["cycles_completed"] == 3

    page.goto(f"{base}/runs/{runs[0]}")
    page.wait_for_selector("#step-plot canvas", timeout=30_000)
    assert len(page.query_selector_all("#step-table tbody tr")) == 4
    # the overlay: each step as a fraction of its commanded change, steps that did not move
    # left out and named, the axis saying so (issue 19)
    caption = page.inner_text("#step-plot figcaption")
    assert "as fractions of the commanded step" in caption, caption
    moved = [s for s in done[0]["metrics"]["steps"]
             if abs(s["realised_step_pct"]) >= 0.25 * abs(s["commanded_step_pct"])]
    assert caption.startswith(f"{len(moved)} step response(s)") or "did not move" in caption
    assert "expired" in page.inner_text("#run-calibration")
    shot(page, "run-steps")
    page.goto(f"{base}/runs/{runs[1]}")
    page.wait_for_selector("#loop-plot canvas", timeout=30_000)
    assert page.query_selector_all("#loop-table tbody tr")
    shot(page, "run-loop")
    page.goto(f"{base}/runs/{runs[2]}")
    page.wait_for_selector("#endurance-plot canvas", timeout=30_000)
    assert "cycles completed 3" in page.inner_text("#endurance-summary")
    shot(page, "run-endurance")

    pdf = api.get(f"/runs/{runs[2]}/report.pdf")
    assert pdf.status_code == 200
    text = "".join(p.extract_text() for p in PdfReader(io.BytesIO(pdf.content)).pages)
    assert "calibration" in text and "EXPIRED" in text
    watch.check()
