"""``valverig rig-node``: the simulated rig as a process of its own, speaking only
``rig.dbc`` frames over a python-can interface, as a real rig's I/O node does."""

from __future__ import annotations

import gc
import logging
import signal
import threading
from typing import Annotated, NoReturn

import typer


def _refuse(why: str) -> NoReturn:
    """One line on stderr (never wrapped), exit 2."""
    typer.echo(f"valverig rig-node: {' '.join(why.split())}", err=True)
    raise typer.Exit(2)


def rig_node_cmd(
    rig: Annotated[str, typer.Option(help="the rig this node simulates (a run queued for "
                                     "another rig is refused)")],
    interface: Annotated[str, typer.Option(help="python-can interface: udp_multicast (this "
                                           "machine, no kernel module), socketcan (a vcan "
                                           "or can device), virtual (this process only)")],
    channel: Annotated[str, typer.Option(help="udp_multicast: GROUP[:PORT] (e.g. "
                                         "239.74.163.2:43113); socketcan: vcan0, can0")],
    bitrate: Annotated[int, typer.Option(min=10_000, max=8_000_000, help="CAN bitrate "
                                         "[bit/s] (real CAN interfaces)")] = 1_000_000,
    lockstep: Annotated[bool, typer.Option("--lockstep", help="advance one control period "
                                           "per RigCommand (as fast as the worker goes)")] = (
        False),
    realtime: Annotated[bool, typer.Option("--realtime", help="advance on the wall clock, "
                                           "on absolute deadlines (default)")] = False,
    loss: Annotated[float, typer.Option(min=0.0, max=0.5, help="fault injection: drop this "
                                        "fraction of the frames received and sent")] = 0.0,
    cpu: Annotated[str, typer.Option(help="pin the node to one CPU: auto (lockstep: the CPU "
                                     "a lockstep worker of this rig takes, so that each "
                                     "frame's hand-off stays on one CPU), none, or a CPU "
                                     "number")] = "auto",
) -> None:
    """The simulated rig node (plant and positioner models) behind the rig's CAN protocol.

    It arms for a run when the worker's RigArm frame names one, reading that run's snapshot
    from VALVERIG_DATABASE_URL (the simulated rig's side channel: real I/O needs none); its
    own 300 ms watchdog puts it in the safe state when the worker falls silent. Each
    transition is logged on the console. Stops on SIGTERM or SIGINT."""
    from ..bus.codec import BusConfigError
    from ..bus.factory import open_bus
    from ..bus.simnode import SimulatedRigNode
    from ..config import Settings
    from ..db.session import make_engine
    from ..physics.simulate import warm_up
    from ..worker.node_runs import SnapshotLoader, raise_priority
    from ..worker.process import WorkerConfigError, pin_to_cpu

    if lockstep and realtime:
        _refuse("choose one of --lockstep and --realtime")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: "
                        "%(message)s")
    log = logging.getLogger("valverig.rig-node")
    settings = Settings()
    pacing = "lockstep" if lockstep else "realtime"
    try:
        bus = open_bus(interface, channel, bitrate)
    except BusConfigError as err:
        _refuse(str(err))
    try:
        pinned = pin_to_cpu(cpu if cpu != "auto" or pacing == "lockstep" else "none", rig)
    except WorkerConfigError as err:
        _refuse(str(err))
    if pinned is not None:
        log.info("rig node on CPU %d", pinned)
    engine = make_engine(settings.database_url)
    if raise_priority():
        log.info("scheduling priority raised")
    warm_up()  # compiled before the first arming: the first sample is not late
    # the start-up heap to the permanent generation, and the young one collected seldom: a
    # period's frames are short-lived objects freed by their reference counts (collecting
    # every 700 allocations cost a lockstep run 8 % of its time)
    gc.collect()
    gc.freeze()
    gc.set_threshold(50_000, *gc.get_threshold()[1:])
    node = SimulatedRigNode(bus=bus, pacing=pacing, name=rig,
                            loader=SnapshotLoader(engine, rig), transport_loss=loss)
    stop = threading.Event()

    def _stop(_sig: int, _frm: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    node.start()
    log.info("rig node %s on %s %s, %s%s", rig, interface, channel, pacing,
             f", dropping {loss:.1%} of frames" if loss else "")
    try:
        while not stop.wait(0.5):
            if not node.alive:
                log.error("the node's loop stopped")
                raise typer.Exit(1)
    finally:
        node.stop()
        engine.dispose()
        log.info("rig node %s stopped", rig)


def register(app: typer.Typer) -> None:
    app.command("rig-node")(rig_node_cmd)
