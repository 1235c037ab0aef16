"""A Python client of the REST API (``/api/v1``) for scripts and automated acceptance tests.

It signs in with an API token (``valverig token create``), queues runs and lots, follows a
run to its end (its Server-Sent Events; polling when the stream fails), and downloads a
run's files. The run's record is the API's own response model
(:class:`valverig.api.schemas.runs.RunPublic`), so the client never keeps a copy of its
fields. Every refusal is an :class:`ApiError` carrying the API's ``[{loc, msg, type}]``
details; 429 and 503 (admission caps, a saturated database pool) are retried with back-off
honouring ``Retry-After``; an unreachable server is a :class:`ServerUnreachable`.
"""

from __future__ import annotations

import contextlib
import email.utils
import json
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx

from ..api.schemas.devices import DeviceDetail, DeviceModelPublic, DevicePublic
from ..api.schemas.jobs import JobListItem, JobPublic
from ..api.schemas.profiles import ProfilePublic, ProfileSummary
from ..api.schemas.runs import LotPublic, LotSummary, RunPublic, RunSummary

TERMINAL = ("finished", "aborted", "cancelled")
RETRY_STATUSES = (429, 503)
DOWNLOADABLE = ("can.blf", "report.pdf")  # the stored files a run serves by their kind
MAX_RETRY_WAIT_S = 60.0  # one Retry-After longer than this is taken as this


class ClientError(Exception):
    """Anything the client could not do."""


class ServerUnreachable(ClientError):  # noqa: N818 - says what happened, as TimeoutError
    """No connection to the server (refused, unknown host, timed out)."""


class WaitTimeout(ClientError):  # noqa: N818
    """The run did not end within the time given; ``run`` is its latest record."""

    def __init__(self, message: str, run: RunPublic) -> None:
        super().__init__(message)
        self.run = run


class ApiError(ClientError):
    """The API refused a request: ``status`` (HTTP) and ``details`` (``[{loc, msg, type}]``)."""

    def __init__(self, status: int, details: list[dict[str, Any]], method: str,
                 path: str) -> None:
        self.status = status
        self.details = details
        self.method = method
        self.path = path
        super().__init__(f"{method} {path}: HTTP {status}: {self.summary()}")

    def summary(self) -> str:
        """The details in one line: ``loc: msg`` for each."""
        parts = []
        for d in self.details:
            loc = ".".join(str(x) for x in d.get("loc", []) if x != "body")
            parts.append(f"{loc}: {d.get('msg', '')}" if loc else str(d.get("msg", "")))
        return "; ".join(parts) or "no detail"


def _details(response: httpx.Response) -> list[dict[str, Any]]:
    try:
        body = response.json()
    except ValueError:
        return [{"loc": [], "msg": response.text[:200] or response.reason_phrase,
                 "type": "http"}]
    detail = body.get("detail") if isinstance(body, dict) else None
    if isinstance(detail, list):
        return [d if isinstance(d, dict) else {"loc": [], "msg": str(d), "type": "http"}
                for d in detail]
    return [{"loc": [], "msg": str(detail if detail is not None else body), "type": "http"}]


def retry_after_s(response: httpx.Response, attempt: int) -> float:
    """How long to wait before trying again: the server's ``Retry-After`` (seconds or an
    HTTP date), else an exponential back-off (0.5 s, 1 s, 2 s, ... at most 30 s)."""
    value = response.headers.get("Retry-After")
    if value:
        try:
            return min(max(float(value), 0.0), MAX_RETRY_WAIT_S)
        except ValueError:
            try:
                when = email.utils.parsedate_to_datetime(value).timestamp()
                return min(max(when - time.time(), 0.0), MAX_RETRY_WAIT_S)
            except (TypeError, ValueError):
                pass
    return min(0.5 * 2 ** attempt, 30.0)


class Client:
    """The REST API of one valverig server, as the holder of ``token``.

    ``server`` is the service's address (``http://host:8000``); the API is under
    ``/api/v1``. ``retries``: how many times a 429/503 or a failed connection is tried
    again. Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, server: str, token: str, *, timeout_s: float = 30.0,
                 retries: int = 5, transport: httpx.BaseTransport | None = None,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.server = server.rstrip("/")
        self.retries = retries
        self._sleep = sleep
        self._http = httpx.Client(base_url=f"{self.server}/api/v1", timeout=timeout_s,
                                  headers={"Authorization": f"Bearer {token}"},
                                  transport=transport)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    # the transport ------------------------------------------------------------------------
    def request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """One request with retries; a 4xx/5xx answer raises :class:`ApiError`."""
        attempt = 0
        while True:
            try:
                r = self._http.request(method, path, **kwargs)
            except (httpx.ConnectError, httpx.ConnectTimeout) as err:
                # the request never reached the server: trying again is safe for any method
                if attempt >= self.retries:
                    raise ServerUnreachable(f"cannot reach {self.server}: {err}") from err
                self._sleep(min(0.5 * 2 ** attempt, 10.0))
                attempt += 1
                continue
            except httpx.TimeoutException as err:
                raise ServerUnreachable(f"{method} {path}: no answer from {self.server} "
                                        f"({type(err).__name__})") from err
            except httpx.TransportError as err:
                raise ServerUnreachable(f"{method} {path}: {err}") from err
            # 429 and 503 refuse before anything is done: a POST is safe to send again
            if r.status_code in RETRY_STATUSES and attempt < self.retries:
                self._sleep(retry_after_s(r, attempt))
                attempt += 1
                continue
            if r.status_code >= 400:
                raise ApiError(r.status_code, _details(r), method, path)
            return r

    def get(self, path: str, **params: Any) -> Any:
        return self.request("GET", path, params={k: v for k, v in params.items()
                                                 if v is not None}).json()

    def post(self, path: str, body: dict[str, Any] | None = None) -> Any:
        return self.request("POST", path, json=body if body is not None else {}).json()

    # resources ------------------------------------------------------------------------------
    def me(self) -> dict[str, Any]:
        return self.get("/auth/me")

    def profiles(self, **filters: Any) -> list[ProfileSummary]:
        return [ProfileSummary.model_validate(x) for x in self.get("/profiles",
                                                                   **filters)["items"]]

    def profile(self, profile_id: int) -> ProfilePublic:
        return ProfilePublic.model_validate(self.get(f"/profiles/{profile_id}"))

    def device_models(self, **filters: Any) -> list[DeviceModelPublic]:
        return [DeviceModelPublic.model_validate(x)
                for x in self.get("/device-models", **filters)["items"]]

    def devices(self, **filters: Any) -> list[DevicePublic]:
        return [DevicePublic.model_validate(x) for x in self.get("/devices", **filters)["items"]]

    def device(self, device_id: int) -> DeviceDetail:
        """A unit, with its runs (its history)."""
        return DeviceDetail.model_validate(self.get(f"/devices/{device_id}"))

    def jobs(self, **filters: Any) -> list[JobListItem]:
        return [JobListItem.model_validate(x) for x in self.get("/jobs", **filters)["items"]]

    def job(self, job_id: int) -> JobPublic:
        return JobPublic.model_validate(self.get(f"/jobs/{job_id}"))

    def run(self, run_id: int) -> RunPublic:
        return RunPublic.model_validate(self.get(f"/runs/{run_id}"))

    def runs(self, **filters: Any) -> list[RunSummary]:
        """The archive's runs (filters as ``GET /runs``: status, verdict, validity, serial,
        lot, job, ...)."""
        return [RunSummary.model_validate(x) for x in self.get("/runs", **filters)["items"]]

    def queue_run(self, job_id: int, *, serial: str | None = None, rig: str | None = None,
                  **options: Any) -> RunPublic:
        """Queue a run of a job (``options``: the API's other fields, e.g. override_sizing);
        ``serial``: the unit under test."""
        body = {k: v for k, v in {"serial": serial, "rig": rig, **options}.items()
                if v is not None}
        return RunPublic.model_validate(self.post(f"/jobs/{job_id}/runs", body))

    def queue_lot(self, job_id: int, serials: list[str], *, rig: str | None = None,
                  name: str | None = None) -> LotPublic:
        """One run per serial, queued in order (all or nothing)."""
        body = {k: v for k, v in {"serials": serials, "rig": rig, "name": name}.items()
                if v is not None}
        return LotPublic.model_validate(self.post(f"/jobs/{job_id}/lots", body))

    def lots(self, **filters: Any) -> list[LotSummary]:
        return [LotSummary.model_validate(x) for x in self.get("/lots", **filters)["items"]]

    def lot(self, lot_id: int) -> LotPublic:
        return LotPublic.model_validate(self.get(f"/lots/{lot_id}"))

    def cancel(self, run_id: int) -> RunPublic:
        return RunPublic.model_validate(self.post(f"/runs/{run_id}/cancel"))

    def sequence_segments(self, profile_id: int, sequence: list[Any]) -> list[dict[str, Any]]:
        """The sequence's segments with their times (the job editor's preview)."""
        return self.post("/jobs/sequence-preview", {"profile_id": profile_id,
                                                    "sequence": sequence})["segments"]

    def run_url(self, run_id: int) -> str:
        """The run's page in the browser."""
        return f"{self.server}/runs/{run_id}"

    # following a run ------------------------------------------------------------------------
    def wait(self, run_id: int, *, timeout_s: float | None = None,
             progress: Callable[[RunPublic, float | None], None] | None = None,
             poll_s: float = 1.0) -> RunPublic:
        """Follow a run until it ends and return its final record. ``progress(run, t_s)``
        is called on each status change and as samples arrive (``t_s``: the newest sample's
        time, None before any). The run's event stream is followed; if it fails, the run
        is polled every ``poll_s``. :class:`WaitTimeout` after ``timeout_s``."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        # the stream failing or ending early is no error: the record decides, polled
        with contextlib.suppress(httpx.HTTPError, ApiError, ValueError):
            self._follow_events(run_id, deadline, progress)
        while True:
            run = self.run(run_id)
            if run.status in TERMINAL:
                if progress is not None:
                    progress(run, None)
                return run
            if deadline is not None and time.monotonic() >= deadline:
                raise WaitTimeout(f"run {run_id} is still {run.status} after "
                                  f"{timeout_s:g} s", run)
            if progress is not None:
                progress(run, None)
            self._sleep(poll_s)

    def _follow_events(self, run_id: int, deadline: float | None,
                       progress: Callable[[RunPublic, float | None], None] | None) -> None:
        """Read the run's SSE stream until its final status event (or the deadline)."""
        read_s = 20.0  # the stream sends a keep-alive after 15 s of silence
        timeout = httpx.Timeout(10.0, read=read_s)
        with self._http.stream("GET", f"/runs/{run_id}/events", timeout=timeout) as r:
            if r.status_code >= 400:
                r.read()
                raise ApiError(r.status_code, _details(r), "GET", f"/runs/{run_id}/events")
            latest: RunPublic | None = None
            for event, data in _sse_events(r.iter_lines()):
                if event == "status":
                    status = json.loads(data)
                    if latest is None or status.get("status") != latest.status:
                        latest = self.run(run_id)
                        if progress is not None:
                            progress(latest, None)
                    if status.get("status") in TERMINAL and status.get("finished_at"):
                        return
                elif event == "samples" and progress is not None and latest is not None:
                    times = json.loads(data).get("channels", {}).get("time_s") or []
                    if times:
                        progress(latest, float(times[-1]))
                if deadline is not None and time.monotonic() >= deadline:
                    return

    # files ----------------------------------------------------------------------------------
    def download(self, run_id: int, directory: str | Path) -> list[Path]:
        """The run's trace (``trace.csv``) and its stored files (``can.blf``,
        ``report.pdf``) into ``directory``; the paths written."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        kinds = {a["kind"] for a in self.get(f"/runs/{run_id}/artifacts")}
        names = ["trace.csv"] + [k for k in DOWNLOADABLE if k in kinds]
        written = []
        for name in names:
            path = out / f"run-{run_id}-{Path(name).name}"
            with self._http.stream("GET", f"/runs/{run_id}/{name}") as r:
                if r.status_code >= 400:
                    r.read()
                    raise ApiError(r.status_code, _details(r), "GET",
                                   f"/runs/{run_id}/{name}")
                with path.open("wb") as f:
                    for chunk in r.iter_bytes():
                        f.write(chunk)
            written.append(path)
        return written


def _sse_events(lines: Iterator[str]) -> Iterator[tuple[str, str]]:
    """(event, data) pairs of a text/event-stream (comments and ids skipped)."""
    event, data = "message", []
    for line in lines:
        if not line:
            if data:
                yield event, "\n".join(data)
            event, data = "message", []
        elif line.startswith(":"):
            continue
        elif line.startswith("event:"):
            event = line[6:].strip()
        elif line.startswith("data:"):
            data.append(line[5:].lstrip())
    if data:
        yield event, "\n".join(data)
