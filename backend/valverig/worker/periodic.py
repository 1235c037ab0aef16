"""A daemon thread doing one pass of some work every ``interval_s`` until stopped: the
shape of the reaper and the CAN-log sweeper. A failed pass (the database away, a file that
cannot be read) is logged and the next one tried: the thread never dies of its work."""

from __future__ import annotations

import logging
import threading
from typing import Self

log = logging.getLogger("valverig.worker")


class Periodic:
    """Subclasses implement :meth:`run_pass`; ``at_once``: the first pass on :meth:`start`
    (else after one interval)."""

    what = "periodic pass"  # named in the log line of a failed pass

    def __init__(self, interval_s: float, *, name: str, at_once: bool) -> None:
        if not interval_s > 0:
            raise ValueError(f"interval_s must be positive, got {interval_s}")
        self.interval_s = float(interval_s)
        self.passes = 0
        self._at_once = at_once
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def run_pass(self) -> None:
        raise NotImplementedError

    def start(self) -> Self:
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        if not self._at_once and self._stop.wait(self.interval_s):
            return
        while not self._stop.is_set():
            try:
                self.run_pass()
            except Exception as err:  # this thread's one catch-all (module doc)
                log.error("%s failed: %s: %s", self.what, type(err).__name__, err)
            self.passes += 1
            self._stop.wait(self.interval_s)
