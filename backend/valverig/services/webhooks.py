"""The webhook dispatcher (issue 21): a daemon thread of the service that finds ended runs
and campaigns (:func:`valverig.db.webhooks.scan`) and POSTs each delivery, signed.

Each request carries::

    Content-Type: application/json
    X-Valverig-Event: run.finished
    X-Valverig-Delivery: <delivery id>
    X-Valverig-Timestamp: <unix seconds>
    X-Valverig-Signature: sha256=<hex HMAC-SHA256(secret, "<timestamp>.<body>")>

A receiver recomputes the HMAC over the timestamp, a dot and the raw body, compares in
constant time and refuses an old timestamp (a replay). A 2xx answer delivers; anything else
(an error status, a refused connection, no answer within 10 s) is tried again with
back-off until the delivery expires (an hour by default). Redirects are not followed.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import threading
import time
from collections.abc import Callable
from datetime import datetime

import httpx
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from ..db import webhooks as repo
from ..db.models import Webhook, WebhookDelivery
from ..db.session import transaction
from ..webhook_targets import AllowedHosts, check_url, parse_allowed

log = logging.getLogger("valverig.webhooks")

SEND_TIMEOUT_S = 10.0
HOLD_S = 60.0  # a claimed delivery is nobody else's for this long
PASS_S = 1.0  # how often the dispatcher looks
BATCH = 20


def signature(secret: str, timestamp: int, body: bytes) -> str:
    """The ``X-Valverig-Signature`` of a body sent at ``timestamp``."""
    mac = hmac.new(secret.encode(), f"{timestamp}.".encode() + body, hashlib.sha256)
    return "sha256=" + mac.hexdigest()


def body_of(delivery: WebhookDelivery, sent_at: datetime) -> bytes:
    return json.dumps({"event": delivery.event, "delivery_id": delivery.id,
                       "sent_at": sent_at.isoformat(), "data": delivery.payload},
                      separators=(",", ":"), sort_keys=True).encode()


class Dispatcher:
    """Scans and sends every :data:`PASS_S` until stopped; each pass in its own
    transactions, so a failing database or receiver costs a pass, never the thread."""

    def __init__(self, sessions: sessionmaker[Session], *, allowed_hosts: list[str],
                 retry_first_s: float, retry_for_s: float,
                 clock: Callable[[], datetime], transport: httpx.BaseTransport | None = None
                 ) -> None:
        self.sessions = sessions
        self.allowed: AllowedHosts = parse_allowed(allowed_hosts)
        self.retry_first_s = retry_first_s
        self.retry_for_s = retry_for_s
        self.clock = clock
        self._http = httpx.Client(timeout=SEND_TIMEOUT_S, follow_redirects=False,
                                  transport=transport,
                                  headers={"User-Agent": "valverig-webhooks"})
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> Dispatcher:
        self._thread = threading.Thread(target=self._loop, name="webhook-dispatcher",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=SEND_TIMEOUT_S + 2)
        self._http.close()

    def _loop(self) -> None:
        while not self._stop.wait(PASS_S):
            try:
                self.run_once()
            except Exception as err:  # the database away: the next pass tries again
                log.warning("webhook pass failed: %s: %s", type(err).__name__, err)

    def run_once(self) -> int:
        """One pass: find new events, then send what is due; how many were sent."""
        with self.sessions() as s:  # a read first: no write lock while nobody listens
            if s.scalar(select(Webhook.id).where(Webhook.active.is_(True)).limit(1)) is None:
                return 0
        with transaction(self.sessions) as s:
            repo.scan(s, now=self.clock(), retry_for_s=self.retry_for_s)
        with self.sessions() as s:
            ids = repo.due(s, now=self.clock(), limit=BATCH)
        sent = 0
        for delivery_id in ids:
            if self._stop.is_set():
                break
            sent += self._send_one(delivery_id)
        return sent

    def _send_one(self, delivery_id: int) -> int:
        with transaction(self.sessions) as s:
            got = repo.claim(s, delivery_id, now=self.clock(), hold_s=HOLD_S)
            if got is None:
                return 0
            d, hook = got
            url, secret = hook.url, hook.secret
            now = self.clock()
            body = body_of(d, now)
            event = d.event
        status_code: int | None = None
        error = check_url(url, self.allowed)  # again: the setting or DNS may have changed
        t0 = time.perf_counter()
        if error is None:
            ts = int(now.timestamp())
            try:
                r = self._http.post(url, content=body, headers={
                    "Content-Type": "application/json", "X-Valverig-Event": event,
                    "X-Valverig-Delivery": str(delivery_id),
                    "X-Valverig-Timestamp": str(ts),
                    "X-Valverig-Signature": signature(secret, ts, body)})
                status_code = r.status_code
                if not 200 <= r.status_code < 300:
                    error = f"HTTP {r.status_code}"
            except httpx.HTTPError as err:
                error = f"{type(err).__name__}: {err}"[:500]
        ms = (time.perf_counter() - t0) * 1e3
        with transaction(self.sessions) as s:
            d2 = s.get(WebhookDelivery, delivery_id)
            if d2 is not None:
                repo.record_attempt(s, d2, now=self.clock(), status_code=status_code,
                                    error=error, duration_ms=ms,
                                    retry_first_s=self.retry_first_s)
        if error is not None:
            log.info("webhook delivery %s (%s) to %s: %s", delivery_id, event, url, error)
        return 1
