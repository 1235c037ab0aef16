"""Helpers of the browser tests: the console watch, screenshots, signing in."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

# the served app's admin, as whom the pages sign in
from .served import ADMIN_PASSWORD  # noqa: F401

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
REPO = Path(__file__).resolve().parents[2]
SCREENSHOTS = REPO / "artifacts" / "screenshots"


@dataclass
class ConsoleWatch:
    """Every console error and page error; expected HTTP errors are declared by the test."""

    problems: list[str] = field(default_factory=list)
    http_errors: list[tuple[int, str]] = field(default_factory=list)
    expected: list[tuple[int, str]] = field(default_factory=list)

    def expect(self, status: int, url_part: str) -> None:
        self.expected.append((status, url_part))

    def attach(self, page) -> None:
        page.on("console", self._console)
        page.on("pageerror", lambda e: self.problems.append(f"page error: {e}"))
        page.on("dialog", lambda d: (self.problems.append(f"dialog opened: {d.message}"),
                                     d.dismiss()))
        page.on("response", lambda r: self.http_errors.append((r.status, r.url))
                if r.status >= 400 else None)

    def _console(self, msg) -> None:
        if msg.type != "error":
            return
        if msg.text.startswith("Failed to load resource"):
            return  # checked against the responses in check()
        self.problems.append(f"console error: {msg.text}")

    def check(self) -> None:
        unexpected = [(s, u) for s, u in self.http_errors
                      if not any(s == es and part in u for es, part in self.expected)]
        assert not unexpected, f"unexpected HTTP errors: {unexpected}"
        assert not self.problems, "\n".join(self.problems)


def shot(page, name: str) -> None:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / f"{name}.png"), full_page=True)


def sign_in(page, base: str, user: str, password: str) -> None:
    page.goto(f"{base}/signin")
    page.fill("#username", user)
    page.fill("#password", password)
    page.click("#signin-submit")
    page.wait_for_selector("#who-role")


AXE_JS = REPO / "frontend" / "node_modules" / "axe-core" / "axe.min.js"
SERIOUS = ("serious", "critical")


def axe_violations(page, impacts: tuple[str, ...] = SERIOUS) -> list[dict]:
    """axe-core's violations of the page as it is now, of the given impacts. axe is served
    by the app itself (frontend/node_modules, from the lock file), so the page's CSP
    (script-src 'self') lets it in."""
    assert AXE_JS.is_file(), f"{AXE_JS} is missing (make install runs npm ci in frontend/)"
    if not page.evaluate("typeof window.axe !== 'undefined'"):
        page.add_script_tag(url="/node_modules/axe-core/axe.min.js")
    found = page.evaluate("""async () => {
        const r = await axe.run(document, {resultTypes: ['violations']});
        return r.violations.map(v => ({id: v.id, impact: v.impact, help: v.help,
            nodes: v.nodes.slice(0, 3).map(n => n.target.join(' '))}));
    }""")
    return [v for v in found if v["impact"] in impacts]


def confirm_dialog(page, *, accept: bool = True, title: str | None = None) -> str:
    """Answer the page's confirmation dialog (an in-page <dialog>); return its text."""
    dlg = page.wait_for_selector("dialog#confirm-dialog[open]")
    text = dlg.inner_text()
    if title is not None:
        assert title in text, text
    page.click("#confirm-ok" if accept else "#confirm-cancel")
    page.wait_for_selector("dialog#confirm-dialog", state="detached")
    return text


def visible_text_has_null(page) -> list[str]:
    """The lines of the page's visible text that read as a JavaScript null leaking through
    ("null", "nullnull", "undefined")."""
    text = page.inner_text("body")
    bad = re.compile(r"(?<![\w-])(null|undefined|NaN)(?![\w-])")
    return [line for line in text.splitlines() if bad.search(line)]


PARKED_RIG = "rig-parked"  # registered by the tests, served by no worker: its runs stay queued


def parked_run(api, job_id: int) -> dict:
    """A run queued on a rig no worker serves (it stays queued): the template of runs set up
    directly in the database."""
    r = api.put(f"/rigs/{PARKED_RIG}", json={"simulated": True,
                                             "description": "no worker: runs stay queued"})
    assert r.status_code in (200, 201), r.text
    r = api.post(f"/jobs/{job_id}/runs", json={"rig": PARKED_RIG})
    assert r.status_code == 202, r.text
    return r.json()


def set_runs(db_url: str, template_id: int, rows: list[dict]) -> list[int]:
    """Copies of run ``template_id`` (its job, device, profile, rig and snapshot) with the
    fields of each row (status, verdict, times, metrics, abort_reason, ...), written straight
    into the service's database; their ids. The template itself is left as it is."""
    from sqlalchemy import select

    from valverig.db.models import Run
    from valverig.db.session import make_engine, make_sessionmaker, transaction

    engine = make_engine(db_url)
    try:
        with transaction(make_sessionmaker(engine)) as s:
            t = s.scalar(select(Run).where(Run.id == template_id))
            assert t is not None
            base = {c: getattr(t, c) for c in ("job_id", "profile_id", "device_id", "rig_id",
                                               "strategy", "software_version",
                                               "expected_duration_s", "snapshot", "operator",
                                               "queued_at")}
            made = []
            for row in rows:
                run = Run(**{**base, **row})
                s.add(run)
                s.flush()
                made.append(run.id)
            return made
    finally:
        engine.dispose()
