"""Issue 14, items 1 and 8: the admission limits, one by one (the burst itself, with real
sockets, is in test_api_burst.py); a cookie-authenticated write from a foreign origin."""

from __future__ import annotations

import threading

import pytest

from helpers.api_builders import device_body
from helpers.auth import TEST_PASSWORD, make_client


def test_a_refused_token_is_not_looked_up_again(app, api_tokens, monkeypatch):
    from valverig.db import accounts

    calls = []
    real = accounts.principal_for_token

    def spy(session, raw, *, now):
        calls.append(raw)
        return real(session, raw, now=now)

    monkeypatch.setattr(accounts, "principal_for_token", spy)
    bogus = make_client(app, "vr_" + "made-up" * 6)
    for _ in range(5):
        r = bogus.get("/api/v1/runs")
        assert r.status_code == 401 and r.json()["detail"][0]["type"] == "invalid_token"
    assert len(calls) == 1
    # a valid token is looked up every time: a revocation takes effect at once
    good = make_client(app, api_tokens["viewer"])
    for _ in range(3):
        assert good.get("/api/v1/runs").status_code == 200
    assert calls.count(api_tokens["viewer"]) == 3


def test_a_revoked_token_is_refused_at_once_although_it_was_accepted_before(client,
                                                                            viewer_client):
    assert viewer_client.get("/api/v1/runs").status_code == 200
    mine = viewer_client.get("/api/v1/tokens").json()["items"][0]["id"]
    assert client.delete(f"/api/v1/tokens/{mine}").status_code == 200
    assert viewer_client.get("/api/v1/runs").status_code == 401


def test_a_refused_request_holds_no_connection_of_the_routes(app, db, api_tokens):
    """A bogus token is checked on the credential pool; the routes' pool lends nothing."""
    pool = app.state.engine.pool
    before = pool.checkedout()
    seen = []
    from sqlalchemy import event

    def on_checkout(*_a):
        seen.append(1)

    event.listen(app.state.engine, "checkout", on_checkout)
    try:
        bogus = make_client(app, "vr_another_made_up_token_0123456789")
        for _ in range(3):
            assert bogus.get("/api/v1/runs/1").status_code == 401
    finally:
        event.remove(app.state.engine, "checkout", on_checkout)
    assert seen == [] and pool.checkedout() == before


@pytest.fixture()
def tiny_pool_app(database, monkeypatch):
    """An app whose routes' pool has 2 connections and waits 0.3 s for one."""
    from valverig.api import app as app_module
    from valverig.config import Settings

    monkeypatch.setattr(app_module, "SERVICE_CONNECTIONS", 1)
    monkeypatch.setattr(app_module, "POOL_TIMEOUT_S", 0.3)
    app = app_module.create_app(Settings(database_url=database.url))
    yield app
    app.state.engine.dispose()
    app.state.auth_engine.dispose()


def test_an_exhausted_pool_is_a_503_with_retry_after_never_a_500(tiny_pool_app, api_tokens):
    engine = tiny_pool_app.state.engine
    held = [engine.connect(), engine.connect()]  # everything the pool has
    try:
        c = make_client(tiny_pool_app, api_tokens["viewer"])
        r = c.get("/api/v1/runs")
        assert r.status_code == 503, r.text
        assert int(r.headers["Retry-After"]) >= 1
        assert r.json()["detail"][0]["type"] == "service_busy"
    finally:
        for conn in held:
            conn.close()
    assert c.get("/api/v1/runs").status_code == 200


def test_many_concurrent_signed_in_requests_never_deadlock_the_pool(tiny_pool_app,
                                                                    api_tokens):
    """With a pool of 2 and 40 threads, concurrent writes and reads of a signed-in user all
    complete: at most ROUTE_SLOTS hold a session at once (each waits asynchronously for a
    slot), so none waits for a connection held by a request that waits for a thread."""
    from valverig.api import admission

    results: list[int] = []
    lock = threading.Lock()

    def worker(i: int) -> None:
        c = make_client(tiny_pool_app, api_tokens["technician"])
        for j in range(3):
            r = (c.post("/api/v1/devices", json=device_body(serial=f"SN-c{i}-{j}"))
                 if j == 1 else c.get("/api/v1/devices"))
            with lock:
                results.append(r.status_code)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(12)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert len(results) == 36
    # a 503 (pool of 2 for 16 route slots here) is an answer to retry, never a 500
    assert set(results) <= {200, 201, 503}, results
    assert admission.ROUTE_SLOTS >= 2


# --- item 8: a cookie write from another origin ------------------------------------------------

def _browser(app):
    b = make_client(app, base_url="https://testserver")
    r = b.post("/api/v1/auth/session", json={"username": "test-technician",
                                            "password": TEST_PASSWORD})
    assert r.status_code == 200, r.text
    return b, r.json()["csrf_token"]


@pytest.mark.parametrize("origin", ["https://evil.example", "null", "http://testserver.evil",
                                    "https://testserver:444"])
def test_a_cookie_write_from_a_foreign_origin_is_refused(app, api_tokens, origin):
    b, csrf = _browser(app)
    r = b.post("/api/v1/devices", json=device_body(serial="SN-origin"),
               headers={"X-CSRF-Token": csrf, "Origin": origin})
    assert r.status_code == 403, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["header", "Origin"] and d["type"] == "foreign_origin"
    # nothing was stored
    assert b.get("/api/v1/devices", params={"limit": 200}).json()["total"] == \
        make_client(app, api_tokens["viewer"]).get("/api/v1/devices").json()["total"]
    serials = [x["serial"] for x in b.get("/api/v1/devices", params={"limit": 200}
                                          ).json()["items"]]
    assert "SN-origin" not in serials


def test_a_cookie_write_from_its_own_origin_or_without_origin_is_served(app, api_tokens):
    b, csrf = _browser(app)
    r = b.post("/api/v1/devices", json=device_body(serial="SN-own-origin"),
               headers={"X-CSRF-Token": csrf, "Origin": "https://testserver"})
    assert r.status_code == 201, r.text
    r = b.post("/api/v1/devices", json=device_body(serial="SN-no-origin"),
               headers={"X-CSRF-Token": csrf})
    assert r.status_code == 201, r.text
    # a bearer token is not a browser's ambient credential: Origin does not matter
    t = make_client(app, api_tokens["technician"])
    r = t.post("/api/v1/devices", json=device_body(serial="SN-bearer-origin"),
               headers={"Origin": "https://elsewhere.example"})
    assert r.status_code == 201, r.text


def test_credentials_the_service_issues_are_known_from_their_first_request(app, anon_client,
                                                                           api_tokens, client):
    """A signed-in viewer's first request during a flood is not counted as unauthenticated:
    a token from POST /auth/token or POST /tokens, and a browser session, are known at once."""
    from valverig.auth.credentials import digest

    known = app.state.admission.known
    r = anon_client.post("/api/v1/auth/token", data={"username": "test-viewer",
                                                     "password": TEST_PASSWORD})
    assert r.status_code == 200
    assert digest(r.json()["access_token"]) in known
    r = client.post("/api/v1/tokens", json={"name": "script", "expires_days": 1})
    assert r.status_code == 201, r.text
    assert digest(r.json()["token"]) in known
    b = make_client(app, base_url="https://testserver")
    r = b.post("/api/v1/auth/session", json={"username": "test-viewer",
                                            "password": TEST_PASSWORD})
    assert r.status_code == 200
    assert digest(b.cookies["valverig_session"]) in known
