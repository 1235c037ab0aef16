"""Errors people can act on, in a real headless Chromium against the real service (issue 19,
item 2): field names and line numbers instead of API paths and zero-based indices, a
misspelt criterion named with the closest valid one, every problem at once and each at its
field (a duplicate serial too), no message twice, a duplicate profile name explained in
words."""

from __future__ import annotations

import json
import re

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

CLOSING = "0,1000\n45,800\n90,1200"


def _error(page, field: str) -> str:
    return page.wait_for_selector(f".field-error[data-field={field}]").inner_text()


def test_profile_form_names_the_line_and_explains_a_taken_name(served, page, watch):
    page.goto(f"{served.base}/profiles/new")
    page.wait_for_selector("#profile-form")
    page.fill("[name=name]", "errors-in-words")
    # the third line goes back: the API says opening.angle_deg[2]
    page.fill("[name=opening]", "0,1000\n10,900\n\n5,800\n90,1500")
    page.fill("[name=closing]", CLOSING)
    watch.expect(422, "/api/v1/profiles")
    page.click("#profile-save")
    msg = _error(page, "opening")
    assert msg.startswith("line 4 (angle): angles must increase strictly"), msg
    assert "angle_deg" not in msg and ".2" not in msg
    assert page.get_attribute("[name=opening]", "aria-invalid") == "true"
    # a name that exists: what to do instead, in words, with the way to a new version
    page.fill("[name=name]", "paper-nominal")
    page.fill("[name=opening]", "0,1000\n45,900\n90,1500")
    watch.expect(409, "/api/v1/profiles")
    page.click("#profile-save")
    msg = _error(page, "name")
    assert "already exists" in msg and "version" in msg, msg
    assert "PUT" not in msg and "/profiles/" not in msg
    assert "PUT" not in page.inner_text("#banner")
    link = page.get_attribute("#new-version-link", "href")
    assert re.fullmatch(r"/profiles/\d+/edit", link), link
    watch.check()


def test_import_says_each_problem_once_and_keeps_the_valve_type(served, page, watch):
    page.goto(f"{served.base}/profiles/import")
    page.wait_for_selector("#import-form")
    page.fill("[name=name]", "butterfly-import")
    csv = ("angle_deg,opening_torque_nm,closing_torque_nm\n"
           "0,900,900\n10,800,800\n5,700,700\n90,1500,1500\n")
    page.fill("[name=csv]", csv)
    watch.expect(422, "/api/v1/profiles/import")
    page.click("#import-submit")
    bad = page.wait_for_selector("tr.bad")
    assert bad.get_attribute("data-line") == "4"
    problem = bad.query_selector("td.error").inner_text()
    # the opening and the closing curve share the angle column: one message, not two
    assert problem.count("angles must increase strictly") == 1, problem
    assert len(page.query_selector_all("tr.bad")) == 1
    page.fill("[name=valve_type]", "butterfly")
    page.fill("[name=csv]", csv.replace("\n5,700,700", "\n50,700,700"))
    page.click("#import-submit")
    page.wait_for_url(re.compile(r"/profiles/\d+$"))
    pid = int(page.url.rsplit("/", 1)[1])
    assert served.api.get(f"/profiles/{pid}").json()["valve_type"] == "butterfly"
    page.wait_for_selector("#profile-plot canvas")
    assert "valve butterfly" in page.inner_text("main")
    watch.check()


def test_job_form_gives_lines_and_suggests_the_criterion_all_at_once(served, page, watch):
    page.goto(f"{served.base}/jobs/new")
    page.wait_for_selector("#job-form")
    page.fill("[name=name]", "errors job")
    # two fields that do not parse: both said at once, with line and column
    page.fill("[name=sequence]", '[{"type": "ramp",\n  "target_deg": }]')
    page.fill("[name=criteria]", "{nope}")
    page.click("#job-save")
    assert "line 2" in _error(page, "sequence")
    assert "line 1" in _error(page, "criteria")
    # two refusals of the API: each at its field, in words
    page.fill("[name=sequence]", json.dumps([{"type": "hold", "duration_s": 1},
                                             {"type": "ramp", "target_deg": 300}], indent=2))
    page.fill("[name=criteria]", json.dumps({"torque_rms_eror_pct": {"max": 5}}, indent=2))
    watch.expect(422, "/api/v1/jobs")
    watch.expect(422, "/api/v1/jobs/sequence-preview")
    page.click("#job-save")
    seq = _error(page, "sequence")
    assert seq == "line 8, step 2 (ramp), target_deg: must be at most 100", seq
    crit = _error(page, "criteria")
    assert crit.startswith("line 2: unknown criterion 'torque_rms_eror_pct'"), crit
    assert "did you mean 'torque_rms_error_pct'?" in crit, crit
    text = page.inner_text("#job-form")
    assert "Extra inputs are not permitted" not in text and "1.ramp" not in text
    assert "the 2 fields" in page.inner_text("#banner")
    watch.check()


def test_device_form_shows_a_taken_serial_at_its_field_with_the_rest(served, page, watch):
    page.goto(f"{served.base}/devices/new")
    page.wait_for_selector("#device-form")
    page.fill("[name=serial]", "demo-sy-5000")  # the demo device's, in other case
    page.fill("[name=model]", "SY-1")
    page.fill("[name=manufacturer]", "ACME")
    page.fill("[name=rated_torque_nm]", "-5")
    page.fill("[name=max_allowable_torque_nm]", "7500")
    page.fill("[name=supply_pressure_bar]", "6")
    watch.expect(422, "/api/v1/devices")
    page.click("#device-save")
    # every problem at once, each next to its field
    assert "already has the serial" in _error(page, "serial")
    assert _error(page, "rated_torque_nm") == "must be greater than 0"
    page.fill("[name=rated_torque_nm]", "5000")
    watch.expect(409, "/api/v1/devices")
    page.click("#device-save")
    page.wait_for_selector("#banner:not([hidden])")
    assert "serial" in _error(page, "serial")
    assert page.query_selector(".field-error[data-field=rated_torque_nm]") is None
    watch.check()
