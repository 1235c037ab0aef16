"""Bad input at scale: schemathesis generates requests from the service's own OpenAPI schema
(valid and invalid ones) and sends them in-process (ASGI) as an admin, on SQLite and on
PostgreSQL. No request may get a 5xx, and every answer must match the schema (body and
content type) where the schema documents its status code.

Bounded: each database gets ``FUZZ_SECONDS`` (35 s) of the examples, coverage and fuzzing phases
(schemathesis' ``max-time``; the stateful phase is off). The SSE endpoint (``/events``, a
stream that stays open while the run is queued) is left out; its own tests cover it.
"""

from __future__ import annotations

import collections
import os
from dataclasses import dataclass, field
from typing import Any

import schemathesis
from schemathesis.config import SchemathesisConfig
from schemathesis.engine import Status, events
from sqlalchemy import select

# per database; VALVERIG_FUZZ_SECONDS=600 for a longer hunt
FUZZ_SECONDS = int(os.environ.get("VALVERIG_FUZZ_SECONDS", "35"))
CONFIG = """
max-time = {seconds}
suppress-health-check = ["all"]
headers = {{ Authorization = "Bearer {token}" }}
[generation]
mode = "all"
max-examples = 6
[phases.stateful]
enabled = false
[checks]
enabled = false
not_a_server_error.enabled = true
response_schema_conformance.enabled = true
content_type_conformance.enabled = true
"""


@dataclass
class FuzzReport:
    failures: list[str] = field(default_factory=list)
    statuses: collections.Counter[int] = field(default_factory=collections.Counter)
    operations: set[str] = field(default_factory=set)

    def add(self, ev: events.ScenarioFinished) -> None:
        rec = ev.recorder
        self.operations.add(rec.label)
        for inter in rec.interactions.values():
            if inter.response is not None:
                self.statuses[inter.response.status_code] += 1
        if ev.status not in (Status.FAILURE, Status.ERROR):
            return
        for case_id, checks in rec.checks.items():
            for check in checks:
                if check.status != Status.FAILURE:
                    continue
                inter = rec.interactions.get(case_id)
                resp = inter.response if inter is not None else None
                title = check.failure_info.failure.title if check.failure_info else check.name
                self.failures.append(
                    f"{rec.label}: {title} ({check.name}) -> "
                    f"{resp.status_code if resp else '-'} "
                    f"{(resp.content[:200] if resp else b'')!r}")


def _own_credentials(db, token: str) -> tuple[int, int]:
    """The fuzzing admin's user id and token id."""
    from valverig.auth.credentials import digest
    from valverig.db.models import ApiToken

    with db.sessionmaker() as s:
        row = s.scalars(select(ApiToken).where(ApiToken.token_hash == digest(token))).one()
        return row.user_id, row.id


def test_schemathesis_finds_no_server_error_and_no_schema_violation(app, db, api_tokens):
    token = api_tokens["admin"]
    own_user, own_token = _own_credentials(db, token)
    cfg = SchemathesisConfig.from_str(CONFIG.format(seconds=FUZZ_SECONDS, token=token))
    schema = schemathesis.openapi.from_asgi("/openapi.json", app, config=cfg)
    schema = schema.exclude(path_regex=r"/events$")

    def before_call(_ctx: Any, case: Any, **_kwargs: Any) -> None:
        # the fuzzer must not sign itself out: revoking its own token or disabling (or
        # demoting, or re-passwording) its own user would turn the rest of the run into 401s
        params = case.path_parameters or {}
        if case.method == "DELETE" and str(params.get("token_id")) == str(own_token):
            params["token_id"] = own_token + 10_000
        if case.method == "PATCH" and str(params.get("user_id")) == str(own_user):
            params["user_id"] = own_user + 10_000

    report = FuzzReport()
    finished = None
    # before_call is a global hook only (it sees every phase's cases): registered for this run
    schemathesis.hook(before_call)
    try:
        for ev in schemathesis.engine.from_schema(schema).execute():
            if isinstance(ev, events.ScenarioFinished):
                report.add(ev)
            elif isinstance(ev, events.NonFatalError):
                report.failures.append(f"{ev.label}: {ev.info.title}: {ev.value!r}"[:300])
            elif isinstance(ev, events.FatalError):
                raise ev.exception
            elif isinstance(ev, events.EngineFinished):
                finished = ev
    finally:
        schemathesis.hooks.unregister(before_call)
    assert finished is not None
    unique = sorted(set(report.failures))
    assert not unique, f"{len(report.failures)} failures:\n" + "\n".join(unique[:30])
    total = sum(report.statuses.values())
    # it exercised the handlers: nearly every request was authenticated and got past the guard
    # (about 1,500 requests in the time on an idle machine; a third of that on a busy one)
    assert total > 400, report.statuses
    assert report.statuses[401] < 0.05 * total, report.statuses
    assert sum(n for code, n in report.statuses.items() if code < 300) > 100, report.statuses
    assert not [c for c in report.statuses if c >= 500]
    assert len(report.operations) >= 40, sorted(report.operations)


BIG = 2**63  # beyond SQLite's INTEGER and PostgreSQL's bigint alike


def test_what_the_fuzzer_found_stays_fixed(client):
    """Each was a 500 before: an id or offset beyond the database's integer range (SQLite:
    OverflowError, PostgreSQL: integer out of range) and a NUL character in text
    (PostgreSQL cannot store one)."""
    job = client.get("/api/v1/jobs/1").json()
    body = {k: job[k] for k in ("name", "profile_id", "device_id", "strategy", "sequence",
                                "criteria")}
    cases = [
        ("GET", f"/api/v1/devices/{BIG}", {}),
        ("GET", f"/api/v1/runs/{2**31}", {}),
        ("GET", "/api/v1/runs/0", {}),
        ("GET", f"/api/v1/runs/{BIG}/trace.csv", {}),
        ("POST", f"/api/v1/devices/{-BIG}/retire", {"json": {}}),
        ("GET", "/api/v1/runs.csv", {"params": {"device": BIG}}),
        ("GET", "/api/v1/runs", {"params": {"job": -BIG}}),
        ("GET", "/api/v1/audit", {"params": {"offset": BIG}}),
        ("GET", "/api/v1/users", {"params": {"offset": 2**31}}),
        ("POST", "/api/v1/jobs", {"json": {**body, "profile_id": BIG}}),
        ("PUT", "/api/v1/jobs/1", {"json": {**body, "device_id": 2**31}}),
        ("POST", "/api/v1/devices", {"json": {"serial": "NUL\x00", "model": "m"}}),
        ("POST", "/api/v1/profiles", {"json": {"name": "p\x00", "opening": {}, "closing": {}}}),
    ]
    for method, path, kw in cases:
        r = client.request(method, path, **kw)
        assert r.status_code == 422, (method, path, kw, r.status_code, r.text)
        assert r.json()["detail"][0]["msg"], r.text
    # text that reaches the database unvalidated: refused (422), never a 500
    for method, path, kw in [
        ("GET", "/api/v1/rigs/sim%00", {}),
        ("GET", "/api/v1/profiles", {"params": {"name": "a\x00b"}}),
        ("POST", "/api/v1/auth/token", {"data": {"username": "ad\x00min", "password": "x"}}),
        ("POST", "/api/v1/auth/session", {"json": {"username": "ad\x00min", "password": "x"}}),
    ]:
        r = client.request(method, path, **kw)
        assert r.status_code < 500, (method, path, r.status_code, r.text)
        assert r.status_code in (200, 401, 404, 422), (method, path, r.status_code, r.text)
