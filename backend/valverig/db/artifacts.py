"""A run's artifacts: files it produced, one per kind (``can.blf``: its raw CAN traffic)."""

from __future__ import annotations

import hashlib

from sqlalchemy import select
from sqlalchemy.orm import Session, undefer

from valverig.errors import Issue

from .errors import InvalidError, NotFoundError
from .models import Run, RunArtifact, utcnow

MAX_KIND_CHARS = 64
MAX_MEDIA_TYPE_CHARS = 128


def put(session: Session, *, run_id: int, kind: str, data: bytes, media_type: str
        ) -> RunArtifact:
    """Store (or replace) the run's artifact of ``kind``."""
    if not kind or len(kind) > MAX_KIND_CHARS:
        raise InvalidError([Issue(("kind",), f"an artifact kind has 1 to {MAX_KIND_CHARS} "
                                  f"characters, got {kind!r}")])
    if not media_type or len(media_type) > MAX_MEDIA_TYPE_CHARS:
        raise InvalidError([Issue(("media_type",), f"a media type has 1 to "
                                  f"{MAX_MEDIA_TYPE_CHARS} characters, got {media_type!r}")])
    if session.get(Run, run_id) is None:
        raise NotFoundError([Issue(("run_id",), f"run {run_id} does not exist")])
    data = bytes(data)
    digest = hashlib.sha256(data).hexdigest()
    row = session.scalar(select(RunArtifact).where(RunArtifact.run_id == run_id,
                                                   RunArtifact.kind == kind))
    if row is None:
        row = RunArtifact(run_id=run_id, kind=kind, media_type=media_type, data=data,
                          size_bytes=len(data), sha256=digest, created_at=utcnow())
        session.add(row)
    else:
        row.data, row.media_type, row.size_bytes = data, media_type, len(data)
        row.sha256 = digest
        row.created_at = utcnow()
    session.flush()
    return row


def find(session: Session, *, run_id: int, kind: str) -> RunArtifact | None:
    """The artifact with its data, or None."""
    return session.scalar(
        select(RunArtifact).options(undefer(RunArtifact.data))
        .where(RunArtifact.run_id == run_id, RunArtifact.kind == kind)
    )


def list_for_run(session: Session, *, run_id: int) -> list[RunArtifact]:
    """The run's artifacts without their data, by kind."""
    return list(session.scalars(select(RunArtifact).where(RunArtifact.run_id == run_id)
                                .order_by(RunArtifact.kind)))


def get(session: Session, *, run_id: int, kind: str) -> RunArtifact:
    """The artifact with its data; NotFoundError (404) names what is missing."""
    row = session.scalar(
        select(RunArtifact).options(undefer(RunArtifact.data))
        .where(RunArtifact.run_id == run_id, RunArtifact.kind == kind)
    )
    if row is not None:
        return row
    run = session.get(Run, run_id)
    if run is None:
        raise NotFoundError([Issue(("run_id",), f"run {run_id} does not exist")], where="path")
    raise NotFoundError([Issue(("run_id",), f"run {run_id} ({run.status}) has no {kind} "
                               "artifact: its worker stores it when the run ends")],
                        where="path", type="artifact_missing")
