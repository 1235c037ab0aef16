"""Safety and state on screen, in a real headless Chromium against the real service and its
simulated rig in real time (issue 19, item 3): a confirmation before a run starts the
hydraulics and before it is cancelled; the rig's interlock state live on the rig and run
pages (the rig's ``io_status`` as its worker reports it; a pressed e-stop or an open guard
door is made by changing the API's answer on its way, ``page.route``); "started" filled
while the run runs; a run that ended leaves the rigs page at once; abort reasons in plain
words with what to do next, the technical reason beside them."""

from __future__ import annotations

import json
import re
import time
from datetime import UTC, datetime

import pytest
from playwright.sync_api import Error as PlaywrightError

from helpers.browser import (
    confirm_dialog,
    parked_run,
    set_runs,
    shot,
)

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

TIME = re.compile(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d [+-]\d\d:\d\d")


def io_status(**flags) -> dict:
    base = {"estop": False, "guard_door_open": False, "relief_active": False,
            "watchdog_tripped": False, "sensor_fault": False, "over_pressure_fault": False,
            "armed": True, "mode": "run", "at": datetime.now(UTC).isoformat()}
    return {**base, **flags}


def patch_rigs(page, status_of: dict[str, dict | None]) -> None:
    """Answers of GET /rigs and GET /rigs/{name} with ``io_status`` set per rig name (a rig
    not named keeps what the service says, or nothing)."""
    def handle(route):
        try:
            resp = route.fetch()
            body = resp.json()
        except PlaywrightError:
            # the page went away (its test ended) while the request was being answered
            return
        for rig in body.get("items", [body]):
            if rig.get("name") in status_of:
                io = status_of[rig["name"]]
                rig["io_status"] = {**io, "at": datetime.now(UTC).isoformat()} if io else io
        headers = {k: v for k, v in resp.headers.items()
                   if k.lower() not in ("content-length", "content-encoding")}
        route.fulfill(status=resp.status, body=json.dumps(body), headers=headers)
    page.route(re.compile(r"/api/v1/rigs(\?[^/]*)?$"), handle)
    page.route(re.compile(r"/api/v1/rigs/[^/?]+$"), handle)


def _job(api) -> dict:
    """A job of the demo profile and device that holds for a minute: it is still running
    when the test cancels it, however slow the machine."""
    for j in api.get("/jobs", params={"limit": 500}).json()["items"]:
        if j["name"] == "safety: a minute's hold":
            return j
    demo = api.get("/jobs").json()["items"][0]
    r = api.post("/jobs", json={"name": "safety: a minute's hold", "profile_id": demo["profile_id"],
                                "device_id": demo["device_id"], "strategy": demo["strategy"],
                                "sequence": [{"type": "hold", "duration_s": 60}], "criteria": {}})
    assert r.status_code == 201, r.text
    return r.json()


def _wait_status(api, run_id: int, wanted: set[str], timeout_s: float = 60.0) -> dict:
    end = time.monotonic() + timeout_s
    while True:
        run = api.get(f"/runs/{run_id}").json()
        if run["status"] in wanted:
            return run
        assert time.monotonic() < end, f"run {run_id} still {run['status']}"
        time.sleep(0.2)


def test_start_and_cancel_ask_first_and_the_live_page_shows_the_rig(served, page, watch):
    api = served.api
    job = _job(api)
    before = api.get("/runs", params={"job": job["id"], "limit": 1}).json()["total"]
    patch_rigs(page, {"sim-1": io_status(relief_active=True, guard_door_open=True)})
    page.goto(f"{served.base}/jobs/{job['id']}")
    page.wait_for_selector("#start-run")
    page.select_option("#run-rig", "sim-1")
    page.click("#start-run")
    said = confirm_dialog(page, accept=False, title="Start a run on sim-1?")
    assert "hydraulics will be pressurised" in said and job["name"] in said
    assert api.get("/runs", params={"job": job["id"], "limit": 1}).json()["total"] == before
    page.click("#start-run")
    confirm_dialog(page)
    page.wait_for_url(re.compile(r"/runs/\d+$"))
    run_id = int(page.url.rsplit("/", 1)[1])
    # the rig's interlocks, live beside the run
    page.wait_for_selector("#run-interlocks [data-flag=guard_door_open][data-value=true]")
    assert "Guard door: OPEN" in page.inner_text("#run-interlocks")
    assert "Relief valve: active" in page.inner_text("#run-interlocks")
    # started is filled while it runs
    page.wait_for_selector("#run-status .badge.running", timeout=30_000)
    end = time.monotonic() + 20
    while not TIME.fullmatch(page.inner_text("#run-started").strip()):
        assert time.monotonic() < end, page.inner_text("#run-identity")
        time.sleep(0.1)
    shot(page, "run-live-interlocks")
    # cancel asks first; answering no keeps it running
    page.click("#cancel-run")
    said = confirm_dialog(page, accept=False, title=f"Cancel run {run_id}?")
    assert "safe state" in said
    assert api.get(f"/runs/{run_id}").json()["status"] == "running"
    page.click("#cancel-run")
    confirm_dialog(page)
    _wait_status(api, run_id, {"cancelled", "finished", "aborted"})
    page.wait_for_selector("#run-status .badge.cancelled", timeout=20_000)
    assert "cancelled" in page.inner_text("#abort-reason").lower()
    watch.check()


def test_rigs_page_shows_interlocks_and_lets_go_of_a_run_that_ended(served, page, watch):
    api = served.api
    parked_run(api, _job(api)["id"])  # registers the parked rig (its run stays queued)
    # as the service says it: sim-1's worker reports its status frames, the parked rig has
    # no worker
    page.goto(f"{served.base}/")
    page.wait_for_selector(".rig[data-rig='sim-1'] [data-role=io-summary]", timeout=15_000)
    parked = page.inner_text(".rig[data-rig='rig-parked'] .interlocks")
    assert "No status from the rig yet" in parked
    # what a pressed e-stop looks like (the service's answer, changed on its way)
    patch_rigs(page, {"sim-1": io_status(estop=True, armed=False, mode="safe"),
                      "rig-parked": None})
    page.goto(f"{served.base}/")
    page.wait_for_selector(".rig[data-rig='sim-1'] [data-flag=estop][data-value=true]")
    sim = page.inner_text(".rig[data-rig='sim-1'] .interlocks")
    assert "Interlock: E-stop" in sim and "E-stop: PRESSED" in sim and "mode: safe state" in sim
    parked = page.inner_text(".rig[data-rig='rig-parked'] .interlocks")
    assert "No status from the rig yet" in parked
    run = api.post(f"/jobs/{_job(api)['id']}/runs", json={"rig": "sim-1"}).json()
    page.wait_for_selector(f".rig[data-rig='sim-1'] a[href='/runs/{run['id']}']", timeout=30_000)
    page.wait_for_selector("#live-torque-time canvas", timeout=30_000)
    _wait_status(api, run["id"], {"running"})
    assert api.post(f"/runs/{run['id']}/cancel").status_code == 200
    _wait_status(api, run["id"], {"cancelled", "finished", "aborted"})
    # within a refresh the rig has no run, and the live view says how the run ended
    page.wait_for_selector(".rig[data-rig='sim-1'] [data-role=rig-run]:text('no run')",
                           timeout=10_000)
    page.wait_for_selector("#live-end p")
    assert f"Run {run['id']} cancelled" in page.inner_text("#live-end")
    assert page.inner_text("#live-remaining") == "–"
    assert page.query_selector("#cancel-run") is None
    shot(page, "rigs-after-run")
    watch.check()


def test_abort_reasons_in_plain_words_with_what_to_do(served, page, watch):
    api = served.api
    template = parked_run(api, _job(api)["id"])
    reasons = ["over-torque: 8120 N·m above the device's 7500 N·m",
               "rig lost: no sample from the rig for 312 ms",
               "guard door open", "a reason no one has seen before"]
    now = datetime.now(UTC)
    ids = set_runs(served.db_url, template["id"], [
        {"status": "aborted", "abort_reason": r, "started_at": now, "finished_at": now,
         "metrics": {"torque_rms_error_pct": 40.0}, "loop_timing": {
             "t0_unix_s": 1798000000.25, "p99_ms": 0.31}} for r in reasons])
    api.post(f"/runs/{template['id']}/cancel")
    for run_id, reason in zip(ids, reasons, strict=True):
        watch.expect(404, f"/api/v1/runs/{run_id}/trace")
        page.goto(f"{served.base}/runs/{run_id}")
        page.wait_for_selector("main[data-ready='1']")
        card = page.inner_text("#abort-reason")
        if reason.startswith("a reason"):
            assert page.inner_text("#abort-plain") == reason  # unknown: shown as it is
            assert page.query_selector("#abort-next") is None
            continue
        assert page.inner_text("#abort-technical") == reason  # kept beside the plain words
        assert "What to do:" in card
        # a time, not 1.798e+09
        assert TIME.fullmatch(page.inner_text("[data-stat=t0_unix_s]").strip())
        assert "Not judged" in page.inner_text("main")
    page.goto(f"{served.base}/runs/{ids[0]}")
    page.wait_for_selector("#abort-plain")
    assert page.inner_text("#abort-plain").startswith("The torque went above")
    page.goto(f"{served.base}/runs/{ids[1]}")
    page.wait_for_selector("#abort-plain")
    assert "stopped answering" in page.inner_text("#abort-plain")
    watch.check()
