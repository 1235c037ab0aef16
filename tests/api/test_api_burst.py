"""Issue 14, item 1: no outage from concurrency, with real sockets against ``valverig serve``.

Before: 200 concurrent requests with made-up bearer tokens froze the service for about two
minutes (every thread of the pool waited for a connection held by a refused request that
waited for a thread to close it: ``QueuePool limit of size 20 overflow 20 reached``), and
100-200 SSE clients answered 500 or nothing. Now a burst of 200 bogus-token requests and
one of 150 SSE clients, together, leave a signed-in viewer's ``GET /runs`` answering within
3 s, and nothing answers 5xx.

The run watched is written by this test acting as the rig's worker (the store's real
claim and trace writer), so the streams carry samples while the burst goes on.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections import Counter
from collections.abc import Iterator

import aiohttp
import httpx
import numpy as np
import pytest

from helpers.aio import run_coroutine
from helpers.pg_schema import drop_postgres_schema, make_postgres_schema
from helpers.served import Served, serve

BOGUS = 200
STREAMS = 150
VIEWER_LIMIT_S = 3.0


@pytest.fixture(params=["sqlite", "postgresql"])
def served_db(request, tmp_path) -> Iterator[tuple[Served, str]]:
    schema = None
    url = None
    if request.param == "postgresql":
        url, schema = make_postgres_schema()
    try:
        with serve(tmp_path, database_url=url) as app:
            yield app, request.param
    finally:
        if schema is not None:
            drop_postgres_schema(schema)


class FakeRig(threading.Thread):
    """The rig's worker, as far as the service can tell: claims the queued run of sim-1 and
    writes trace chunks at 10 Hz until told to stop."""

    def __init__(self, database_url: str) -> None:
        super().__init__(daemon=True, name="fake-rig")
        from valverig.db.session import make_engine
        from valverig.worker.store import RunStore

        self.engine = make_engine(database_url)
        self.store = RunStore(self.engine, worker_id="burst-test", lease_s=30)
        self.stop = threading.Event()
        self.claimed = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self.store.register_rig("sim-1")
            claimed = None
            while claimed is None and not self.stop.is_set():
                claimed = self.store.claim_next("sim-1")
                time.sleep(0.05)
            assert claimed is not None
            writer = self.store.trace_writer(claimed.run_id, ["time_s", "torque_nm"],
                                             {"torque_nm": "N·m"})
            self.claimed.set()
            k = 0
            while not self.stop.wait(0.1):
                t = (k * 50 + np.arange(50)) / 500.0
                writer.put({"time_s": t, "torque_nm": 1000 * np.sin(t)})
                k += 1
                if k % 10 == 0:
                    self.store.renew(claimed.run_id)
            writer.close()
            self.store.finish(claimed.run_id, status="aborted", metrics=None,
                              criteria_results=[], verdict=None,
                              abort_reason="test over", loop_stats=None)
        except BaseException as err:  # reported by the test
            self.error = err
            self.claimed.set()
        finally:
            self.engine.dispose()


async def _burst(app: Served, run_id: int, viewer: str) -> dict:
    api = app.api
    bogus: Counter = Counter()
    streams: Counter = Counter()
    samples: list[int] = []
    viewer_s: list[tuple[int, float]] = []
    retry_after_missing = 0
    started = asyncio.Event()

    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=0)) as cs:
        async def one_bogus(i: int) -> None:
            nonlocal retry_after_missing
            await started.wait()
            try:
                async with cs.get(f"{api}/runs/{run_id}",
                                  headers={"Authorization": f"Bearer vr_madeup{i:04d}"},
                                  timeout=aiohttp.ClientTimeout(total=60)) as r:
                    await r.read()
                    bogus[r.status] += 1
                    if r.status in (429, 503) and "Retry-After" not in r.headers:
                        retry_after_missing += 1
            except (aiohttp.ClientError, TimeoutError) as err:
                bogus[type(err).__name__] += 1

        async def one_stream() -> None:
            nonlocal retry_after_missing
            await started.wait()
            n = 0
            try:
                async with cs.get(f"{api}/runs/{run_id}/events",
                                  headers={"Authorization": f"Bearer {viewer}"},
                                  timeout=aiohttp.ClientTimeout(total=60, sock_read=20)) as r:
                    streams[r.status] += 1
                    if r.status != 200:
                        if r.status in (429, 503) and "Retry-After" not in r.headers:
                            retry_after_missing += 1
                        await r.read()
                        return
                    end = time.monotonic() + 4.0
                    while time.monotonic() < end:
                        line = await r.content.readline()
                        if not line:
                            break
                        if line.startswith(b"event: samples"):
                            n += 1
                samples.append(n)
            except (aiohttp.ClientError, TimeoutError) as err:
                streams[type(err).__name__] += 1

        async def signed_in_viewer() -> None:
            await started.wait()
            for _ in range(8):
                t = time.monotonic()
                try:
                    async with cs.get(f"{api}/runs", params={"limit": "20"},
                                      headers={"Authorization": f"Bearer {viewer}"},
                                      timeout=aiohttp.ClientTimeout(total=30)) as r:
                        await r.read()
                        viewer_s.append((r.status, time.monotonic() - t))
                except (aiohttp.ClientError, TimeoutError):
                    viewer_s.append((0, time.monotonic() - t))
                await asyncio.sleep(0.25)

        tasks = [asyncio.create_task(one_bogus(i)) for i in range(BOGUS)]
        tasks += [asyncio.create_task(one_stream()) for _ in range(STREAMS)]
        tasks.append(asyncio.create_task(signed_in_viewer()))
        await asyncio.sleep(0.05)
        started.set()
        await asyncio.gather(*tasks)
    return {"bogus": bogus, "streams": streams, "samples": samples, "viewer": viewer_s,
            "retry_after_missing": retry_after_missing}


def test_a_burst_of_bogus_tokens_and_streams_leaves_the_service_serving(served_db):
    app, _kind = served_db
    admin = {"Authorization": f"Bearer {app.admin_token()}"}
    viewer = app.token("viewer")
    r = httpx.post(f"{app.api}/jobs/1/runs", headers=admin, json={}, timeout=30)
    assert r.status_code == 202, r.text
    run_id = r.json()["id"]
    rig = FakeRig(app.database_url)
    rig.start()
    try:
        assert rig.claimed.wait(30) and rig.error is None, rig.error
        out = run_coroutine(_burst(app, run_id, viewer))
    finally:
        rig.stop.set()
        rig.join(30)
    assert rig.error is None, rig.error
    statuses = {**out["bogus"], **{f"sse {k}": v for k, v in out["streams"].items()}}
    # nothing failed: every answer is a refusal the client can act on, or the data
    assert set(out["bogus"]) <= {401, 429}, statuses
    assert set(out["streams"]) <= {200, 429}, statuses
    assert out["retry_after_missing"] == 0
    assert sum(out["bogus"].values()) == BOGUS and sum(out["streams"].values()) == STREAMS
    # the streams admitted carry the run's samples (about 10 events a second)
    assert out["streams"][200] >= 1 and all(n >= 1 for n in out["samples"]), out["samples"]
    # and the signed-in viewer was served throughout
    assert len(out["viewer"]) == 8
    assert all(status == 200 for status, _ in out["viewer"]), out["viewer"]
    worst = max(s for _, s in out["viewer"])
    assert worst < VIEWER_LIMIT_S, out["viewer"]
    # the service is still healthy afterwards
    assert httpx.get(f"{app.api}/health", timeout=10).status_code == 200
    log = app.log()
    assert "QueuePool limit" not in log and "Traceback" not in log, log[-3000:]


def test_per_address_caps_refuse_with_retry_after_and_spare_known_credentials(tmp_path):
    """Small caps (documented settings): streams beyond VALVERIG_MAX_SSE_PER_ADDRESS and
    unchecked credentials beyond VALVERIG_MAX_UNAUTHENTICATED_PER_ADDRESS get 429 with
    Retry-After; a credential the service accepted before is not counted, so its owner is
    served during a flood of made-up tokens from the same address."""
    env = {"VALVERIG_MAX_SSE_PER_ADDRESS": "3", "VALVERIG_MAX_UNAUTHENTICATED_PER_ADDRESS": "2"}
    with serve(tmp_path, env=env) as app:
        admin_token = app.admin_token()
        admin = {"Authorization": f"Bearer {admin_token}"}
        r = httpx.post(f"{app.api}/jobs/1/runs", headers=admin, json={}, timeout=30)
        assert r.status_code == 202, r.text
        run_id = r.json()["id"]
        assert httpx.get(f"{app.api}/runs", headers=admin, timeout=10).status_code == 200

        async def scenario() -> tuple[list[int], Counter, list[int], int]:
            async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=0)) as cs:
                opened = []
                statuses = []
                for _ in range(5):
                    resp = await cs.get(f"{app.api}/runs/{run_id}/events", headers=admin)
                    statuses.append(resp.status)
                    if resp.status == 429:
                        assert int(resp.headers["Retry-After"]) >= 1
                        body = await resp.json()
                        assert body["detail"][0]["type"] == "too_many_requests"
                        assert "VALVERIG_MAX_SSE_PER_ADDRESS" in body["detail"][0]["msg"]
                    else:
                        opened.append(resp)
                # a closed stream gives its slot back
                opened[0].close()
                await asyncio.sleep(0.5)
                again = await cs.get(f"{app.api}/runs/{run_id}/events", headers=admin)
                reopened = again.status
                again.close()
                for resp in opened[1:]:
                    resp.close()

                bogus: Counter = Counter()
                known: list[int] = []

                async def one_bogus(i: int) -> None:
                    async with cs.get(f"{app.api}/runs/{run_id}",
                                      headers={"Authorization": f"Bearer vr_x{i}"}) as resp:
                        bogus[resp.status] += 1

                async def one_known() -> None:
                    for _ in range(10):
                        async with cs.get(f"{app.api}/runs/{run_id}", headers=admin) as resp:
                            known.append(resp.status)

                await asyncio.gather(*[one_bogus(i) for i in range(100)], one_known())
                return statuses, bogus, known, reopened

        statuses, bogus, known, reopened = run_coroutine(scenario())
        assert statuses == [200, 200, 200, 429, 429]
        assert reopened == 200
        assert set(bogus) <= {401, 429} and bogus[429] >= 1, bogus
        assert known == [200] * 10
