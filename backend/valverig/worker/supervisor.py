"""The embedded workers of ``valverig serve``: child processes (not threads of the web
server), one driving the simulated rig ``sim-1`` and one compute worker for campaigns, each
restarted if it dies, stopped cleanly."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading

log = logging.getLogger(__name__)
RESTART_BACKOFF_S = (1.0, 2.0, 5.0, 10.0, 30.0)


class WorkerSupervisor:
    def __init__(self, args: list[str], *, env: dict[str, str] | None = None) -> None:
        self.args = args
        self.env = env
        self.proc: subprocess.Popen[bytes] | None = None
        self.restarts = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="worker-supervisor", daemon=True)

    @classmethod
    def simulated(cls, rig: str = "sim-1", pacing: str = "realtime") -> WorkerSupervisor:
        return cls([sys.executable, "-m", "valverig.cli", "worker", "--rig", rig,
                    "--simulated", f"--{pacing}"])

    @classmethod
    def compute(cls) -> WorkerSupervisor:
        """The compute worker for robustness campaigns (VALVERIG_DASK_SCHEDULER applies)."""
        return cls([sys.executable, "-m", "valverig.cli", "worker", "--campaigns"])

    def start(self) -> WorkerSupervisor:
        self._thread.start()
        return self

    def _spawn(self) -> None:
        self.proc = subprocess.Popen(self.args, env=self.env or os.environ.copy())
        log.info("embedded worker started (pid %s): %s", self.proc.pid, " ".join(self.args[3:]))

    def _run(self) -> None:
        self._spawn()
        while not self._stop.is_set():
            assert self.proc is not None
            code = self.proc.poll()
            if code is None:
                self._stop.wait(0.5)
                continue
            wait = RESTART_BACKOFF_S[min(self.restarts, len(RESTART_BACKOFF_S) - 1)]
            log.warning("embedded worker exited with %s; restarting in %.0f s", code, wait)
            if self._stop.wait(wait):
                break
            self.restarts += 1
            self._spawn()

    def stop(self, timeout: float = 10.0) -> None:
        """SIGTERM (the worker aborts a running run into the safe state and releases its
        rig), then SIGKILL if it does not exit in time."""
        self._stop.set()
        p = self.proc
        if p is not None and p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5.0)
        self._thread.join(timeout=2.0)
