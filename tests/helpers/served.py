"""``valverig serve`` as a real process for tests that need real sockets: the one way the
suite starts a served app (the browser tests' session service, ``serve``'s own tests and the
burst tests all come through here).

    with serve(tmp_path, database_url=url) as app:
        httpx.get(f"{app.api}/health")

The process runs in a session of its own, so stopping it stops its embedded workers too,
whatever the service does with signals.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx

from valverig.worker.supervisor import _pdeathsig

die_with_parent = _pdeathsig()

ADMIN_PASSWORD = "served-admin-password"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Served:
    proc: subprocess.Popen[bytes]
    port: int
    database_url: str
    log_path: Path

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def api(self) -> str:
        return f"{self.base}/api/v1"

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def admin_token(self) -> str:
        r = httpx.post(f"{self.api}/auth/token", timeout=30,
                       data={"username": "admin", "password": ADMIN_PASSWORD})
        r.raise_for_status()
        return r.json()["access_token"]

    def token(self, role: str, name: str | None = None) -> str:
        """A bearer token of a new user of ``role`` (made through the API as the admin)."""
        admin = {"Authorization": f"Bearer {self.admin_token()}"}
        name = name or f"served-{role}"
        r = httpx.post(f"{self.api}/users", headers=admin, timeout=30, json={
            "name": name, "role": role, "password": ADMIN_PASSWORD + "-" + role})
        assert r.status_code == 201, r.text
        r = httpx.post(f"{self.api}/auth/token", timeout=30, data={
            "username": name, "password": ADMIN_PASSWORD + "-" + role})
        r.raise_for_status()
        return r.json()["access_token"]

    def stop(self, timeout: float = 30.0) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=timeout)
        # whatever is left of its session (embedded workers)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5)


def wait_healthy(api: str, proc: subprocess.Popen[bytes], log_path: Path,
                 timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"valverig serve exited with {proc.returncode}:\n"
                                 + log_path.read_text(errors="replace")[-3000:])
        try:
            if httpx.get(f"{api}/health", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError("valverig serve did not come up:\n"
                         + log_path.read_text(errors="replace")[-3000:])


def launch(tmp_path: Path, *, database_url: str | None = None, worker: bool = False,
           pacing: str = "lockstep", env: dict[str, str] | None = None,
           args: tuple[str, ...] = (), port: int | None = None,
           log_name: str | None = None) -> Served:
    """``valverig serve`` started and healthy, for a test that manages its lifetime itself
    (signals it, restarts it on the same ``port``); ``serve`` is the usual way. Its database
    is ``database_url`` (default: a SQLite file in ``tmp_path``), ``--no-worker`` unless
    ``worker``, its log ``tmp_path/<log_name or serve-PORT>.log``."""
    url = database_url or f"sqlite:///{tmp_path / 'served.db'}"
    port = port or free_port()
    full_env = {**os.environ, "VALVERIG_DATABASE_URL": url,
                "VALVERIG_ADMIN_PASSWORD": ADMIN_PASSWORD, "VALVERIG_SIM_PACING": pacing,
                "VALVERIG_SPOOL_DIR": str(tmp_path / "spool"), **(env or {})}
    argv = [sys.executable, "-m", "valverig.cli", "serve", "--port", str(port), *args]
    if not worker:
        argv.append("--no-worker")
    log_path = tmp_path / f"{log_name or f'serve-{port}'}.log"
    with log_path.open("ab") as log:
        # a test run killed before its teardown leaves no service behind (its workers die
        # with it as they do with any serve)
        proc = subprocess.Popen(argv, env=full_env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True, preexec_fn=die_with_parent)
    served = Served(proc, port, url, log_path)
    try:
        wait_healthy(served.api, proc, log_path)
    except BaseException:
        served.stop()
        raise
    return served


@contextlib.contextmanager
def serve(tmp_path: Path, *, database_url: str | None = None, worker: bool = False,
          pacing: str = "lockstep", env: dict[str, str] | None = None,
          args: tuple[str, ...] = ()) -> Iterator[Served]:
    """``valverig serve`` on a free loopback port (``--no-worker`` unless ``worker``), its
    database ``database_url`` (default: a SQLite file in ``tmp_path``), stopped after."""
    served = launch(tmp_path, database_url=database_url, worker=worker, pacing=pacing,
                    env=env, args=args)
    try:
        yield served
    finally:
        served.stop()
