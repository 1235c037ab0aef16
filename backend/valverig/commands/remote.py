"""``valverig run``: queue a run of a job on a valverig server and, with ``--wait``, follow
it to its verdict: the exit status is the verdict (DESIGN.md sec. 7), the results go to
JUnit XML and an OpenHTF-style JSON record for CI systems."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from typer.core import TyperCommand

from ..client.records import EXIT_NOT_JUDGED, EXIT_USAGE

err_console = Console(stderr=True)


class _UsageExits4(TyperCommand):
    """A usage error of ``valverig run`` exits 4, not click's 2: 1-3 are verdicts there."""

    def parse_args(self, ctx: typer.Context, args: list[str]) -> list[str]:
        try:
            return super().parse_args(ctx, args)  # type: ignore[arg-type]
        except typer.TyperException as err:  # typer's click: a usage or parameter error
            if getattr(err, "exit_code", None) == 2:
                err.exit_code = EXIT_USAGE  # type: ignore[attr-defined]
            raise


def _refuse(why: str, code: int = EXIT_USAGE) -> NoReturn:
    typer.echo(f"valverig run: {' '.join(why.split())}", err=True)
    raise typer.Exit(code)


class _Follow:
    """The run's progress on stderr: a bar on a terminal (run time against the expected
    duration), a line per status change elsewhere (a CI log)."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.bar: Progress | None = None
        self.task: Any = None
        self.status: str | None = None

    def __call__(self, run: Any, t_s: float | None) -> None:
        if run.status != self.status:
            self.status = run.status
            if not self.console.is_terminal:
                print(f"run {run.id}: {run.status}", file=sys.stderr, flush=True)
        if not self.console.is_terminal:
            return
        total = max(float(run.expected_duration_s or 0.0), 1e-3)
        if self.bar is None:
            self.bar = Progress(TextColumn("run {task.fields[run]} {task.fields[status]}"),
                                BarColumn(), TextColumn("{task.completed:.0f}/{task.total:.0f}"
                                                        " s"), TimeElapsedColumn(),
                                console=self.console, transient=True)
            self.task = self.bar.add_task("run", total=total, run=run.id, status=run.status)
            self.bar.start()
        fields: dict[str, Any] = {"status": run.status}
        if t_s is not None:
            fields["completed"] = min(t_s, total)
        self.bar.update(self.task, **fields)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def run_cmd(
    server: Annotated[str, typer.Option(envvar="VALVERIG_SERVER", help="the service's "
                                        "address, e.g. http://rig-pc:8000")],
    job: Annotated[int, typer.Option(min=1, help="the job's id")],
    serial: Annotated[str | None, typer.Option(help="the unit under test's serial")] = None,
    rig: Annotated[str | None, typer.Option(help="the rig (default: the only one)")] = None,
    wait: Annotated[bool, typer.Option("--wait", help="follow the run to its end; the exit "
                                       "status is then its verdict")] = False,
    timeout: Annotated[float | None, typer.Option(min=1.0, help="with --wait: give up "
                                                  "after this many seconds (exit 3; the run "
                                                  "goes on)")] = None,
    junit: Annotated[Path | None, typer.Option(help="with --wait: write JUnit XML here "
                                               "(one testcase per criterion)")] = None,
    json_file: Annotated[Path | None, typer.Option("--json", help="with --wait: write the "
                                                   "run's OpenHTF-style record here")] = None,
    download: Annotated[Path | None, typer.Option(help="with --wait: download the trace and "
                                                  "the run's files into this directory")] = (
        None),
    token: Annotated[str | None, typer.Option(help="an API token (default: "
                                              "VALVERIG_TOKEN)", show_default=False)] = None,
) -> None:
    """Queue a run of a job on a valverig server; with --wait follow it and exit with its
    verdict: 0 pass, 1 fail, 2 marginal, 3 aborted, cancelled, invalid or timed out,
    4 a usage or connection error (an unknown job, a refused token, no server)."""
    from ..client import ApiError, Client, ClientError, WaitTimeout, exit_status
    from ..client.records import outcome_word, serial_of, write_junit, write_record

    token = token or os.environ.get("VALVERIG_TOKEN")
    if not token:
        _refuse("no API token: set VALVERIG_TOKEN or pass --token (valverig token create)")
    if not server.startswith(("http://", "https://")):
        _refuse(f"--server must be an http:// or https:// address, not {server!r}")
    if not wait and (junit or json_file or download or timeout):
        _refuse("--junit, --json, --download and --timeout need --wait")
    follow = _Follow(err_console)
    with Client(server, token) as api:
        try:
            run = api.queue_run(job, serial=serial, rig=rig)
        except ApiError as err:
            what = {401: "the token was refused", 403: "this token may not run job "
                    f"{job}", 404: f"no job {job} on {server}"}.get(err.status, "refused")
            _refuse(f"{what}: {err.summary()} (HTTP {err.status})")
        except ClientError as err:
            _refuse(str(err))
        url = api.run_url(run.id)
        if not wait:
            typer.echo(f"QUEUED run {run.id} (job {job}): {url}")
            return
        try:
            run = api.wait(run.id, timeout_s=timeout, progress=follow)
        except WaitTimeout as err:
            follow.close()
            typer.echo(f"TIMEOUT run {run.id} still {err.run.status} after {timeout:g} s: "
                       f"{url}")
            raise typer.Exit(EXIT_NOT_JUDGED) from None
        except ClientError as err:
            follow.close()
            _refuse(f"lost run {run.id} ({url}): {err}")
        follow.close()
        try:
            segments: list[dict[str, Any]] = []
            if json_file is not None:
                try:
                    seq = run.snapshot["sequence"]  # {duration_s, steps} as queued
                    steps = seq["steps"] if isinstance(seq, dict) else seq
                    segments = api.sequence_segments(run.profile_id, steps)
                except (ClientError, KeyError, TypeError):
                    segments = []  # the record keeps its criteria without the phases
                write_record(json_file, run, segments=segments, url=url)
            if junit is not None:
                write_junit(junit, run, url=url)
            if download is not None:
                api.download(run.id, download)
        except OSError as err:
            _refuse(f"cannot write the results: {err}")
        except ClientError as err:
            _refuse(f"cannot download run {run.id}'s files: {err}")
    serial_txt = serial_of(run)
    why = f" ({run.abort_reason})" if run.abort_reason else ""
    typer.echo(f"{outcome_word(run)} run {run.id} (job {job}"
               f"{', serial ' + serial_txt if serial_txt else ''}, rig {run.rig}){why}: {url}")
    raise typer.Exit(exit_status(run))


def register(app: typer.Typer) -> None:
    app.command("run", cls=_UsageExits4)(run_cmd)
