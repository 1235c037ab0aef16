"""Sign-in (bearer token, browser session with CSRF), expiry, revocation, throttling,
secrets kept out of logs and answers, security headers."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta

import pytest
from api_builders import device_body

from auth_helpers import TEST_PASSWORD, make_client
from valverig.auth import throttle

ME = "/api/v1/auth/me"
SESSION = "/api/v1/auth/session"
TOKEN = "/api/v1/auth/token"


class FakeClock:
    def __init__(self) -> None:
        self.now = datetime.now(UTC)

    def __call__(self) -> datetime:
        return self.now

    def advance(self, **kw: float) -> None:
        self.now += timedelta(**kw)


@pytest.fixture()
def clock(app) -> Iterator[FakeClock]:
    # not monkeypatch: it deletes a starlette State attribute instead of restoring it
    c, real = FakeClock(), app.state.clock
    app.state.clock = c
    yield c
    app.state.clock = real


def login(client, user: str, password: str = TEST_PASSWORD):
    return client.post(TOKEN, data={"username": user, "password": password})


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


# --- bearer tokens ---------------------------------------------------------------------------

def test_password_login_gives_a_bearer_token_with_expiry(anon_client, api_tokens, clock):
    r = login(anon_client, "test-technician")
    assert r.status_code == 200, r.text
    body = r.json()
    assert set(body) == {"access_token", "token_type", "expires_at"}
    assert body["token_type"] == "bearer"
    assert datetime.fromisoformat(body["expires_at"]) == clock.now + timedelta(hours=12)
    assert r.headers["cache-control"] == "no-store"
    me = anon_client.get(ME, headers=bearer(body["access_token"])).json()
    assert me["name"] == "test-technician" and me["role"] == "technician"
    assert me["via"] == "token"
    clock.advance(hours=12, seconds=1)
    assert anon_client.get(ME, headers=bearer(body["access_token"])).status_code == 401


def test_wrong_password_and_unknown_user_look_the_same(anon_client, api_tokens):
    a = login(anon_client, "test-viewer", "wrong password")
    b = login(anon_client, "nobody", "wrong password")
    assert a.status_code == b.status_code == 401
    assert a.json() == b.json()
    assert a.headers["www-authenticate"].startswith("Bearer")


def test_tokens_never_travel_in_urls(anon_client, api_tokens):
    tok = api_tokens["viewer"]
    for q in ("access_token", "token"):
        assert anon_client.get(ME, params={q: tok}).status_code == 401


def test_revoked_token_is_refused_on_the_next_request(anon_client, viewer_client):
    r = viewer_client.post("/api/v1/tokens", json={"name": "script", "expires_days": 1})
    assert r.status_code == 201, r.text
    tok = r.json()
    assert anon_client.get(ME, headers=bearer(tok["token"])).status_code == 200
    assert viewer_client.delete(f"/api/v1/tokens/{tok['id']}").json()["active"] is False
    r = anon_client.get(ME, headers=bearer(tok["token"]))
    assert r.status_code == 401 and r.json()["detail"][0]["type"] == "invalid_token"


def test_expired_token_is_refused(anon_client, viewer_client, clock):
    tok = viewer_client.post("/api/v1/tokens", json={"name": "short", "expires_days": 1}).json()
    assert datetime.fromisoformat(tok["expires_at"]) == clock.now + timedelta(days=1)
    clock.advance(days=1, seconds=1)
    assert anon_client.get(ME, headers=bearer(tok["token"])).status_code == 401


def test_a_token_cannot_mint_a_stronger_one(anon_client, technician_client, viewer_client):
    r = viewer_client.post("/api/v1/tokens", json={"name": "up", "role": "technician"})
    assert r.status_code == 403 and r.json()["detail"][0]["loc"] == ["body", "role"]
    # a technician's viewer token acts as viewer, and cannot mint a technician token
    weak = technician_client.post("/api/v1/tokens", json={"name": "ro", "role": "viewer"})
    assert weak.status_code == 201 and weak.json()["role"] == "viewer"
    weak_client = make_client(anon_client.app, weak.json()["token"])
    assert weak_client.get(ME).json() == {**weak_client.get(ME).json(), "role": "viewer",
                                          "user_role": "technician"}
    assert weak_client.post("/api/v1/tokens", json={"name": "x", "role": "technician"}
                            ).status_code == 403
    assert weak_client.post("/api/v1/devices", json=device_body()).status_code == 403
    # and nobody but an admin makes tokens for another user
    r = technician_client.post("/api/v1/tokens", json={"name": "x", "user": "test-viewer"})
    assert r.status_code == 403


def test_disabled_users_credentials_are_refused(client, anon_client, api_tokens):
    uid = {u["name"]: u["id"] for u in client.get("/api/v1/users").json()["items"]}
    assert client.patch(f"/api/v1/users/{uid['test-viewer']}",
                        json={"disabled": True}).status_code == 200
    assert anon_client.get(ME, headers=bearer(api_tokens["viewer"])).status_code == 401
    assert login(anon_client, "test-viewer").status_code == 401


def test_a_demoted_users_tokens_are_demoted(client, technician_client):
    uid = {u["name"]: u["id"] for u in client.get("/api/v1/users").json()["items"]}
    client.patch(f"/api/v1/users/{uid['test-technician']}", json={"role": "viewer"})
    assert technician_client.get(ME).json()["role"] == "viewer"
    assert technician_client.post("/api/v1/devices", json=device_body()).status_code == 403


# --- browser sessions ------------------------------------------------------------------------

@pytest.fixture()
def browser(app, api_tokens):
    """A browser on HTTPS (Secure cookies are sent back)."""
    return make_client(app, base_url="https://testserver")


def sign_in(browser, user: str = "test-technician"):
    r = browser.post(SESSION, json={"username": user, "password": TEST_PASSWORD})
    assert r.status_code == 200, r.text
    return r


def _set_cookies(r) -> dict[str, str]:
    return {h.split("=", 1)[0]: h for h in r.headers.get_list("set-cookie")}


def test_session_cookie_attributes(browser):
    r = sign_in(browser)
    cookies = _set_cookies(r)
    session = cookies["valverig_session"].lower()
    assert "httponly" in session and "secure" in session and "samesite=strict" in session
    csrf = cookies["valverig_csrf"].lower()
    assert "httponly" not in csrf and "samesite=strict" in csrf
    body = r.json()
    assert body["user"]["name"] == "test-technician" and body["user"]["via"] == "session"
    assert body["csrf_token"] == browser.cookies["valverig_csrf"]
    assert browser.cookies["valverig_session"] not in r.text
    assert browser.get(ME).json()["via"] == "session"


def test_cookie_is_not_secure_on_loopback_http(app, api_tokens):
    local = make_client(app, base_url="http://127.0.0.1:8000")
    r = local.post(SESSION, json={"username": "test-viewer", "password": TEST_PASSWORD})
    assert r.status_code == 200
    assert "secure" not in _set_cookies(r)["valverig_session"].lower()


def test_a_cookie_write_needs_the_csrf_token(browser):
    csrf = sign_in(browser).json()["csrf_token"]
    r = browser.post("/api/v1/devices", json=device_body())
    assert r.status_code == 403
    assert r.json()["detail"][0] == {**r.json()["detail"][0], "type": "csrf",
                                     "loc": ["header", "X-CSRF-Token"]}
    r = browser.post("/api/v1/devices", json=device_body(), headers={"X-CSRF-Token": "forged"})
    assert r.status_code == 403
    r = browser.post("/api/v1/devices", json=device_body(), headers={"X-CSRF-Token": csrf})
    assert r.status_code == 201, r.text
    # reads and downloads need no CSRF token: the cookie suffices
    pid = browser.get("/api/v1/profiles").json()["items"][0]["id"]
    csv = browser.get(f"/api/v1/profiles/{pid}/csv")
    assert csv.status_code == 200 and csv.text.startswith("angle_deg")


def test_sign_out_revokes_the_session(browser):
    csrf = sign_in(browser).json()["csrf_token"]
    cookie = browser.cookies["valverig_session"]
    assert browser.delete(SESSION).status_code == 403  # without CSRF
    r = browser.delete(SESSION, headers={"X-CSRF-Token": csrf})
    assert r.status_code == 204
    assert "valverig_session" not in browser.cookies
    # the old cookie value itself is dead on the server, not only forgotten by the browser
    replay = make_client(browser.app, base_url="https://testserver")
    replay.cookies.set("valverig_session", cookie)
    assert replay.get(ME).status_code == 401


def test_session_expires(browser, clock):
    sign_in(browser)
    assert browser.get(ME).status_code == 200
    clock.advance(hours=12, seconds=1)
    r = browser.get(ME)
    assert r.status_code == 401 and r.json()["detail"][0]["type"] == "invalid_session"


def test_new_password_signs_the_user_out(client, browser):
    sign_in(browser, "test-viewer")
    uid = {u["name"]: u["id"] for u in client.get("/api/v1/users").json()["items"]}
    r = client.patch(f"/api/v1/users/{uid['test-viewer']}", json={"password": "a new secret 1"})
    assert r.status_code == 200
    assert browser.get(ME).status_code == 401


# --- throttling ------------------------------------------------------------------------------

def test_delay_grows_exponentially_and_is_capped():
    assert [throttle.delay_s(n) for n in range(4, 12)] == [0, 1, 2, 4, 8, 16, 30, 30]


def test_login_throttling(app, api_tokens, clock):
    attacker = make_client(app, client=("203.0.113.7", 40000))
    other_place = make_client(app, client=("198.51.100.2", 40000))
    third_place = make_client(app, client=("192.0.2.9", 40000))
    for _ in range(5):
        assert login(attacker, "test-viewer", "guess").status_code == 401
    r = login(attacker, "test-viewer", "guess")
    assert r.status_code == 429
    assert r.headers["retry-after"] == "1"
    assert r.json()["detail"][0]["type"] == "throttled"
    # the user is throttled from everywhere, even with the right password...
    assert login(other_place, "test-viewer").status_code == 429
    # ...and other users are not, from that address either (colleagues behind one NAT)
    assert login(attacker, "test-technician").status_code == 200
    assert login(other_place, "test-technician").status_code == 200
    # each further failure doubles the wait
    clock.advance(seconds=1)
    assert login(attacker, "test-viewer", "guess").status_code == 401
    r = login(attacker, "test-viewer", "guess")
    assert r.status_code == 429 and r.headers["retry-after"] == "2"
    for expected in (4, 8, 16, 30, 30):
        clock.advance(seconds=int(r.headers["retry-after"]))
        assert login(attacker, "test-viewer", "guess").status_code == 401
        r = login(attacker, "test-viewer", "guess")
        assert r.status_code == 429 and r.headers["retry-after"] == str(expected)
    # a success resets the user's count (the attacker's address stays throttled)
    clock.advance(seconds=30)
    assert login(other_place, "test-viewer").status_code == 200
    assert login(third_place, "test-viewer", "typo").status_code == 401
    assert login(third_place, "test-viewer").status_code == 200
    assert login(attacker, "test-admin", "guess").status_code == 401
    r = login(attacker, "test-admin")
    assert r.status_code == 429 and r.headers["retry-after"] == "30"
    # failures older than the window count no more
    clock.advance(minutes=16)
    assert login(attacker, "test-admin").status_code == 200


def test_password_spraying_throttles_the_address(app, api_tokens, clock):
    sprayer = make_client(app, client=("203.0.113.9", 40000))
    elsewhere = make_client(app, client=("198.51.100.3", 40000))
    for name in ("ann", "bob", "cid", "dan", "test-viewer"):
        assert login(sprayer, name, "guess").status_code == 401
    # five failures over several names: the address is throttled, for every user...
    r = login(sprayer, "test-technician")
    assert r.status_code == 429 and r.headers["retry-after"] == "1"
    # ...and nobody elsewhere is; none of the sprayed names has five failures
    assert login(elsewhere, "test-technician").status_code == 200
    assert login(elsewhere, "test-viewer").status_code == 200
    clock.advance(seconds=1)
    assert login(sprayer, "eve", "guess").status_code == 401
    r = login(sprayer, "test-technician")
    assert r.status_code == 429 and r.headers["retry-after"] == "2"
    clock.advance(minutes=16)
    assert login(sprayer, "test-technician").status_code == 200


def test_browser_sign_in_is_throttled_too(app, api_tokens, clock):
    b = make_client(app, base_url="https://testserver", client=("203.0.113.8", 1))
    for _ in range(5):
        assert b.post(SESSION, json={"username": "test-admin", "password": "x"}
                      ).status_code == 401
    r = b.post(SESSION, json={"username": "test-admin", "password": TEST_PASSWORD})
    assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1


# --- secrets stay secret ---------------------------------------------------------------------

def test_passwords_and_tokens_never_appear_in_logs_or_answers(app, client, anon_client,
                                                              api_tokens, caplog):
    caplog.set_level(logging.DEBUG)
    new_password = "p4ssw0rd-that-must-not-leak"
    r = client.post("/api/v1/users", json={"name": "eve", "role": "technician",
                                           "password": new_password})
    assert r.status_code == 201
    created = r.json()
    assert set(created) == {"id", "name", "role", "disabled", "created_at", "updated_at"}
    answers = [r.text]
    r = login(anon_client, "eve", new_password)
    answers.append(r.text.replace(r.json()["access_token"], ""))
    login_token = r.json()["access_token"]
    answers.append(login(anon_client, "eve", "wrong-" + new_password).text)
    b = make_client(app, base_url="https://testserver")
    r = b.post(SESSION, json={"username": "eve", "password": new_password})
    session_cookie = b.cookies["valverig_session"]
    answers.append(r.text)
    eve = make_client(app, login_token)
    r = eve.post("/api/v1/tokens", json={"name": "ci"})
    api_token = r.json()["token"]
    answers.append(r.text.replace(api_token, ""))
    answers += [eve.get("/api/v1/tokens").text, client.get("/api/v1/tokens").text,
                client.get("/api/v1/users").text, client.get("/api/v1/audit?limit=500").text,
                eve.get(ME).text]
    # a bad body with a password: the 422 does not echo it
    answers.append(client.post("/api/v1/users", json={"name": "x y", "role": "viewer",
                                                      "password": new_password}).text)
    answers.append(client.post("/api/v1/users", json={"name": "short", "role": "viewer",
                                                      "password": "s3cr"}).text)
    secrets = [new_password, login_token, api_token, session_cookie, "s3cr",
               *api_tokens.values()]
    for secret in secrets:
        assert secret not in caplog.text
        for text in answers:
            assert secret not in text


def test_stored_tokens_are_hashes(client, session):
    from sqlalchemy import select

    from valverig.db.models import ApiToken, User

    raw = client.post("/api/v1/tokens", json={"name": "h"}).json()["token"]
    stored = [t.token_hash for t in session.scalars(select(ApiToken))]
    assert raw not in stored and all(len(h) == 64 for h in stored)
    assert all(u.password_hash.startswith("$argon2id$") for u in session.scalars(select(User)))


# --- headers ---------------------------------------------------------------------------------

def test_security_headers_everywhere(anon_client, client):
    for r in (anon_client.get("/api/v1/health"), anon_client.get("/api/v1/profiles"),
              client.get("/api/v1/devices/987654"), anon_client.get("/openapi.json"),
              anon_client.get("/no/such/page")):
        assert r.headers["x-content-type-options"] == "nosniff"
        assert r.headers["referrer-policy"] == "no-referrer"
        csp = r.headers["content-security-policy"]
        assert "script-src 'self';" in csp and "frame-ancestors 'none'" in csp
        assert "unsafe-inline" not in csp.split("script-src")[1].split(";")[0]
    docs = anon_client.get("/docs")
    assert docs.status_code == 200 and "cdn.jsdelivr.net" in docs.headers[
        "content-security-policy"]
    schema = anon_client.get("/openapi.json").json()
    assert schema["components"]["securitySchemes"]["bearer"]["flows"]["password"][
        "tokenUrl"] == "/api/v1/auth/token"


def test_no_wildcard_cors(database):
    from pydantic import ValidationError

    from valverig.api.app import create_app
    from valverig.config import Settings

    with pytest.raises(ValidationError, match="wildcard"):
        Settings(database_url=database.url, cors_origins="*")
    plain = make_client(create_app(Settings(database_url=database.url)))
    r = plain.options("/api/v1/health", headers={"Origin": "https://evil.example",
                                                 "Access-Control-Request-Method": "GET"})
    assert "access-control-allow-origin" not in r.headers
    app = create_app(Settings(database_url=database.url, cors_origins="https://ui.example"))
    c = make_client(app)
    ok = c.options("/api/v1/profiles", headers={"Origin": "https://ui.example",
                                                "Access-Control-Request-Method": "POST",
                                                "Access-Control-Request-Headers": "x-csrf-token"})
    assert ok.headers["access-control-allow-origin"] == "https://ui.example"
    bad = c.get("/api/v1/health", headers={"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in bad.headers


# --- a token's last use ------------------------------------------------------------------------

def _last_used(db, token_id: int):
    from valverig.db.models import ApiToken

    with db.sessionmaker() as s:
        return s.get(ApiToken, token_id).last_used_at


def test_last_use_is_recorded_by_writes_and_reads_without_waiting(app, db, api_tokens, clock):
    """The role check shares the request's transaction. A write holds the write lock from
    its start (SQLite), so a token's first use in a write records the use in that
    transaction; a second transaction would wait for the lock the request holds."""
    import time

    from valverig.db.models import ApiToken

    tech = make_client(app, api_tokens["technician"])
    tid = next(t["id"] for t in tech.get("/api/v1/tokens").json()["items"])
    with db.sessionmaker() as s:
        s.get(ApiToken, tid).last_used_at = None
        s.commit()
    t0 = time.monotonic()
    r = tech.post("/api/v1/devices", json=device_body())
    assert r.status_code == 201, r.text
    assert time.monotonic() - t0 < 2.0  # the busy timeout is 10 s
    first = _last_used(db, tid)
    assert first is not None and abs((first - clock.now).total_seconds()) < 1
    clock.advance(minutes=1)
    assert tech.get(ME).status_code == 200
    assert _last_used(db, tid) == first  # at most one update per 5 minutes
    clock.advance(minutes=5)
    assert tech.get(ME).status_code == 200
    assert abs((_last_used(db, tid) - clock.now).total_seconds()) < 1
    viewer = make_client(app, api_tokens["viewer"])
    vid = next(t["id"] for t in viewer.get("/api/v1/tokens").json()["items"])
    before = _last_used(db, vid)
    clock.advance(minutes=6)
    refused = viewer.post("/api/v1/devices", json=device_body(serial="SN-touch-v"))
    assert refused.status_code == 403
    # the refused write rolled back, its touch with it; nothing was half-stored
    assert _last_used(db, vid) == before
