"""CAN logs left behind by a worker killed mid-run (``kill -9``, a power cut), attached to
their run as its ``can.blf`` artifact, then removed from disk (issue 14, item 8).

A run's CAN log is recorded into a file named :func:`can_log_prefix` + random + ``.blf`` in
the worker's spool directory (the temp directory if that cannot be used) and stored when the
run ends. A worker that dies leaves the file behind, and its run is aborted "worker lost" once
its lease expires. Each worker, when it starts and every few seconds after (with its reaping),
and the service (:class:`OrphanSweeper`) sweep the directories of their machine
(:func:`sweep`):

- a file whose run has ended (reaped, or otherwise ended without its log) and has no
  ``can.blf`` yet is stored as it is: python-can's BLFReader reads the complete objects of a
  BLF cut off by kill -9 (what was still in the writer's buffer is lost), and a note artifact
  (:data:`CAN_LOG_RECOVERED`) says how many frames it holds; a file BLFReader cannot read at
  all is stored all the same, and the note says so;
- a file of a run still running is left alone (a live worker is recording it), and so is one
  written to in the last :data:`QUIET_S`: a worker whose lease was reaped while the database
  was away may still be recording (a live recorder writes a compressed container at least
  every few seconds);
- a file whose run already has its ``can.blf`` is a leftover: removed.

The file name carries the worker's id, which the run keeps as its ``lease_owner``: a file is
matched to a run only when both agree, so two services on one machine (with run ids of their
own) never take each other's logs. A log the runner kept on disk on purpose (too large for
the archive: ``valverig-run-<id>-can.blf`` and a note) does not match and stays.
"""

from __future__ import annotations

import io
import logging
import re
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path

import can
from sqlalchemy import Engine, select
from sqlalchemy.orm import sessionmaker

from valverig.db import artifacts
from valverig.db.models import TERMINAL_STATUSES, Run, RunArtifact
from valverig.db.session import make_sessionmaker, transaction

from .periodic import Periodic

log = logging.getLogger(__name__)

CAN_LOG = "can.blf"
CAN_LOG_RECOVERED = "can.blf.recovered.txt"
SWEEP_S = 2.0
# a recorder writes a BLF container (128 KiB) every 2 s at 500 Hz, every 5.4 s with only the
# worker's own commands on the bus: a file unchanged for longer has no live recorder
QUIET_S = 10.0
SPOOL_DIR_NAME = "valverig-spool"
_NAME = re.compile(r"^valverig-run-(\d+)-(.+)\.blf$")
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def default_spool_dir() -> Path:
    """Where a worker spools (trace chunks, CAN logs) when no spool directory is set."""
    return Path(tempfile.gettempdir()) / SPOOL_DIR_NAME


def log_dirs(spool_dir: Path | None) -> list[Path]:
    """Where a worker's CAN logs may be: its spool directory and the temp directory, the
    runner's fallback."""
    spool = Path(spool_dir) if spool_dir is not None else default_spool_dir()
    return list(dict.fromkeys([spool, Path(tempfile.gettempdir())]))


def can_log_prefix(run_id: int, owner: str | None) -> str:
    """The start of the name of run ``run_id``'s CAN log file recorded by worker ``owner``
    (its id, the run's ``lease_owner``; characters a file name should not hold replaced)."""
    return f"valverig-run-{run_id}-" + (f"{_UNSAFE.sub('_', owner)}-" if owner else "")


def _candidates(dirs: Iterable[Path]) -> dict[int, list[Path]]:
    found: dict[int, list[Path]] = {}
    for d in dirs:
        try:
            names = list(Path(d).glob("valverig-run-*.blf"))
        except OSError:
            continue
        for path in names:
            m = _NAME.match(path.name)
            if m and m.group(2) != "can":  # -can.blf: kept on purpose by the runner
                found.setdefault(int(m.group(1)), []).append(path)
    return found


def _frames(data: bytes) -> tuple[int, str | None]:
    """The complete frames a BLF holds, and why reading stopped early (None: it did not)."""
    n = 0
    try:
        for _ in can.BLFReader(io.BytesIO(data)):
            n += 1
    except Exception as err:  # any parse failure of a cut-off file: report, store anyway
        return n, f"{type(err).__name__}: {err}"
    return n, None


def _attach(factory: sessionmaker, run_id: int, path: Path, run_status: str) -> bool:
    """Store ``path`` as run ``run_id``'s CAN log, with the note, then remove it; False for
    one too large for the archive (kept, renamed as the runner keeps one, with its note)."""
    # the runner's own limits (imported here: the runner imports this module)
    from .runner import CAN_LOG_NOT_STORED, MAX_ARTIFACT_BYTES

    size = path.stat().st_size
    if size > MAX_ARTIFACT_BYTES:
        kept = path.with_name(f"valverig-run-{run_id}-can.blf")
        path.replace(kept)
        note = (f"The CAN log of run {run_id}, left by its worker, was not stored in the "
                f"archive: {size / 1e6:.0f} MB, more than a database value holds. It is "
                f"kept at {kept}.\n")
        with transaction(factory) as session:
            artifacts.put(session, run_id=run_id, kind=CAN_LOG_NOT_STORED, data=note.encode(),
                          media_type="text/plain")
        return False
    data = path.read_bytes()
    frames, stopped = _frames(data)
    if frames or stopped is None:
        note = (f"The CAN log of run {run_id} ({run_status}) was recovered from its worker's "
                f"spool file {path.name}: the worker ended without storing it. It holds "
                f"{frames} complete frames ({size} bytes); frames still in the writer's "
                "buffer when the worker died are not in it.\n")
    else:
        note = (f"The CAN log of run {run_id} ({run_status}) was found in its worker's spool "
                f"file {path.name} ({size} bytes) but cannot be read as BLF ({stopped}); it "
                "is stored as it was found.\n")
    with transaction(factory) as session:
        artifacts.put(session, run_id=run_id, kind=CAN_LOG, data=data,
                      media_type="application/octet-stream")
        artifacts.put(session, run_id=run_id, kind=CAN_LOG_RECOVERED, data=note.encode(),
                      media_type="text/plain")
    path.unlink(missing_ok=True)
    log.warning("run %s: CAN log recovered from %s (%d frames)", run_id, path, frames)
    return True


def sweep(engine: Engine, dirs: Iterable[Path]) -> list[int]:
    """Attach the CAN logs left in ``dirs`` to their ended runs (module doc); the ids of the
    runs that got one. A file that cannot be handled is logged and tried again next time."""
    from .runner import CAN_LOG_NOT_STORED

    found = _candidates(dirs)
    if not found:
        return []
    factory = make_sessionmaker(engine)
    with transaction(factory, write=False) as session:
        runs = {r.id: (r.status, r.lease_owner) for r in session.execute(
            select(Run.id, Run.status, Run.lease_owner).where(Run.id.in_(list(found))))}
        kinds = {(a.run_id, a.kind) for a in session.execute(
            select(RunArtifact.run_id, RunArtifact.kind).where(
                RunArtifact.run_id.in_(list(found)),
                RunArtifact.kind.in_((CAN_LOG, CAN_LOG_NOT_STORED))))}
    attached = []
    for run_id, paths in sorted(found.items()):
        if run_id not in runs:
            continue  # another database's run, or one of ours not yet committed
        status, owner = runs[run_id]
        mine = [p for p in paths if owner and p.name.startswith(can_log_prefix(run_id, owner))]
        if not mine or status not in TERMINAL_STATUSES or (run_id,
                                                              CAN_LOG_NOT_STORED) in kinds:
            continue
        try:
            if any(time.time() - p.stat().st_mtime < QUIET_S for p in mine):
                continue  # perhaps still recorded: the next sweep
            # the largest if there are several (one run, one recording; a copy: a leftover)
            mine.sort(key=lambda p: p.stat().st_size, reverse=True)
            if (run_id, CAN_LOG) in kinds:
                log.info("run %s has its CAN log: the spool copy %s is removed", run_id,
                         mine[0])
                leftovers = mine
            else:
                if _attach(factory, run_id, mine[0], status):
                    attached.append(run_id)
                leftovers = mine[1:]
            for p in leftovers:
                p.unlink(missing_ok=True)
        except Exception as err:  # the file or the database: next sweep
            log.error("run %s: CAN log %s not attached: %s: %s", run_id, mine[0],
                      type(err).__name__, err)
    return attached


class OrphanSweeper(Periodic):
    """A daemon thread calling :func:`sweep` every ``interval_s`` (``valverig serve``, for
    the runs its reaper aborts); :meth:`stop` ends it. A failed sweep is logged."""

    what = "CAN log sweep"

    def __init__(self, engine: Engine, dirs: Iterable[Path], interval_s: float = SWEEP_S
                 ) -> None:
        super().__init__(interval_s, name="valverig-orphans", at_once=False)
        self.engine = engine
        self.dirs = list(dirs)

    def run_pass(self) -> None:
        sweep(self.engine, self.dirs)
