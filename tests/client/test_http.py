"""valverig.client: retries on 429/503 honouring Retry-After, the API's details on an
ApiError, an unreachable server, and following a run's event stream (httpx MockTransport)."""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import pytest

from valverig.client import ApiError, Client, ServerUnreachable, WaitTimeout
from valverig.client.http import _sse_events, retry_after_s

RUN = json.loads((Path(__file__).parent / "run.json").read_text())


def _client(handler, **kw) -> tuple[Client, list[float]]:
    slept: list[float] = []
    return Client("http://lab:8000", "vr_x", transport=httpx.MockTransport(handler),
                  sleep=slept.append, **kw), slept


def test_429_and_503_are_retried_after_the_servers_retry_after():
    answers = iter([httpx.Response(429, headers={"Retry-After": "3"}, json={"detail": []}),
                    httpx.Response(503, headers={"Retry-After": "1"}, json={"detail": []}),
                    httpx.Response(202, json=RUN)])
    seen = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append((request.method, request.url.path, request.headers["Authorization"],
                     json.loads(request.content)))
        return next(answers)

    c, slept = _client(handler)
    run = c.queue_run(1, serial="SN-1", rig="sim-1")
    assert run.id == RUN["id"]
    assert slept == [3.0, 1.0]
    assert seen[0] == ("POST", "/api/v1/jobs/1/runs", "Bearer vr_x",
                       {"serial": "SN-1", "rig": "sim-1"})


def test_retries_end_with_the_refusal_and_back_off_without_retry_after():
    c, slept = _client(lambda r: httpx.Response(503, json={"detail": [
        {"loc": [], "msg": "database busy", "type": "busy"}]}), retries=3)
    with pytest.raises(ApiError) as err:
        c.run(5)
    assert err.value.status == 503 and slept == [0.5, 1.0, 2.0]


def test_an_api_error_carries_the_apis_details():
    detail = [{"loc": ["body", "serial"], "msg": "a serial has no control characters",
               "type": "value_error"}]
    c, _ = _client(lambda r: httpx.Response(422, json={"detail": detail}))
    with pytest.raises(ApiError) as err:
        c.queue_run(1, serial="A\x01")
    assert err.value.details == detail
    assert err.value.summary() == "serial: a serial has no control characters"
    assert "HTTP 422" in str(err.value)


def test_an_unreachable_server_is_tried_again_then_reported():
    def handler(request: httpx.Request) -> httpx.Response:
        raise httpx.ConnectError("connection refused", request=request)

    c, slept = _client(handler, retries=2)
    with pytest.raises(ServerUnreachable, match="cannot reach http://lab:8000"):
        c.jobs()
    assert slept == [0.5, 1.0]


@pytest.mark.parametrize(("value", "expected"), [("2", 2.0), ("-1", 0.0), ("9999", 60.0),
                                                 ("soon", 0.5 * 2 ** 2)])
def test_retry_after_in_seconds_bounded(value, expected):
    assert retry_after_s(httpx.Response(429, headers={"Retry-After": value}), 2) == expected


def test_sse_lines_become_events():
    lines = ["retry: 1000", "", "event: status", 'data: {"status": "running"}', "",
             ": keep-alive", "", "event: samples", "id: 3", 'data: {"a":', "data: 1}", ""]
    assert list(_sse_events(iter(lines))) == [("status", '{"status": "running"}'),
                                              ("samples", '{"a":\n1}')]


def _events(*statuses: str) -> str:
    out = ""
    for s in statuses:
        out += f'event: status\ndata: {{"status": "{s}", "finished_at": ' \
               f'{json.dumps("2026-12-25T10:00:00Z" if s == "finished" else None)}}}\n\n'
        if s == "running":
            out += 'event: samples\nid: 1\ndata: {"channels": {"time_s": [0.0, 1.5]}}\n\n'
    return out


def test_wait_follows_the_event_stream_to_the_end():
    reads = []  # the record: running when first read, then finished

    def handler(request: httpx.Request) -> httpx.Response:
        if request.url.path.endswith("/events"):
            return httpx.Response(200, text=_events("running", "finished"),
                                  headers={"content-type": "text/event-stream"})
        reads.append(1)
        return httpx.Response(200, json={**RUN, "status": "running" if len(reads) == 1
                                         else "finished"})

    c, _ = _client(handler)
    seen = []
    run = c.wait(RUN["id"], progress=lambda r, t: seen.append((r.status, t)))
    assert run.status == "finished"
    assert ("running", 1.5) in seen and seen[-1][0] == "finished"


def test_wait_polls_when_the_stream_fails_and_gives_up_at_its_timeout():
    def handler(request: httpx.Request) -> httpx.Response:
        if request.url.path.endswith("/events"):
            return httpx.Response(500, json={"detail": []})
        return httpx.Response(200, json={**RUN, "status": "running"})

    c, _ = _client(handler)
    with pytest.raises(WaitTimeout) as err:
        c.wait(RUN["id"], timeout_s=0.0)
    assert err.value.run.status == "running"
