"""The operator prompt on the run page, in a real headless Chromium against the real service
and its simulated worker in lockstep (issue 17): the run waits at a prompt step, the page
shows the message in an accessible alert dialog with the Confirm button focused, the click
confirms it through the API and the run goes on to its end."""

from __future__ import annotations

import time

import pytest

from helpers.browser import axe_violations, shot

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

MESSAGE = "Fit the torque adapter, then confirm"


def _status(api, run_id: int, wanted: set[str], timeout_s: float = 120.0) -> dict:
    end = time.monotonic() + timeout_s
    while True:
        run = api.get(f"/runs/{run_id}").json()
        if run["status"] in wanted:
            return run
        assert run["status"] not in {"finished", "aborted", "cancelled"} - wanted, run
        assert time.monotonic() < end, f"run {run_id} still {run['status']}"
        time.sleep(0.2)


def test_the_run_page_shows_the_prompt_and_its_confirm_button_confirms_it(
        served_lockstep, lockstep_page, watch):
    api, page = served_lockstep.api, lockstep_page
    demo = api.get("/jobs").json()["items"][0]
    r = api.post("/jobs", json={
        "name": "prompt on screen", "profile_id": demo["profile_id"],
        "device_id": demo["device_id"], "strategy": demo["strategy"], "criteria": {},
        "sequence": [{"type": "hold", "duration_s": 0.5},
                     {"type": "prompt", "message": MESSAGE},
                     {"type": "hold", "duration_s": 0.5}]})
    assert r.status_code == 201, r.text
    run = api.post(f"/jobs/{r.json()['id']}/runs", json={}).json()
    _status(api, run["id"], {"waiting_for_operator"})

    page.goto(f"{served_lockstep.base}/runs/{run['id']}")
    dialog = page.wait_for_selector("#prompt[role=alertdialog]")
    assert MESSAGE in dialog.inner_text()
    assert page.inner_text("#prompt-title") == "The run waits for the operator (step 2)"
    assert "safe hold" in dialog.inner_text() and "the run is aborted" in dialog.inner_text()
    assert "waiting_for_operator" in page.inner_text("#live-status")
    assert page.get_attribute("#live-steps span:nth-child(2)", "class") == "current"
    # the dialog takes the focus to its one action
    assert page.evaluate("document.activeElement && document.activeElement.id") == \
        "prompt-confirm"
    assert axe_violations(page) == []
    shot(page, "operator-prompt")

    page.click("#prompt-confirm")
    page.wait_for_selector("#prompt", state="detached", timeout=60_000)
    done = _status(api, run["id"], {"finished"})
    assert done["prompt"] is None
    # the page reloads the ended run
    page.wait_for_selector("#run-plots", timeout=60_000)
    assert "finished" in page.inner_text("#run-status")
    audit = api.get("/audit", params={"action": "confirm_run"}).json()["items"]
    assert [a["actor"] for a in audit if a["target_id"] == str(run["id"])] == ["admin"]
    watch.check()
