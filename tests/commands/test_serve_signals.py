"""`valverig serve` stopped by a signal (issue 14, item 6): SIGTERM (systemd, docker stop,
Kubernetes) and SIGINT stop its embedded workers (their run aborted or finished, the rig safe
and released), then it exits 0; killed with SIGKILL, its workers die with it. Only the serve
process is signalled, never its process group."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from sqlalchemy import create_engine, select

from helpers.served import launch
from helpers.waiting import wait_for
from valverig.db.models import Rig, Run

SHORT = [{"type": "hold", "duration_s": 0.3}]
EXIT_S = 30.0  # serve exits within this of the signal (its workers need a few seconds)


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    """The live processes whose parent is ``pid`` (from /proc/*/stat)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        # pid (comm) state ppid ...: comm may hold spaces and parentheses
        fields = text[text.rindex(")") + 2:].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return text[text.rindex(")") + 2:].split()[0] != "Z"




class Served:
    def __init__(self, tmp_path: Path, pacing: str, name: str) -> None:
        self.app = launch(tmp_path, worker=True, pacing=pacing, log_name=name)
        self.proc, self.db_url, self.log = self.app.proc, self.app.database_url, self.app.log_path
        self.base = self.app.api
        self.c = httpx.Client(base_url=self.base, timeout=10,
                              headers={"Authorization": f"Bearer {self.app.admin_token()}"})

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-3000:]

    def workers(self) -> list[int]:
        """The embedded workers' pids (the rig node, its worker, the compute worker), once
        the rig worker holds the rig."""
        def ready():
            kids = _children(self.proc.pid)
            rig = self.c.get("/rigs/sim-1").json()
            return kids if len(kids) == 3 and rig["status"] != "offline" else None
        return wait_for(ready, 90, f"the embedded workers ({self.tail()})")

    def queue(self, sequence: list[dict] | None = None) -> int:
        job = 1
        if sequence is not None:
            base = self.c.get("/jobs/1").json()
            body = {k: base[k] for k in ("profile_id", "device_id", "strategy")}
            r = self.c.post("/jobs", json={**body, "name": "short", "sequence": sequence})
            assert r.status_code == 201, r.text
            job = r.json()["id"]
        r = self.c.post(f"/jobs/{job}/runs", json={})
        assert r.status_code == 202, r.text
        return r.json()["id"]

    def stop(self, sig: int) -> int:
        """Signal serve alone; its exit code."""
        os.kill(self.proc.pid, sig)
        try:
            return self.proc.wait(timeout=EXIT_S)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"serve still up {EXIT_S:.0f} s after {sig!r}:\n"
                                 f"{self.tail()}") from None

    def close(self) -> None:
        self.c.close()
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


@pytest.fixture
def serve(tmp_path):
    started: list[Served] = []

    def start(pacing: str = "lockstep") -> Served:
        s = Served(tmp_path, pacing, f"serve-{len(started)}")
        started.append(s)
        return s

    yield start
    for s in started:
        pids = _children(s.proc.pid) if s.proc.poll() is None else []
        s.close()
        for pid in pids:  # never leave a worker behind, whatever the test did
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def _rig_and_run(db_url: str, run_id: int) -> tuple[Rig, Run]:
    engine = create_engine(db_url)
    try:
        with engine.connect() as c:
            rig = c.execute(select(Rig).where(Rig.name == "sim-1")).one()
            run = c.execute(select(Run).where(Run.id == run_id)).one()
        return rig, run
    finally:
        engine.dispose()


def test_sigterm_with_a_run_in_progress_stops_the_workers_and_exits_0(serve):
    first = serve("realtime")  # the demo job's 25 s stroke, paced by the wall clock
    workers = first.workers()
    run_id = first.queue()
    wait_for(lambda: first.c.get(f"/runs/{run_id}").json()["status"] == "running", 60,
          "the run to start")
    time.sleep(1.0)  # well inside the run
    assert first.stop(signal.SIGTERM) == 0, first.tail()
    assert not [p for p in workers if _alive(p)], "a worker outlived serve"
    rig, run = _rig_and_run(first.db_url, run_id)
    assert run.status in ("aborted", "finished"), (run.status, run.abort_reason)
    if run.status == "aborted":
        assert "worker stopped" in run.abort_reason
    assert (rig.worker_id, rig.current_run_id) == (None, None)  # released, not left leased
    # a new serve on the same database starts its worker at once and takes the rig
    second = serve("lockstep")
    new_workers = second.workers()
    rig_row = second.c.get("/rigs/sim-1").json()
    assert rig_row["current_run_id"] is None
    run_id = second.queue(SHORT)
    done = wait_for(lambda: (r if (r := second.c.get(f"/runs/{run_id}").json())["status"] in
                          ("finished", "aborted", "cancelled") else None), 60, "the next run")
    assert done["status"] == "finished", done["abort_reason"]
    # SIGINT stops it the same way
    assert second.stop(signal.SIGINT) == 0, second.tail()
    assert not [p for p in new_workers if _alive(p)]
    rig, _ = _rig_and_run(second.db_url, run_id)
    assert rig.worker_id is None


def test_a_sigkilled_serve_takes_its_workers_with_it(serve):
    s = serve("lockstep")
    workers = s.workers()
    s.proc.send_signal(signal.SIGKILL)  # no finally runs in serve
    s.proc.wait(timeout=10)
    # PR_SET_PDEATHSIG: each worker gets SIGTERM and stops the clean way
    wait_for(lambda: not [p for p in workers if _alive(p)], EXIT_S, "the orphaned workers to exit")
    engine = create_engine(s.db_url)
    try:
        with engine.connect() as c:
            rig = c.execute(select(Rig).where(Rig.name == "sim-1")).one()
    finally:
        engine.dispose()
    assert rig.worker_id is None  # released by the worker itself, not left to expire


def test_a_workers_stop_handler_ignores_the_signals_after_the_first():
    # a second SIGTERM inside Event.set re-entered the handler, which then waited forever
    # for the lock the first held (the compute worker hung on stop); now it is ignored
    code = ("import os, signal, threading\n"
            "from valverig.worker.process import stop_on_signals\n"
            "a, b = threading.Event(), threading.Event()\n"
            "stop_on_signals(a, b)\n"
            "os.kill(os.getpid(), signal.SIGTERM)\n"
            "assert a.is_set() and b.is_set()\n"
            "assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN\n"
            "assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN\n"
            "os.kill(os.getpid(), signal.SIGTERM)\n"
            "os.kill(os.getpid(), signal.SIGINT)\n"
            "print('survived')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "survived", out.stderr
