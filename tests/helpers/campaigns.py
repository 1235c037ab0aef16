"""Small campaigns for the tests (short sequences, few samples) and an in-process compute
worker that runs them to the end."""

from __future__ import annotations

import threading
from typing import Any

# a 15-deg opening ramp: about 1.8 s simulated, ~0.05 s per run
SHORT_SEQUENCE: list[dict[str, Any]] = [{"type": "ramp", "target_deg": 15.0}]
CUSTOM_ROW: dict[str, Any] = {
    "key": "V-pump", "table": "V", "parameter": "rig.pump_flow_l_min", "label": "pump flow",
    "perturbation": "-20 % / +20 %", "extremes": [0.8, 1.2], "distribution": "uniform",
    "low": 0.8, "high": 1.2}


def small_campaign(**extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "name": "small", "strategies": ["pressure_limitation"],
        "perturbations": ["IV-compliance", CUSTOM_ROW], "samples_per_row": 2, "seed": 7,
        "sequence": SHORT_SEQUENCE, "chunk_size": 4}
    body.update(extra)
    return body


def run_workers(url: str, *, n: int = 1, threads: int = 1, executor_factory=None,
                timeout_s: float = 300.0) -> None:
    """``n`` compute workers (threads of this process) until no chunk is left."""
    from valverig.worker.campaigns import CampaignWorker, CampaignWorkerOptions

    workers = []
    for _ in range(n):
        ex = executor_factory() if executor_factory else None
        workers.append(CampaignWorker(CampaignWorkerOptions(database_url=url, threads=threads,
                                                            poll_s=0.05), executor=ex))
    idle = {id(w): 0 for w in workers}

    def stop_when_idle(w) -> None:
        # stop once nothing is left to claim and nothing is in flight
        orig = w.store.claim

        def claim():
            c = orig()
            if c is None and not w.inflight:
                idle[id(w)] += 1
                if idle[id(w)] > 3:
                    w.stop.set()
            return c
        w.store.claim = claim

    threads_ = []
    for w in workers:
        stop_when_idle(w)
        t = threading.Thread(target=w.serve_forever, daemon=True)
        t.start()
        threads_.append(t)
    for t in threads_:
        t.join(timeout_s)
        assert not t.is_alive(), "compute worker did not finish"
