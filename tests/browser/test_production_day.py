"""A production day in a real headless Chromium against the real service and its simulated
rig in lockstep (issue 17, item 6): the start dialog with the serial field focused (a barcode
scanner types the serial and sends Enter), naming the job, the device model, the rig, its
pressure limit and the expected duration; a serial of another model refused inside the
dialog (nothing queued); a run started and finished, then "Next unit" with a second serial
and "Run again"; a lot of three serials started from the job page (a refused serial named by
its line), its page with counts and yield once its runs ended; the archive by serial,
operator and lot. No serious accessibility violation (axe-core) on the dialog or the lot
page; any console error, page error or undeclared HTTP error fails the test."""

from __future__ import annotations

import re

import pytest

from helpers.browser import (
    ADMIN_PASSWORD,
    axe_violations,
    confirm_dialog,
    shot,
    sign_in,
    visible_text_has_null,
)
from helpers.waiting import wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(900)]

RUN_TIMEOUT_S = 300.0


def _no_problems(page, where: str) -> None:
    problems = [f"{where}: shows {line!r}" for line in visible_text_has_null(page)]
    problems += [f"{where}: axe {v['impact']} {v['id']} ({v['help']}) at {v['nodes']}"
                 for v in axe_violations(page)]
    assert not problems, "\n".join(problems)


def _focused(page) -> str:
    return page.evaluate("document.activeElement && document.activeElement.id")


def _ended(page) -> None:
    """The run page of a run that ended (the next-unit buttons come with it)."""
    page.wait_for_selector("#next-unit", timeout=RUN_TIMEOUT_S * 1000)
    page.wait_for_selector("main[data-ready='1']")


def _run_id(page) -> int:
    return int(page.url.rsplit("/", 1)[1])


def _duration_text(s: float) -> str:
    m = int(s // 60)
    return f"{m} min {s - 60 * m:.0f} s" if m else f"{s:.1f} s"


def test_a_production_day_in_the_browser(served_lockstep, blank_page, watch):
    page = blank_page
    base, api = served_lockstep.base, served_lockstep.api
    demo = api.get("/jobs/1").json()
    model = api.get(f"/device-models/{demo['device_model_id']}").json()
    body = {k: demo[k] for k in ("profile_id", "device_model_id", "strategy", "sequence",
                                 "criteria")}
    r = api.post("/jobs", json={**body, "name": "production day", "device_id": None})
    assert r.status_code == 201, r.text
    job = r.json()
    other = api.post("/device-models", json={
        "model": "OTHER-9", "manufacturer": "ACME", "actuator_type": "scotch_yoke",
        "rated_torque_nm": 7000, "max_allowable_torque_nm": 9000, "supply_pressure_bar": 6})
    assert other.status_code == 201, other.text
    foreign = api.post("/devices", json={"serial": "FOREIGN-1",
                                         "device_model_id": other.json()["id"]})
    assert foreign.status_code == 201, foreign.text
    rig = next(x for x in api.get("/rigs").json()["items"] if x["name"] == "sim-1")

    def runs_of_job() -> int:
        return api.get("/runs", params={"job": job["id"], "limit": 1}).json()["total"]

    sign_in(page, base, "admin", ADMIN_PASSWORD)
    page.goto(f"{base}/jobs/{job['id']}")
    page.wait_for_selector("#start-run")
    page.select_option("#run-rig", "sim-1")

    # the start dialog: a real modal, the serial focused, everything the technician checks
    page.click("#start-run")
    dlg = page.wait_for_selector("dialog#confirm-dialog[open]")
    assert page.evaluate("document.querySelector('dialog#confirm-dialog').matches(':modal')")
    assert _focused(page) == "start-serial"
    text = dlg.inner_text()
    assert "Start a run on sim-1?" in text
    assert "hydraulics will be pressurised" in text
    assert page.inner_text("#start-job") == job["name"]
    assert page.inner_text("#start-model") == model["model"]
    assert "sim-1" in text
    limit = page.inner_text("#start-pressure-limit")
    assert limit.endswith(" bar") and float(limit.split()[0]) == pytest.approx(
        rig["pressure_limit_bar"], rel=1e-3)
    assert page.inner_text("#start-duration") == _duration_text(job["sequence_duration_s"])
    _no_problems(page, "start dialog")
    shot(page, "start-dialog")
    # Escape cancels, nothing queued, the focus back on the button
    page.keyboard.press("Escape")
    page.wait_for_selector("dialog#confirm-dialog", state="detached")
    assert _focused(page) == "start-run"
    assert runs_of_job() == 0

    # a scanned serial of another model: refused inside the dialog, which stays open
    page.click("#start-run")
    page.wait_for_selector("dialog#confirm-dialog[open]")
    watch.expect(422, f"/api/v1/jobs/{job['id']}/runs")
    page.keyboard.type("FOREIGN-1")
    page.keyboard.press("Enter")
    err = page.wait_for_selector(
        "dialog#confirm-dialog .field-error[data-field=serial]:not([hidden])")
    assert "OTHER-9" in err.inner_text() or model["model"] in err.inner_text(), err.inner_text()
    assert page.get_attribute("#start-serial", "aria-invalid") == "true"
    assert _focused(page) == "start-serial"
    assert page.is_visible("dialog#confirm-dialog[open]")
    assert runs_of_job() == 0
    shot(page, "start-dialog-wrong-model")

    # the right unit, scanned (type + Enter over the selected wrong serial): the run page
    page.keyboard.type("PD-0001")
    page.keyboard.press("Enter")
    page.wait_for_url(re.compile(r"/runs/\d+$"), timeout=60_000)
    first = _run_id(page)
    assert api.get(f"/runs/{first}").json()["serial"] == "PD-0001"
    _ended(page)
    assert api.get(f"/runs/{first}").json()["status"] == "finished"

    # Next unit: the same job and rig, an empty serial focused
    page.click("#next-unit")
    page.wait_for_selector("dialog#confirm-dialog[open]")
    wait_for(lambda: _focused(page) == "start-serial", timeout=10, what="the serial focused")
    assert page.input_value("#start-serial") == ""
    assert page.inner_text("#start-job") == job["name"]
    assert "Start a run on sim-1?" in page.inner_text("dialog#confirm-dialog")
    page.keyboard.type("PD-0002")
    page.keyboard.press("Enter")
    page.wait_for_url(lambda url: re.search(r"/runs/\d+$", url) and not url.endswith(f"/{first}"),
                      timeout=60_000)
    second = _run_id(page)
    run2 = api.get(f"/runs/{second}").json()
    assert (run2["serial"], run2["job_id"], run2["rig"]) == ("PD-0002", job["id"], "sim-1")
    _ended(page)

    # Run again: the same unit, after the same dialog (prefilled)
    page.click("#run-again")
    page.wait_for_selector("dialog#confirm-dialog[open]")
    assert page.input_value("#start-serial") == "PD-0002"
    page.click("#confirm-ok")
    page.wait_for_url(lambda url: re.search(r"/runs/\d+$", url) and not url.endswith(f"/{second}"),
                      timeout=60_000)
    third = _run_id(page)
    run3 = api.get(f"/runs/{third}").json()
    assert (run3["serial"], run3["device_id"]) == ("PD-0002", run2["device_id"])
    _ended(page)

    # a lot from the job page: scanned serials (Enter starts the next line); a refused serial
    # is named by its line, nothing queued
    page.goto(f"{base}/jobs/{job['id']}")
    page.wait_for_selector("#lot-serials")
    before = runs_of_job()
    page.click("#lot-serials")
    for s in ("PD-0101", "FOREIGN-1", "PD-0103"):
        page.keyboard.type(s)
        page.keyboard.press("Enter")
    assert page.inner_text("#lot-count") == "3 serial(s)"
    watch.expect(422, f"/api/v1/jobs/{job['id']}/lots")
    page.click("#lot-start")
    confirm_dialog(page, title="Queue a lot of 3 unit(s) on sim-1?")
    err = page.wait_for_selector("#lot-form .field-error[data-field=serials]")
    assert "line 2 (FOREIGN-1)" in err.inner_text(), err.inner_text()
    assert runs_of_job() == before
    page.fill("#lot-serials", "PD-0101\nPD-0102\nPD-0103\n")
    page.fill("#lot-name", "morning lot")
    page.click("#lot-start")
    confirm_dialog(page, title="Queue a lot of 3 unit(s) on sim-1?")
    page.wait_for_url(re.compile(r"/lots/\d+$"), timeout=60_000)
    lot_id = _run_id(page)
    page.wait_for_selector("#lot-runs")
    assert "Lot: morning lot" in page.inner_text("h1")
    serials = page.locator("#lot-runs tbody tr td:nth-child(2)").all_inner_texts()
    assert serials == ["PD-0101", "PD-0102", "PD-0103"]
    # refreshed while its runs are pending, until every one ended
    page.wait_for_selector("#lot-body[data-pending='0']", timeout=3 * RUN_TIMEOUT_S * 1000)
    lot = api.get(f"/lots/{lot_id}").json()
    assert lot["counts"]["pending"] == 0
    for k, v in lot["counts"].items():
        assert page.inner_text(f"#lot-count-{k}") == str(v), k
    assert sum(lot["counts"].values()) == 3
    if lot["yield_pct"] is not None:
        assert page.inner_text("#lot-yield").endswith(" %")
    assert "Every run of the lot has ended." in page.inner_text("#lot-refresh")
    _no_problems(page, "lot page")
    shot(page, "lot-page")

    # the lots list, then the archive by serial prefix, operator and lot
    page.goto(f"{base}/lots?job={job['id']}")
    page.wait_for_selector(f"#lots tr[data-lot='{lot_id}']")
    page.goto(f"{base}/archive")
    page.wait_for_selector("#archive-filters")
    page.fill("#archive-filters [name=serial]", "PD-01")
    page.fill("#archive-filters [name=operator]", "adm*")
    page.fill("#archive-filters [name=lot]", str(lot_id))
    page.click("#archive-apply")
    page.wait_for_url(re.compile(r"operator=adm"))
    page.wait_for_selector("main[data-ready='1'] #archive")
    rows = page.locator("#archive tbody tr")
    assert rows.count() == 3
    assert page.locator(f"#archive a.lot-link[href='/lots/{lot_id}']").count() == 3
    page.goto(f"{base}/archive?operator=nobody&lot={lot_id}")
    page.wait_for_selector("#archive-empty")
    watch.check()
