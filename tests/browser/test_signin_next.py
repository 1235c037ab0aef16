"""The sign-in page's ``next``: after signing in, the page goes to ``next`` only when it is a
path of the app's own origin (issue 14, item 7c). A hostile ``next`` (another host spelled
with a backslash, a tab, two slashes, a scheme) lands on ``/`` of the app, and so does the
"Continue" link shown to somebody already signed in. Real headless Chromium: the test is
about how a browser parses those URLs."""

from __future__ import annotations

from urllib.parse import quote

import pytest

from helpers.browser import ADMIN_PASSWORD, ConsoleWatch

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

# as they appear in the query string: the page reads them decoded once (URLSearchParams)
HOSTILE = ["/%5Cevil.example", "/%09/evil.example", "//evil.example", "/\\evil.example",
           "https://evil.example", "javascript:alert(document.domain)", "/%255Cevil.example",
           "%2F%2Fevil.example", "/%0a/evil.example", "http:evil.example"]


def _sign_in_with_next(browser, base: str, query: str) -> tuple[str, str, ConsoleWatch]:
    """Sign in at ``/signin?next=<query>``; return where the page landed, and where the
    "Continue" link of the signed-in sign-in page points."""
    watch = ConsoleWatch()
    ctx = browser.new_context()
    try:
        page = ctx.new_page()
        watch.attach(page)
        page.goto(f"{base}/signin?next={query}")
        page.fill("#username", "admin")
        page.fill("#password", ADMIN_PASSWORD)
        page.click("#signin-submit")
        page.wait_for_selector("#who-role")
        page.wait_for_load_state()
        landed = page.url
        page.goto(f"{base}/signin?next={query}")
        link = page.wait_for_selector("#main a:text('Continue')")
        href = link.evaluate("a => a.href")
        return landed, href, watch
    finally:
        ctx.close()


@pytest.mark.parametrize("encoded", [False, True], ids=["as-typed", "percent-encoded"])
@pytest.mark.parametrize("hostile", HOSTILE)
def test_a_hostile_next_lands_on_the_apps_own_root(served, browser, hostile, encoded):
    query = quote(hostile, safe="") if encoded else hostile
    landed, href, watch = _sign_in_with_next(browser, served.base, query)
    assert landed == f"{served.base}/", f"next={query} went to {landed}"
    assert href == f"{served.base}/", f"next={query}: Continue points to {href}"
    watch.check()


@pytest.mark.parametrize("good", ["/runs", "/archive?status=finished&limit=20", "/devices#top"])
def test_a_good_next_is_followed(served, browser, good):
    landed, href, watch = _sign_in_with_next(browser, served.base, quote(good, safe=""))
    assert landed == f"{served.base}{good}"
    assert href == f"{served.base}{good}"
    watch.check()
