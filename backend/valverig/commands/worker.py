"""``valverig worker`` (one control worker per rig) and ``valverig bus check``."""

from __future__ import annotations

import logging
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

err_console = Console(stderr=True)
bus_app = typer.Typer(help="The rig's CAN protocol.", no_args_is_help=True)


def worker_cmd(
    rig: Annotated[str | None, typer.Option(help="the rig this worker drives")] = None,
    simulated: Annotated[bool, typer.Option("--simulated", help="the simulated rig node "
                                            "(default unless --interface is given)")] = False,
    interface: Annotated[str | None, typer.Option(help="python-can interface: socketcan, "
                                                  "pcan, kvaser, ..., or udp_multicast (a "
                                                  "`valverig rig-node` on this machine)")] = (
        None),
    channel: Annotated[str | None, typer.Option(help="CAN channel: can0, vcan0, or for "
                                                "udp_multicast GROUP[:PORT]")] = None,
    bitrate: Annotated[int, typer.Option(help="CAN bitrate [bit/s]")] = 1_000_000,
    lockstep: Annotated[bool, typer.Option("--lockstep", help="a simulated rig (in this "
                                           "process or a rig-node): one control period per "
                                           "command frame, as fast as possible")] = (False),
    realtime: Annotated[bool, typer.Option("--realtime", help="paced by the wall clock")] = (
        False),
    campaigns: Annotated[bool, typer.Option("--campaigns", help="a compute worker, bound to "
                                            "no rig, that takes only campaign chunks (on "
                                            "VALVERIG_DASK_SCHEDULER if set)")] = False,
    threads: Annotated[int | None, typer.Option(min=1, max=256, help="--campaigns without "
                                                "Dask: chunks computed at once (default: one "
                                                "per core)")] = None,
    max_chunks: Annotated[int | None, typer.Option(min=1, help="--campaigns: exit after "
                                                   "this many chunks")] = None,
    lease_s: Annotated[float, typer.Option(min=2.0, max=300.0, help="lease duration")] = 10.0,
    max_runs: Annotated[int | None, typer.Option(min=1, help="exit after this many runs")] = (
        None),
    cpu: Annotated[str, typer.Option(help="pin a rig worker's threads to one CPU: auto (a "
                                     "lockstep worker, on a CPU chosen from the rig's name), "
                                     "none, or a CPU number")] = "auto",
) -> None:
    """One control worker bound to one rig, or (``--campaigns``) one compute worker
    (DESIGN.md sec. 3)."""
    from ..config import Settings
    from ..worker.process import WorkerConfigError, WorkerOptions, run_worker
    from ..worker.store import RigBusyError, UnknownRigError

    if campaigns:
        if rig is not None or simulated or interface or lockstep or realtime:
            err_console.print("[bold red]error:[/] --campaigns is bound to no rig: it takes "
                              "none of --rig, --simulated, --interface, --lockstep, --realtime")
            raise typer.Exit(2)
        _campaign_worker(lease_s=lease_s, threads=threads, max_chunks=max_chunks)
        return
    if rig is None:
        err_console.print("[bold red]error:[/] --rig NAME is required")
        raise typer.Exit(2)
    if lockstep and realtime:
        err_console.print("[bold red]error:[/] choose one of --lockstep and --realtime")
        raise typer.Exit(2)
    if simulated and interface:
        err_console.print("[bold red]error:[/] --simulated and --interface exclude each other")
        raise typer.Exit(2)
    settings = Settings()
    pacing = "lockstep" if lockstep else "realtime" if realtime else settings.sim_pacing
    if interface and interface != "virtual" and not lockstep:
        pacing = "realtime"  # real hardware runs on the wall clock; a rig-node may lockstep
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    opts = WorkerOptions(rig=rig, database_url=settings.database_url,
                         simulated=not interface or (interface == "virtual" and not channel),
                         interface=interface or "virtual", channel=channel, bitrate=bitrate,
                         pacing=pacing, lease_s=lease_s, max_runs=max_runs,
                         spool_dir=str(settings.spool_dir) if settings.spool_dir else None,
                         cpu=cpu)
    try:
        code = run_worker(opts)
    except (WorkerConfigError, RigBusyError, UnknownRigError) as err:
        err_console.print(f"[bold red]error:[/] {err}")
        raise typer.Exit(2) from None
    raise typer.Exit(code)


def _campaign_worker(*, lease_s: float, threads: int | None, max_chunks: int | None) -> None:
    from ..config import Settings
    from ..worker.campaigns import CampaignWorkerOptions, run_campaign_worker
    from ..worker.process import WorkerConfigError

    settings = Settings()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    opts = CampaignWorkerOptions(database_url=settings.database_url,
                                 dask_scheduler=settings.dask_scheduler, threads=threads,
                                 lease_s=lease_s, max_chunks=max_chunks)
    try:
        code = run_campaign_worker(opts)
    except (WorkerConfigError, OSError) as err:
        err_console.print(f"[bold red]error:[/] {err}")
        raise typer.Exit(2) from None
    raise typer.Exit(code)


@bus_app.command("check")
def bus_check(
    rate_hz: Annotated[float, typer.Option(min=1.0, max=10000.0, help="control rate")] = 500.0,
    bitrate: Annotated[int, typer.Option(min=10_000, max=8_000_000, help="bit/s")] = 1_000_000,
) -> None:
    """Worst-case bus load of the rig protocol (bit stuffing included)."""
    from ..bus.codec import DBC_VERSION
    from ..bus.load import bus_load

    rows, load = bus_load(rate_hz, bitrate)
    t = Table(title=f"rig.dbc {DBC_VERSION} at {rate_hz:g} Hz, {bitrate / 1e6:g} Mbit/s")
    for c in ("frame", "id", "bytes", "rate [Hz]", "worst-case bits", "bit/s"):
        t.add_column(c)
    for r in rows:
        t.add_row(r.name, f"0x{r.frame_id:03X}", str(r.length), f"{r.rate_hz:g}", str(r.bits),
                  f"{r.bits_per_s:,.0f}")
    Console().print(t)
    verdict = "OK" if load <= 0.5 else "ABOVE the 50 % budget"
    Console().print(f"worst-case bus load: {100 * load:.1f} % ({verdict})")
    if load > 1.0:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("worker")(worker_cmd)
    app.add_typer(bus_app, name="bus")
