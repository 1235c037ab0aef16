"""The rig's interlock state on screen (issue 19, item 3): the worker writes the latest
RigStatus frame it received to the rig with its heartbeat; the API shows it as
``io_status``; it is cleared when the worker leaves (nobody watches the rig then)."""

from __future__ import annotations

import threading

import pytest

from helpers.waiting import wait_for
from valverig.worker.process import Worker, WorkerOptions

pytestmark = pytest.mark.parametrize("db_kind", ["sqlite"], indirect=True)




def test_the_rigs_status_frame_is_shown_live_and_cleared_when_its_worker_leaves(client, db):
    assert client.get("/api/v1/rigs/sim-1").json()["io_status"] is None
    w = Worker(WorkerOptions(rig="sim-1", database_url=db.url, pacing="realtime", cpu="none"))
    w.open()
    t = threading.Thread(target=w.serve_forever, daemon=True)
    t.start()
    try:
        st = wait_for(lambda: client.get("/api/v1/rigs/sim-1").json()["io_status"], 30,
                   "the first status")
        assert st["estop"] is False and st["mode"] in ("run", "safe", "depressurise")
        assert st["at"].endswith("+00:00")
        w.node.faults.estop = True  # somebody presses the e-stop
        st = wait_for(lambda: (s := client.get("/api/v1/rigs/sim-1").json()["io_status"])
                   and s["estop"] and s, 15, "the e-stop on screen")
        assert st["estop"] is True
    finally:
        w.stop.set()
        t.join(timeout=30)
    assert client.get("/api/v1/rigs/sim-1").json()["io_status"] is None
