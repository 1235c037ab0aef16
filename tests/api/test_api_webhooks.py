"""Issue 21: webhooks. An admin registers a receiver; a run that ends is POSTed to it as
JSON with an HMAC-SHA256 signature; a receiver that fails is retried with back-off and the
delivery log says so; a URL outside the allowed hosts is refused; bad input is a 422 naming
the field with nothing stored."""

from __future__ import annotations

import hashlib
import hmac
import json
import threading
import time
from collections.abc import Iterator
from datetime import timedelta
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from sqlalchemy import select, update

from helpers.auth import make_client
from helpers.waiting import wait_for
from valverig.db.models import Run, Webhook, utcnow
from valverig.db.session import transaction

W = "/api/v1/webhooks"
SECRET = "a-shared-secret-of-the-lab"


class Receiver:
    """An HTTP receiver on loopback: records each request, answers from ``codes`` (the last
    one repeats), optionally slowly."""

    def __init__(self, codes: list[int], delay_s: float = 0.0) -> None:
        self.codes = list(codes)
        self.delay_s = delay_s
        self.got: list[tuple[dict[str, str], bytes]] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers["Content-Length"]))
                outer.got.append(({k.lower(): v for k, v in self.headers.items()}, body))
                time.sleep(outer.delay_s)
                code = outer.codes.pop(0) if len(outer.codes) > 1 else outer.codes[0]
                self.send_response(code)
                self.send_header("Content-Length", "0")
                self.end_headers()

            def log_message(self, *args: object) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/hook"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def hooked(database, db, api_tokens) -> Iterator:
    """An app that allows webhooks to loopback and retries fast (0.2 s, then 0.4 s, ...)."""
    from valverig.api.app import create_app
    from valverig.config import Settings

    app = create_app(Settings(database_url=database.url, webhook_allowed_hosts=["127.0.0.1"],
                              webhook_retry_first_s=0.2))
    with make_client(app, api_tokens["admin"]) as c:
        yield c


def _end_run(db, client, status: str = "finished", verdict: str | None = "pass") -> int:
    """A queued run of the demo job, ended as its worker would record it."""
    job = client.get("/api/v1/jobs").json()["items"][0]
    run_id = client.post(f"/api/v1/jobs/{job['id']}/runs", json={}).json()["id"]
    now = utcnow()
    with transaction(db.sessionmaker) as s:
        s.execute(update(Run).where(Run.id == run_id).values(
            status=status, verdict=verdict, started_at=now - timedelta(seconds=20),
            finished_at=now, metrics={"torque_rms_error_pct": 1.25},
            abort_reason=None if status == "finished" else "rig lost: test"))
    return run_id


def _hook(client, url: str, events: list[str]) -> dict:
    r = client.post(W, json={"url": url, "events": events, "secret": SECRET})
    assert r.status_code == 201, r.text
    assert "secret" not in r.json()
    return r.json()


def _verify(headers: dict[str, str], body: bytes) -> None:
    ts = headers["x-valverig-timestamp"]
    mac = hmac.new(SECRET.encode(), f"{ts}.".encode() + body, hashlib.sha256).hexdigest()
    assert hmac.compare_digest(headers["x-valverig-signature"], f"sha256={mac}")
    assert abs(time.time() - int(ts)) < 300


def test_a_finished_run_is_posted_signed_and_the_delivery_recorded(hooked, db):
    rx = Receiver([204])
    try:
        hook = _hook(hooked, rx.url, ["run.finished", "run.aborted"])
        run_id = _end_run(db, hooked)
        wait_for(lambda: rx.got, 30, "the delivery")
        headers, body = rx.got[0]
        _verify(headers, body)
        msg = json.loads(body)
        assert headers["x-valverig-event"] == "run.finished" == msg["event"]
        assert msg["data"]["id"] == run_id and msg["data"]["verdict"] == "pass"
        assert msg["data"]["serial"] == "DEMO-SY-5000" and msg["data"]["rig"] == "sim-1"
        assert msg["data"]["metrics"] == {"torque_rms_error_pct": 1.25}
        d = wait_for(lambda: (p := hooked.get(f"{W}/{hook['id']}/deliveries").json())[
            "items"] and p["items"][0]["status"] == "delivered" and p["items"][0], 30,
            "the delivery's record")
        assert d["event"] == "run.finished" and d["subject_id"] == run_id
        assert d["attempts"] == 1 and d["attempt_log"][0]["status_code"] == 204
        assert int(headers["x-valverig-delivery"]) == d["id"]
        # an aborted run is an event of its own; a second pass sends nothing twice
        aborted = _end_run(db, hooked, status="aborted", verdict=None)
        wait_for(lambda: len(rx.got) >= 2, 30, "the second delivery")
        time.sleep(2.5)  # two more dispatcher passes
        assert len(rx.got) == 2
        msg = json.loads(rx.got[1][1])
        assert msg["event"] == "run.aborted" and msg["data"]["id"] == aborted
        assert msg["data"]["abort_reason"] == "rig lost: test"
    finally:
        rx.close()


def test_a_lot_is_sent_when_its_last_run_has_ended(hooked, db):
    rx = Receiver([200])
    try:
        _hook(hooked, rx.url, ["lot.finished"])
        job = hooked.get("/api/v1/jobs").json()["items"][0]
        r = hooked.post(f"/api/v1/jobs/{job['id']}/lots", json={"serials": ["L-1", "L-2"],
                                                                  "name": "morning lot"})
        assert r.status_code == 201, r.text
        lot = r.json()
        first, second = (run["id"] for run in lot["runs"])
        now = utcnow()
        with transaction(db.sessionmaker) as s:
            s.execute(update(Run).where(Run.id == first).values(
                status="finished", verdict="pass", started_at=now, finished_at=now))
        time.sleep(2.5)  # two dispatcher passes: one run of two ended, no event yet
        assert rx.got == []
        with transaction(db.sessionmaker) as s:
            s.execute(update(Run).where(Run.id == second).values(
                status="finished", verdict="fail", started_at=now, finished_at=utcnow()))
        wait_for(lambda: rx.got, 30, "the lot's delivery")
        headers, body = rx.got[0]
        _verify(headers, body)
        msg = json.loads(body)
        assert msg["event"] == "lot.finished"
        assert msg["data"]["id"] == lot["id"] and msg["data"]["name"] == "morning lot"
        assert msg["data"]["counts"] == {"pass": 1, "marginal": 0, "fail": 1,
                                         "no_verdict": 0, "pending": 0}
        assert msg["data"]["yield_pct"] == 50.0
    finally:
        rx.close()


def test_a_receiver_that_answers_500_is_retried_and_the_log_says_so(hooked, db):
    rx = Receiver([500, 500, 200])
    try:
        hook = _hook(hooked, rx.url, ["run.finished"])
        _end_run(db, hooked)
        d = wait_for(lambda: (p := hooked.get(f"{W}/{hook['id']}/deliveries").json())[
            "items"] and p["items"][0]["status"] == "delivered" and p["items"][0], 60,
            "the delivery after its retries")
        assert d["attempts"] == 3
        assert [a["status_code"] for a in d["attempt_log"]] == [500, 500, 200]
        assert [a["error"] for a in d["attempt_log"]] == ["HTTP 500", "HTTP 500", None]
        assert len(rx.got) == 3
        assert len({h["x-valverig-delivery"] for h, _ in rx.got}) == 1  # one delivery
        for h, b in rx.got:
            _verify(h, b)
    finally:
        rx.close()


def test_a_delivery_that_keeps_failing_is_given_up_when_it_expires(database, db, api_tokens):
    from valverig.api.app import create_app
    from valverig.config import Settings

    rx = Receiver([503])
    app = create_app(Settings(database_url=database.url, webhook_allowed_hosts=["127.0.0.1"],
                              webhook_retry_first_s=0.2, webhook_retry_for_s=1.0))
    try:
        with make_client(app, api_tokens["admin"]) as c:
            hook = _hook(c, rx.url, ["run.finished"])
            _end_run(db, c)
            d = wait_for(lambda: (p := c.get(f"{W}/{hook['id']}/deliveries",
                                             params={"status": "failed"}).json())["items"]
                         and p["items"][0], 60, "the delivery to fail")
            assert d["attempts"] >= 2 and d["last_status_code"] == 503
    finally:
        rx.close()


def test_runs_that_ended_before_the_hook_are_not_sent(hooked, db):
    _end_run(db, hooked)
    rx = Receiver([200])
    try:
        hook = _hook(hooked, rx.url, ["run.finished"])
        time.sleep(2.5)
        assert rx.got == []
        assert hooked.get(f"{W}/{hook['id']}/deliveries").json()["total"] == 0
    finally:
        rx.close()


def test_a_slow_receiver_does_not_slow_the_api(hooked, db):
    rx = Receiver([200], delay_s=5.0)
    try:
        _hook(hooked, rx.url, ["run.finished"])
        _end_run(db, hooked)
        wait_for(lambda: rx.got, 30, "the delivery to start")
        t0 = time.monotonic()
        assert hooked.get("/api/v1/runs").status_code == 200
        assert time.monotonic() - t0 < 4.0  # the receiver still holds the delivery
    finally:
        rx.close()


@pytest.mark.parametrize(("body", "loc", "says"), [
    ({"url": "http://10.0.0.7/hook"}, "url", "not among the allowed webhook hosts"),
    ({"url": "ftp://127.0.0.1/hook"}, "url", "only http:// and https://"),
    ({"url": "http://user:pw@127.0.0.1/hook"}, "url", "no user name or password"),
    ({"secret": "short"}, "secret", "at least 16"),
    ({"secret": "a secret with a\nnewline"}, "secret", "printable"),
    ({"events": ["run.exploded"]}, "events", "Input should be"),
    ({"events": []}, "events", "at least 1"),
    ({"events": ["run.finished", "run.finished"]}, "events", "listed twice"),
])
def test_bad_input_is_a_422_naming_the_field_and_nothing_is_stored(hooked, db, body, loc,
                                                                   says):
    good = {"url": "http://127.0.0.1:9/hook", "events": ["run.finished"], "secret": SECRET}
    r = hooked.post(W, json={**good, **body})
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"][:2] == ["body", loc] and says in d["msg"], d
    with db.sessionmaker() as s:
        assert s.scalars(select(Webhook)).all() == []


def test_without_allowed_hosts_no_webhook_is_accepted(client):
    r = client.post(W, json={"url": "http://127.0.0.1:9/hook", "events": ["run.finished"],
                             "secret": SECRET})
    assert r.status_code == 422
    assert "VALVERIG_WEBHOOK_ALLOWED_HOSTS" in r.json()["detail"][0]["msg"]


def test_only_admins_manage_webhooks(hooked, technician_client, viewer_client):
    body = {"url": "http://127.0.0.1:9/hook", "events": ["run.finished"], "secret": SECRET}
    for c in (technician_client, viewer_client):
        assert c.post(W, json=body).status_code == 403
        assert c.get(W).status_code == 403
    hook = _hook(hooked, body["url"], body["events"])
    assert technician_client.get(f"{W}/{hook['id']}/deliveries").status_code == 403
    # deleting stops it; the record stays; the creation is audited
    r = hooked.delete(f"{W}/{hook['id']}")
    assert r.status_code == 200 and r.json()["active"] is False
    assert hooked.get(f"{W}/{hook['id']}").json()["active"] is False
    assert hooked.get(f"{W}/999").status_code == 404
    audit = hooked.get("/api/v1/audit", params={"target_type": "webhooks"}).json()["items"]
    assert {a["action"] for a in audit} == {"create_webhook", "delete_webhook"}
    assert all(a["target_id"] == str(hook["id"]) for a in audit)
