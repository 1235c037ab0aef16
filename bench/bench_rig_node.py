"""The rig as its own node (issue 15): a nominal job through the worker, udp_multicast and a
``valverig rig-node`` process in lockstep (goal: at least 8x real time on this 2-core
machine), beside the in-process path (worker and node threads on the virtual bus), with the
cost per control period and where it goes:

- compute: the offline simulator's own cost per period (plant, controller, sensors);
- transport: a round trip of one command and its two measurement frames between two
  processes on the loopback multicast bus, with no work at either end;
- the rest: framing (cantools), the worker's loop, its trace writer and the bus threads.

Loopback only; bounded in time.

    .venv/bin/python bench/bench_rig_node.py
"""

from __future__ import annotations

import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time

from _common import multicast_channel, seeded_sqlite, write
from valverig.db.models import Run
from valverig.db.session import transaction
from valverig.services import run_queue as runs_svc
from valverig.worker.process import Worker, WorkerOptions


def _run_job(url: str, sm, opts: WorkerOptions) -> tuple[float, float, int]:
    """Queue the demo job, run it on a worker built from ``opts``; (loop wall s, sequence s,
    periods)."""
    with transaction(sm) as s:
        run_id = runs_svc.queue(s, job_id=1, rig_name="sim-1", control_rate_hz=500.0).id
    w = Worker(opts)
    w.open()
    t0 = time.perf_counter()
    w.serve_forever()
    wall = time.perf_counter() - t0
    from valverig.db import rundata

    with sm() as s:
        run = s.get(Run, run_id)
        assert run.status == "finished", run.abort_reason
        duration = run.snapshot["sequence"]["duration_s"]
        periods = rundata.trace_info(s, run_id).samples
    return wall, duration, periods


def in_process(tmp: str) -> dict:
    url, sm = seeded_sqlite(os.path.join(tmp, "inproc.db"))
    wall, duration, periods = _run_job(url, sm, WorkerOptions(
        rig="sim-1", database_url=url, pacing="lockstep", max_runs=1, cpu="auto"))
    return {"wall_s": wall, "duration_s": duration, "periods": periods}


def node_process(tmp: str) -> dict:
    url, sm = seeded_sqlite(os.path.join(tmp, "node.db"))
    channel = multicast_channel()
    env = {**os.environ, "VALVERIG_DATABASE_URL": url}
    node = subprocess.Popen([sys.executable, "-m", "valverig.cli", "rig-node", "--rig",
                             "sim-1", "--interface", "udp_multicast", "--channel", channel,
                             "--lockstep"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        time.sleep(3.0)  # the node's start-up (imports, compiled model) is not the run's
        wall, duration, periods = _run_job(url, sm, WorkerOptions(
            rig="sim-1", database_url=url, simulated=False, interface="udp_multicast",
            channel=channel, pacing="lockstep", max_runs=1, cpu="auto"))
    finally:
        node.terminate()
        node.wait(timeout=20)
    return {"wall_s": wall, "duration_s": duration, "periods": periods}


def offline_per_period() -> float:
    from valverig.physics import RunSpec, simulate
    from valverig.physics.simulate import warm_up

    warm_up()
    spec = RunSpec()
    simulate(spec)
    t = time.perf_counter()
    res = simulate(spec)
    return (time.perf_counter() - t) / len(res.trace["time_s"])


def _echo(channel: str, ready) -> None:
    import can

    from valverig.bus.factory import open_bus

    bus = open_bus("udp_multicast", channel)
    ready.set()
    while True:
        m = bus.recv(2.0)
        if m is None or m.arbitration_id == 0x7FF:
            break
        bus.send(can.Message(arbitration_id=0x180, data=m.data, is_extended_id=False))
        bus.send(can.Message(arbitration_id=0x181, data=m.data, is_extended_id=False))
    bus.shutdown()


def round_trip(n: int = 5000) -> float:
    import can

    from valverig.bus.factory import open_bus

    channel = multicast_channel()
    ready = mp.Event()
    p = mp.Process(target=_echo, args=(channel, ready))
    p.start()
    ready.wait(30)
    bus = open_bus("udp_multicast", channel)
    time.sleep(0.2)
    t = time.perf_counter()
    done = 0
    for i in range(n):
        bus.send(can.Message(arbitration_id=0x100, data=bytes([i & 255] * 8),
                             is_extended_id=False))
        got = 0
        while got < 2:
            m = bus.recv(0.5)
            if m is None:
                break
            got += 1
        done += got == 2
    dt = (time.perf_counter() - t) / n
    bus.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
    p.join(10)
    bus.shutdown()
    assert done > 0.99 * n
    return dt


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        inproc = in_process(tmp)
        node = node_process(tmp)
    compute = offline_per_period()
    rtt = round_trip()
    x_in = inproc["duration_s"] / inproc["wall_s"]
    x_node = node["duration_s"] / node["wall_s"]
    per_node = node["wall_s"] / node["periods"]
    per_in = inproc["wall_s"] / inproc["periods"]
    rows = [
        {"figure": "nominal job through worker, udp_multicast and the rig-node process, "
                   "lockstep", "value": f"{node['wall_s']:.2f} s for {node['duration_s']:.2f} s "
                                        f"= {x_node:.1f}x real time",
         "goal": ">= 8x", "met": x_node >= 8.0},
        {"figure": "the same job in-process (worker and node threads, virtual bus)",
         "value": f"{inproc['wall_s']:.2f} s = {x_in:.1f}x real time",
         "goal": "reported (>= 10x stretch)", "met": True},
        {"figure": "cost per control period through the node process: compute / transport "
                   "round trip / the rest",
         "value": f"{per_node * 1e6:.0f} us = {compute * 1e6:.0f} / {rtt * 1e6:.0f} / "
                  f"{max(0.0, per_node - compute - rtt) * 1e6:.0f} us (in-process "
                  f"{per_in * 1e6:.0f} us)",
         "goal": "reported", "met": True},
    ]
    write("rig_node", rows)


if __name__ == "__main__":
    main()
