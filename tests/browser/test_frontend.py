"""The frontend in a real headless Chromium against the real service and its simulated rig:
sign in, import a CSV profile (errors next to the rows first), create a job (inline 422
messages first), start a run, watch the live plot receive data, see the verdict, zoom, open
the run from the archive, download CSV, MDF4 and PDF and check each with its library; a
viewer sees no write buttons; a profile named like markup renders as text; tablet width.
Any console error, page error, dialog or undeclared HTTP error fails the test."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import re
import time

import pytest
from asammdf import MDF
from pypdf import PdfReader

from helpers.browser import ADMIN_PASSWORD, confirm_dialog, shot, sign_in

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

XSS_NAME = "<img src=x onerror=alert(1)>"
SEQUENCE = [{"type": "hold", "duration_s": 0.5},
            {"type": "ramp", "target_deg": 30, "speed_deg_s": 10},
            {"type": "ramp", "target_deg": 0, "speed_deg_s": 10}]
CRITERIA = {"torque_rms_error_pct": {"max": 20, "marginal_above": 10},
            "final_position_error_deg": {"max": 3}}


def _profile_csv() -> str:
    # the paper's bathtub shape at 1-deg steps, 0..90 deg
    rows = ["angle_deg,opening_torque_nm,closing_torque_nm"]
    for a in range(91):
        u = a / 90
        rows.append(f"{a},{1600 + 3400 * (1 - u) ** 2 + 2400 * u ** 3:.1f},"
                    f"{1600 + 3400 * (1 - u) ** 3 + 1600 * u ** 2:.1f}")
    return "\n".join(rows) + "\n"


@pytest.fixture()
def page(browser, watch):
    ctx = browser.new_context(viewport={"width": 1280, "height": 800}, accept_downloads=True)
    p = ctx.new_page()
    watch.attach(p)
    yield p
    ctx.close()


def test_the_technicians_day_and_the_managers_archive(served, page, watch, tmp_path):
    base = served.base
    page.goto(f"{base}/runs/1")  # a deep link before signing in: the sign-in, then back
    page.wait_for_selector("#signin-form")
    shot(page, "signin")
    page.fill("#username", "admin")
    page.fill("#password", "wrong password")
    watch.expect(401, "/api/v1/auth/session")
    page.click("#signin-submit")
    page.wait_for_selector("#banner:not([hidden])")
    assert "wrong" in page.inner_text("#banner")
    page.fill("#password", ADMIN_PASSWORD)
    page.click("#signin-submit")
    page.wait_for_selector("#who-role")
    assert page.inner_text("#who-name") == "admin" and page.inner_text("#who-role") == "admin"
    watch.expect(404, "/api/v1/runs/1")  # back at the deep link: no run 1 yet, said plainly
    page.wait_for_selector("#banner:not([hidden])")
    assert "Not found" in page.inner_text("#banner")

    # CSV import: a bad row first, its message next to it; then the good CSV
    good = _profile_csv()
    bad = good.replace("\n3,", "\n3x,", 1)
    page.goto(f"{base}/profiles/import")
    page.fill("[name=name]", XSS_NAME)
    page.fill("[name=csv]", bad)
    page.wait_for_selector("#preview-plot canvas")
    watch.expect(422, "/api/v1/profiles/import")
    page.click("#import-submit")
    bad_row = page.wait_for_selector("tr.bad")
    assert bad_row.get_attribute("data-line") == "5"  # header is line 1, angle 3 is line 5
    assert "3x" in bad_row.inner_text() and bad_row.query_selector("td.error").inner_text()
    shot(page, "profile-import-errors")
    page.fill("[name=csv]", good)
    page.click("#import-submit")
    page.wait_for_url(re.compile(r"/profiles/\d+$"))
    profile_id = int(page.url.rsplit("/", 1)[1])
    page.wait_for_selector("#profile-plot canvas")
    assert page.inner_text("h1").startswith(XSS_NAME)  # markup as text, no image, no alert
    assert page.query_selector("main img") is None
    shot(page, "profile")
    page.goto(f"{base}/profiles")
    page.wait_for_selector("#profiles")
    assert XSS_NAME in page.inner_text("#profiles")
    assert page.query_selector("#profiles img") is None

    # a job: an invalid sequence first (the API's 422 next to the field), then a good one
    page.goto(f"{base}/jobs/new")
    page.wait_for_selector("#job-form")
    page.fill("[name=name]", "browser job")
    page.select_option("[name=profile_id]", str(profile_id))
    page.fill("[name=sequence]", json.dumps([{"type": "ramp", "target_deg": 30,
                                              "speed_deg_s": -1}]))
    page.fill("[name=criteria]", json.dumps(CRITERIA))
    watch.expect(422, "/api/v1/jobs")
    page.click("#job-save")
    err = page.wait_for_selector(".field-error[data-field=sequence]")
    assert "speed_deg_s" in err.inner_text()
    shot(page, "job-form-errors")
    page.fill("[name=sequence]", json.dumps(SEQUENCE))
    page.click("#job-save")
    page.wait_for_url(re.compile(r"/jobs/\d+$"))
    page.wait_for_selector("#start-run")

    # start it on the simulated rig and watch it live
    page.select_option("#run-rig", "sim-1")
    page.click("#start-run")
    confirm_dialog(page, title="Start a run on sim-1?")
    page.wait_for_url(re.compile(r"/runs/\d+$"))
    run_id = int(page.url.rsplit("/", 1)[1])
    page.wait_for_selector("#live-torque-time canvas", timeout=30_000)
    live = poll(page, "window.__valverigLive", lambda v: v["draws"] > 10 and v["samples"] > 200)
    assert live["points"] <= 8192 and live["events"] > 0
    assert page.query_selector("#cancel-run") is not None
    assert page.inner_text("#live-elapsed") != "–"
    shot(page, "run-live")
    page.wait_for_selector("#run-verdict", timeout=60_000)
    page.wait_for_selector("#run-plots[data-ready='1']")
    verdict = page.inner_text("#run-verdict").lower()
    run = served.api.get(f"/runs/{run_id}").json()
    assert run["status"] == "finished", run["abort_reason"]
    assert verdict == run["verdict"]
    assert page.query_selector_all("#criteria tr.outcome-pass, #criteria tr.outcome-marginal, "
                                   "#criteria tr.outcome-fail")
    shot(page, "run-detail")

    # zoom: the visible window is fetched again, at full resolution
    # (in view first: the mouse acts at viewport coordinates)
    page.locator("#plot-torque .u-over").scroll_into_view_if_needed()
    over = page.query_selector("#plot-torque .u-over").bounding_box()
    y = over["y"] + over["height"] / 2
    with page.expect_response(lambda r: "/trace?" in r.url and "t0_s=" in r.url) as resp:
        page.mouse.move(over["x"] + over["width"] * 0.3, y)
        page.mouse.down()
        page.mouse.move(over["x"] + over["width"] * 0.4, y, steps=5)
        page.mouse.up()
    window = resp.value.json()
    assert window["decimated"] is False and window["samples"] > 100
    page.wait_for_selector("#run-plots[data-window]")

    # downloads, each checked with its library
    def download(selector: str) -> bytes:
        for attempt in (1, 2):  # headless Chromium has cancelled a download once in many runs
            with page.expect_download() as d:
                page.click(selector)
            path = tmp_path / d.value.suggested_filename
            try:
                d.value.save_as(path)
                return path.read_bytes()
            except Exception:
                if attempt == 2:
                    raise
        raise AssertionError("unreachable")

    rows = list(csv.reader(io.StringIO(download("#dl-csv").decode("utf-8"))))
    assert "torque_nm [N·m]" in rows[0] and len(rows) - 1 == window_total(served, run_id)
    mf4 = tmp_path / "run.mf4"
    mf4.write_bytes(download("#dl-mf4"))
    mdf = MDF(mf4)
    assert mdf.get("torque_nm").unit == "N·m" and len(mdf.get("torque_ref_nm").samples) > 1000
    assert str(run_id) in mdf.header.description
    pdf_bytes = download("#dl-pdf")
    pdf = PdfReader(io.BytesIO(pdf_bytes))
    assert len(pdf.pages) == 1
    text = pdf.pages[0].extract_text()
    assert "DEMO-SY-5000" in text and f"Verdict: {verdict.upper()}" in text
    page.reload()
    code = page.wait_for_selector("#artifact-hashes code[data-kind='report.pdf']")
    assert code.inner_text() == hashlib.sha256(pdf_bytes).hexdigest()

    # the archive: filter, sort, open the run, export CSV
    page.goto(f"{base}/archive?job={run['job_id']}")
    page.wait_for_selector(f"#archive tr[data-run='{run_id}']")
    assert page.inner_text("#archive-count").startswith("1 run")
    page.click("th[data-sort=id] button")
    page.wait_for_url(re.compile(r"sort=-id"))
    page.select_option("[name=verdict]", verdict)
    page.click("#archive-apply")
    page.wait_for_url(re.compile(f"verdict={verdict}"))
    page.wait_for_selector(f"#archive tr[data-run='{run_id}']")
    shot(page, "archive")
    exported = list(csv.DictReader(io.StringIO(download("#export-csv").decode("utf-8"))))
    assert [int(r["id"]) for r in exported] == [run_id]
    assert exported[0]["verdict"] == verdict and exported[0]["profile"] == XSS_NAME
    page.click(f"#archive tr[data-run='{run_id}'] a")
    page.wait_for_url(f"{base}/runs/{run_id}")
    page.wait_for_selector("#run-verdict")

    # the managers' overview and the rigs page
    page.goto(f"{base}/overview?by=profile")
    page.wait_for_selector("#plot-pass-rate canvas")
    assert XSS_NAME in page.inner_text("#overview-table")
    shot(page, "overview")
    page.goto(f"{base}/")
    page.wait_for_selector(".rig[data-rig='sim-1']")
    shot(page, "rigs")
    watch.check()


def poll(page, expression: str, ok, timeout_s: float = 30.0) -> dict:
    """page.evaluate until ok(value) (wait_for_function would need 'unsafe-eval' in the CSP)."""
    end = time.monotonic() + timeout_s
    while True:
        value = page.evaluate(expression)
        if ok(value):
            return value
        assert time.monotonic() < end, f"timed out waiting on {expression}: {value}"
        time.sleep(0.1)


def window_total(served, run_id: int) -> int:
    return served.api.get(f"/runs/{run_id}/trace", params={"max_points": 2}).json()["samples"]


def test_a_viewer_sees_no_write_buttons_and_tablet_width_works(served, browser, watch):
    r = served.api.post("/users", json={"name": "browser-viewer", "role": "viewer",
                                        "password": "viewer-password-1"})
    assert r.status_code in (201, 409), r.text
    ctx = browser.new_context(viewport={"width": 820, "height": 1180})
    page = ctx.new_page()
    watch.attach(page)
    try:
        sign_in(page, served.base, "browser-viewer", "viewer-password-1")
        assert page.inner_text("#who-role") == "viewer"
        for path, sel in (("/jobs/1", "h1"), ("/profiles", "#profiles"), ("/devices", "#devices"),
                          ("/jobs", "#jobs"), ("/profiles/1", "#profile-plot canvas")):
            page.goto(served.base + path)
            page.wait_for_selector(sel)
            for write in ("#start-run", "#new-profile", "#import-profile", "#new-device",
                          "#new-job", "#edit-job", "#edit-profile", "#cancel-run",
                          "#lot-start", "#next-unit", "#run-again"):
                assert page.query_selector(write) is None, (path, write)
        page.goto(f"{served.base}/devices/1")
        page.wait_for_selector("#device-form")
        assert page.query_selector("#device-save") is None
        page.goto(f"{served.base}/archive")
        page.wait_for_selector("#archive")
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= 820 + 1, f"the archive overflows a tablet's width: {width}px"
        shot(page, "archive-tablet")
        page.goto(f"{served.base}/")
        page.wait_for_selector("#rigs")
        assert not math.isnan(page.evaluate("document.body.scrollWidth"))
        assert page.evaluate("document.documentElement.scrollWidth") <= 821
        shot(page, "rigs-tablet")
        watch.check()
    finally:
        ctx.close()
