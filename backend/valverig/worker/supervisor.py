"""The embedded workers of ``valverig serve``: child processes (not threads of the web
server), each restarted if it dies, stopped cleanly: the simulated rig ``sim-1`` as a real
rig is one (a ``valverig rig-node`` process and the worker process that drives it, sharing
nothing but CAN frames on a udp_multicast group of this host, :func:`embedded_channel`), and
one compute worker for campaigns. Each raises its own scheduling priority where the OS
allows (a browser or the web service on the same machine must not starve a control loop).

A child dies with its parent: it is started with ``PR_SET_PDEATHSIG`` = SIGTERM (Linux), so a
``serve`` killed with SIGKILL (no ``finally`` runs) still stops its workers the clean way
(each aborts its run into the safe state and releases its rig), instead of leaving them
running under init, holding the rig's lease.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import hashlib
import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable

log = logging.getLogger(__name__)


def embedded_channel(database_url: str, rig: str) -> str:
    """The udp_multicast group and port of an embedded simulated rig: derived from the
    database and the rig's name, so a restarted ``serve`` finds its rig again and two
    services on one host (two labs, parallel tests) never share a bus."""
    h = hashlib.sha256(f"{database_url}\0{rig}".encode()).digest()
    return f"239.74.{1 + h[0] % 250}.{1 + h[1] % 250}:{20000 + int.from_bytes(h[2:4]) % 40000}"
RESTART_BACKOFF_S = (1.0, 2.0, 5.0, 10.0, 30.0)
# how long a worker has to end its run cleanly (abort, depressurise, store the trace and the
# CAN log, release the rig) before it is killed; its warm-up (compiling the model) may take
# a few seconds of that too
STOP_TIMEOUT_S = 20.0
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _pdeathsig() -> Callable[[], None] | None:
    """A ``preexec_fn`` that asks the kernel to send the child SIGTERM when its parent dies,
    or None where there is no ``prctl`` (not Linux). The C function is looked up here, in the
    parent: between fork and exec the child should do as little as it can."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.restype = ctypes.c_int
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong,
                      ctypes.c_ulong]

    def die_with_parent() -> None:
        prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)  # failure: merely not set

    return die_with_parent


class WorkerSupervisor:
    def __init__(self, args: list[str], *, env: dict[str, str] | None = None) -> None:
        self.args = args
        self.env = env
        self.proc: subprocess.Popen[bytes] | None = None
        self.restarts = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()  # a restart never races a stop
        self._thread = threading.Thread(target=self._run, name="worker-supervisor", daemon=True)
        self._preexec = _pdeathsig()

    @classmethod
    def simulated(cls, rig: str = "sim-1", pacing: str = "realtime") -> WorkerSupervisor:
        """A worker with the simulated rig in its own process (``--simulated``)."""
        return cls([sys.executable, "-m", "valverig.cli", "worker", "--rig", rig,
                    "--simulated", f"--{pacing}"])

    @classmethod
    def rig_node(cls, rig: str, channel: str, pacing: str = "realtime") -> WorkerSupervisor:
        """The simulated rig's node as a process of its own on the udp_multicast ``channel``."""
        return cls([sys.executable, "-m", "valverig.cli", "rig-node", "--rig", rig,
                    "--interface", "udp_multicast", "--channel", channel, f"--{pacing}"])

    @classmethod
    def node_worker(cls, rig: str, channel: str, pacing: str = "realtime"
                    ) -> WorkerSupervisor:
        """The worker of a rig node on ``channel``: frames only, as with real I/O."""
        return cls([sys.executable, "-m", "valverig.cli", "worker", "--rig", rig,
                    "--interface", "udp_multicast", "--channel", channel, f"--{pacing}"])

    @classmethod
    def compute(cls) -> WorkerSupervisor:
        """The compute worker for robustness campaigns (VALVERIG_DASK_SCHEDULER applies)."""
        return cls([sys.executable, "-m", "valverig.cli", "worker", "--campaigns"])

    def start(self) -> WorkerSupervisor:
        self._thread.start()
        return self

    @property
    def pid(self) -> int | None:
        p = self.proc
        return p.pid if p is not None else None

    def _spawn(self) -> None:
        with self._lock:
            if self._stop.is_set():
                return
            # PR_SET_PDEATHSIG fires when the thread that forked the child ends: this
            # supervisor thread, which lives as long as the service (or until stop())
            self.proc = subprocess.Popen(self.args, env=self.env or os.environ.copy(),
                                         preexec_fn=self._preexec)
        log.info("embedded worker started (pid %s): %s", self.proc.pid, " ".join(self.args[3:]))

    def _run(self) -> None:
        self._spawn()
        while not self._stop.is_set():
            p = self.proc
            code = p.poll() if p is not None else None
            if p is None or code is None:
                self._stop.wait(0.5)
                continue
            wait = RESTART_BACKOFF_S[min(self.restarts, len(RESTART_BACKOFF_S) - 1)]
            log.warning("embedded worker exited with %s; restarting in %.0f s", code, wait)
            if self._stop.wait(wait):
                break
            self.restarts += 1
            self._spawn()
        # this thread forked the child: ending before it would send it PR_SET_PDEATHSIG's
        # SIGTERM on top of stop()'s. Wait for it (stop() kills it if it does not end)
        p = self.proc
        if p is not None:
            p.wait()

    def terminate(self) -> None:
        """Ask the worker to stop (SIGTERM: it aborts a running run into the safe state and
        releases its rig) and restart it no more; :meth:`stop` waits for it."""
        with self._lock:
            self._stop.set()
            p = self.proc
            if p is not None and p.poll() is None:
                p.terminate()

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> int | None:
        """:meth:`terminate`, then wait for the worker; SIGKILL if it does not exit in time.
        Returns its exit code (None if it never started)."""
        self.terminate()
        p = self.proc
        code = None
        if p is not None:
            try:
                code = p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                log.error("embedded worker (pid %s) did not stop in %.0f s: killed", p.pid,
                          timeout)
                p.kill()
                code = p.wait(timeout=5.0)
        self._thread.join(timeout=5.0)
        return code
