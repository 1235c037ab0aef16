"""Sign-in (bearer token, browser session with CSRF), expiry, revocation, throttling,
secrets kept out of logs and answers, security headers."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta

import pytest

from helpers.api_builders import device_body
from helpers.auth import TEST_PASSWORD, make_client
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


def _user_ids(admin) -> dict[str, int]:
    return {u["name"]: u["id"] for u in admin.get("/api/v1/users").json()["items"]}


def _update_audit(admin, user_id: int) -> dict:
    rows = admin.get("/api/v1/audit", params={"action": "update_user", "target_type": "users",
                                              "target_id": str(user_id)}).json()["items"]
    return rows[0]["details"]


def test_disabling_revokes_the_users_tokens_for_good(client, anon_client, api_tokens):
    """Issue 14, item 7a: a disabled user's tokens used to be refused only while disabled;
    re-enabling brought them back."""
    uid = _user_ids(client)["test-viewer"]
    extra = client.post("/api/v1/tokens", json={"name": "ci", "user": "test-viewer"}).json()
    sign_in_token = login(anon_client, "test-viewer").json()["access_token"]
    r = client.patch(f"/api/v1/users/{uid}", json={"disabled": True})
    assert r.status_code == 200, r.text
    assert _update_audit(client, uid)["revoked"] == {"api_tokens": 2, "login_tokens": 1,
                                                     "sessions": 0}
    r = client.patch(f"/api/v1/users/{uid}", json={"disabled": False, "keep_tokens": True,
                                                   "password": "a new secret 0"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "keep_tokens"]
    assert client.patch(f"/api/v1/users/{uid}", json={"disabled": False}).status_code == 200
    for token in (api_tokens["viewer"], extra["token"], sign_in_token):
        assert anon_client.get(ME, headers=bearer(token)).status_code == 401
    listed = client.get("/api/v1/tokens", params={"user": "test-viewer",
                                                  "include_inactive": True}).json()["items"]
    assert listed and all(t["revoked_at"] and not t["active"] for t in listed)
    # the user signs in again and gets new credentials; only those work
    assert anon_client.get(ME, headers=bearer(login(anon_client, "test-viewer").json()[
        "access_token"])).status_code == 200


def test_reenabling_revokes_tokens_left_active_by_an_older_disabling(client, anon_client, db,
                                                                     api_tokens):
    from sqlalchemy import text

    with db.engine.begin() as conn:  # disabled before the rule: its token was never revoked
        conn.execute(text("UPDATE users SET disabled = true WHERE name = 'test-viewer'"))
    uid = _user_ids(client)["test-viewer"]
    assert client.patch(f"/api/v1/users/{uid}", json={"disabled": False}).status_code == 200
    assert _update_audit(client, uid)["revoked"]["api_tokens"] == 1
    assert anon_client.get(ME, headers=bearer(api_tokens["viewer"])).status_code == 401


def test_a_password_reset_revokes_the_users_api_tokens(client, anon_client, api_tokens):
    """Item 7b: by default; ``keep_tokens: true`` keeps them (the user is signed out all the
    same)."""
    ids = _user_ids(client)
    sign_in_token = login(anon_client, "test-technician").json()["access_token"]
    r = client.patch(f"/api/v1/users/{ids['test-technician']}",
                     json={"password": "a new secret 1"})
    assert r.status_code == 200, r.text
    assert anon_client.get(ME, headers=bearer(api_tokens["technician"])).status_code == 401
    assert anon_client.get(ME, headers=bearer(sign_in_token)).status_code == 401
    details = _update_audit(client, ids["test-technician"])
    assert details["password"] == "changed" and "a new secret 1" not in str(details)
    assert details["revoked"] == {"api_tokens": 1, "login_tokens": 1, "sessions": 0}

    browser = make_client(client.app, base_url="https://testserver")
    sign_in(browser, "test-viewer")
    r = client.patch(f"/api/v1/users/{ids['test-viewer']}",
                     json={"password": "a new secret 2", "keep_tokens": True})
    assert r.status_code == 200, r.text
    assert anon_client.get(ME, headers=bearer(api_tokens["viewer"])).status_code == 200
    assert browser.get(ME).status_code == 401
    details = _update_audit(client, ids["test-viewer"])
    assert details["keep_tokens"] is True
    assert details["revoked"] == {"api_tokens": 0, "login_tokens": 0, "sessions": 1}


@pytest.mark.parametrize(("body", "reason"), [
    ({"keep_tokens": True}, "only for a new password"),
    ({"keep_tokens": True, "role": "viewer"}, "only for a new password"),
    ({"keep_tokens": True, "disabled": True, "password": "a new secret 3"},
     "disabling a user revokes all their tokens")])
def test_keep_tokens_goes_only_with_a_new_password(client, api_tokens, body, reason):
    uid = _user_ids(client)["test-viewer"]
    r = client.patch(f"/api/v1/users/{uid}", json=body)
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "keep_tokens"] and d["type"] == "value_error"
    assert reason in d["msg"]
    user = client.get(f"/api/v1/users/{uid}").json()
    assert user["disabled"] is False and user["role"] == "viewer"
    assert client.patch(f"/api/v1/users/{uid}", json={"keep_tokens": False}).status_code == 200


def test_changing_your_own_password_keeps_only_this_credential(client, anon_client,
                                                                api_tokens):
    """An admin's own new password: the token that sends the request keeps working (the
    change must not cut itself off); every other token and session of theirs is revoked."""
    me = client.get(ME).json()["id"]
    other = client.post("/api/v1/tokens", json={"name": "script"}).json()["token"]
    browser = make_client(client.app, base_url="https://testserver")
    sign_in(browser, "test-admin")
    r = client.patch(f"/api/v1/users/{me}", json={"password": "a new secret 4"})
    assert r.status_code == 200, r.text
    assert client.get(ME).status_code == 200
    assert anon_client.get(ME, headers=bearer(other)).status_code == 401
    assert browser.get(ME).status_code == 401
    assert _update_audit(client, me)["revoked"] == {"api_tokens": 1, "login_tokens": 0,
                                                    "sessions": 1}
    # from a browser session: that session stays, the bearer token goes
    csrf = browser.post(SESSION, json={"username": "test-admin",
                                       "password": "a new secret 4"}).json()["csrf_token"]
    r = browser.patch(f"/api/v1/users/{me}", json={"password": "a new secret 5"},
                      headers={"X-CSRF-Token": csrf})
    assert r.status_code == 200, r.text
    assert browser.get(ME).status_code == 200
    assert client.get(ME).status_code == 401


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
    # the name is throttled from that address only: elsewhere, the right password gets in
    # (issue 14: failures from one address must not lock the owner out from everywhere)...
    assert login(other_place, "test-viewer").status_code == 200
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


def _throttled_rows(admin) -> list[dict]:
    page = admin.get("/api/v1/audit", params={"action": "sign_in_throttled", "limit": 500})
    assert page.status_code == 200, page.text
    return page.json()["items"]


def test_guessing_from_one_address_never_locks_the_owner_out(app, client, api_tokens, clock):
    """Issue 14, item 3: one wrong password sent each time Retry-After expired used to keep
    the admin out from every other address. Thirty simulated minutes of that (twice the
    15-minute window, so the attack is in its steady state): the owner, signing in from an
    address that has not failed right after each of the attacker's failures, always gets in,
    and the attacker's address stays throttled."""
    attacker = make_client(app, client=("203.0.113.66", 40000))
    owner = make_client(app, client=("10.1.2.3", 1234))
    admin_id = client.get(ME).json()["id"]
    end = clock.now + 2 * throttle.WINDOW
    failures, waits = 0, []
    while clock.now < end:
        r = login(attacker, "test-admin", "wrong guess")
        if r.status_code == 429:  # the attacker waits exactly as long as it is told
            waits.append(int(r.headers["retry-after"]))
            clock.advance(seconds=waits[-1])
            continue
        assert r.status_code == 401, r.text
        failures += 1
        assert login(owner, "test-admin").status_code == 200
    assert failures >= 60 and len(waits) == failures - throttle.FREE_ATTEMPTS + 1
    # the attacker's own address stays throttled at the cap, even for the right password
    assert waits[-1] == 30
    assert login(attacker, "test-admin", "wrong guess").status_code == 401
    r = login(attacker, "test-admin")
    assert r.status_code == 429 and r.headers["retry-after"] == "30"
    # every refusal is in the audit trail: the name tried, where from, the wait; no password
    rows = _throttled_rows(client)
    assert [r["details"]["retry_after_s"] for r in reversed(rows)] == [*waits, 30]
    newest = rows[0]
    assert newest["actor"] == "(anonymous)" and newest["via"] == "anonymous"
    assert newest["user_id"] is None and newest["client_address"] == "203.0.113.66"
    assert newest["target_type"] == "users" and newest["target_id"] == str(admin_id)
    assert newest["details"] == {"method": "POST", "path": TOKEN, "username": "test-admin",
                                 "retry_after_s": 30, "rules": ["user_address"]}
    assert "wrong guess" not in str(rows) and TEST_PASSWORD not in str(rows)


def test_a_name_guessed_from_many_addresses_slows_down_for_seconds(app, client, api_tokens,
                                                                    clock):
    """The per-name count over all addresses: each address that has failed waits a few
    seconds (never minutes); an address that has not failed is never held back."""
    owner = make_client(app, client=("10.1.2.3", 1234))
    owner_browser = make_client(app, base_url="https://testserver", client=("10.1.2.3", 1234))
    assert login(owner, "test-viewer", "typo").status_code == 401
    bots = [make_client(app, client=(f"198.18.0.{i}", 40000)) for i in range(1, 9)]
    for bot in bots:  # one free guess per fresh address
        assert login(bot, "test-viewer", "guess").status_code == 401
    r = login(bots[0], "test-viewer", "guess")
    assert r.status_code == 429 and r.headers["retry-after"] == "4"
    assert throttle.USER_MAX_DELAY_S == 4
    fresh = make_client(app, client=("192.0.2.201", 1))
    assert login(fresh, "test-viewer", "guess").status_code == 401
    # the owner's address has failed (the typo): it waits seconds, then gets in
    r = owner_browser.post(SESSION, json={"username": "test-viewer", "password": TEST_PASSWORD})
    assert r.status_code == 429 and r.headers["retry-after"] == "4"
    clock.advance(seconds=4)
    assert login(owner, "test-viewer").status_code == 200
    # the guessing goes on: the addresses that have failed are held back again...
    clock.advance(seconds=1)
    for bot in bots[:throttle.FREE_ATTEMPTS]:
        assert login(bot, "test-viewer", "guess").status_code == 401
    r = login(bots[-1], "test-viewer", "guess")
    assert r.status_code == 429 and r.headers["retry-after"] == "1"
    # ...and an address that has not failed is not: the right password gets in at once
    assert login(make_client(app, client=("192.0.2.202", 1)), "test-viewer").status_code == 200
    rows = _throttled_rows(client)
    assert [(r["client_address"], r["details"]["path"], r["details"]["rules"])
            for r in reversed(rows)] == [("198.18.0.1", TOKEN, ["user"]),
                                         ("10.1.2.3", SESSION, ["user"]),
                                         ("198.18.0.8", TOKEN, ["user"])]
    # other names are not slowed down at all, not even from the bots' addresses
    assert login(bots[1], "test-technician").status_code == 200


def test_a_success_elsewhere_does_not_wash_the_attackers_count(app, api_tokens, clock):
    attacker = make_client(app, client=("203.0.113.67", 40000))
    owner = make_client(app, client=("10.1.2.4", 1234))
    for _ in range(throttle.FREE_ATTEMPTS):
        assert login(attacker, "test-technician", "guess").status_code == 401
    assert login(owner, "test-technician").status_code == 200
    r = login(attacker, "test-technician", "guess")
    assert r.status_code == 429 and r.headers["retry-after"] == "1"
    # the owner's success from the attacker's own address would reset it: that needs the
    # password
    clock.advance(seconds=1)
    assert login(attacker, "test-technician").status_code == 200
    assert login(attacker, "test-technician", "guess").status_code == 401
    assert login(attacker, "test-technician", "guess").status_code == 401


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
