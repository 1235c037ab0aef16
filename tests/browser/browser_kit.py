"""Helpers of the browser tests: the console watch, screenshots, signing in."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
ADMIN_PASSWORD = "browser-test-password"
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
