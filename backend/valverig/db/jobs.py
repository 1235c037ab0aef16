"""Test jobs: a profile version on a device model, with strategy, sequence and criteria; a
job may pin one unit of its model (``device_id``: the unit a run tests when it is queued
without a serial). A client that names only ``device_id`` (as before device models) gets a
job of that unit's model, pinned to that unit.

A job's sequence is expanded once, when it is stored (create, replace), and the expansion's
size is kept with it (:class:`SequenceSummary`): lists and reads never expand a sequence, which
for an endurance job of 200,000 segments costs a second and tens of megabytes each time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError
from sqlalchemy import func, select
from sqlalchemy.orm import Session, defer

from valverig.criteria import Criteria
from valverig.errors import Issue
from valverig.physics.errors import SequenceError
from valverig.physics.parameters import ControllerSettings
from valverig.physics.sequence import Step, dump_sequence, expand

from . import device_models
from .common import check_revision, issues_from_validation, set_retired_row
from .errors import InvalidError, NotFoundError, invalid
from .models import Device, Job, Profile, utcnow


def _referenced(session: Session, model: type[Profile] | type[Device], key: int,
                field: str, kind: str) -> Profile | Device:
    row = session.get(model, key)
    if row is None:
        raise InvalidError([Issue((field,), f"{kind} {key} does not exist")])
    if row.retired:
        raise InvalidError([Issue((field,), f"{kind} {key} is retired")])
    return row


def check_overrides(overrides: dict[str, Any]) -> ControllerSettings:
    try:
        return ControllerSettings(**overrides)
    except ValidationError as err:
        raise InvalidError(issues_from_validation(err, "controller_overrides")) from err
    except TypeError as err:
        raise InvalidError([Issue(("controller_overrides",), str(err))]) from err


@dataclass(frozen=True)
class SequenceSummary:
    """A stored sequence's size: ``steps`` as written (top level), the ``segments`` and
    ``duration_s`` of its expansion for the job's profile (None: a sequence stored before
    limits it does not meet, see migration 0007)."""

    steps: int
    segments: int | None
    duration_s: float | None


def summarise_sequence(sequence: list[Step], run_deg: float) -> SequenceSummary:
    """Expand once (bounded: :func:`expand` counts before it allocates) and keep the size;
    InvalidError names the step and field of a sequence that does not expand."""
    try:
        seq = expand(sequence, run_deg)
    except SequenceError as err:
        raise invalid(err, "sequence") from err
    return SequenceSummary(len(sequence), seq.n, seq.duration_s)


def stored_summary(row: Job) -> SequenceSummary:
    return SequenceSummary(row.sequence_steps, row.sequence_segments, row.sequence_duration_s)


def target(session: Session, *, device_model_id: int | None, device_id: int | None
           ) -> tuple[int, int | None]:
    """The model a job tests and the unit it pins: ``device_id`` alone names its unit's
    model; both must agree; 422 naming the field otherwise."""
    if device_id is not None:
        unit = _referenced(session, Device, device_id, "device_id", "device")
        assert isinstance(unit, Device)
        if device_model_id is None:
            device_model_id = unit.device_model_id
        elif unit.device_model_id != device_model_id:
            raise InvalidError([Issue(("device_id",), f"device {device_id} ({unit.serial!r}) "
                                      f"is a unit of device model {unit.device_model_id} "
                                      f"({unit.model!r}), not of device model "
                                      f"{device_model_id}")], type="wrong_model")
    if device_model_id is None:
        raise InvalidError([Issue(("device_model_id",), "Field required: give the device "
                                  "model the job tests (and, optionally, device_id: a unit "
                                  "of it the job pins)")], type="missing")
    device_models.referenced(session, device_model_id)
    return device_model_id, device_id


def _validated(session: Session, *, profile_id: int, sequence: list[Step],
               controller_overrides: dict[str, Any]) -> tuple[list[dict], SequenceSummary]:
    profile = _referenced(session, Profile, profile_id, "profile_id", "profile")
    summary = summarise_sequence(sequence, profile.run_deg)
    check_overrides(controller_overrides)
    return dump_sequence(sequence), summary


def _store_summary(row: Job, summary: SequenceSummary) -> None:
    row.sequence_steps = summary.steps
    row.sequence_segments = summary.segments
    row.sequence_duration_s = summary.duration_s


def create(session: Session, *, name: str, profile_id: int, strategy: str,
           sequence: list[Step], criteria: Criteria, controller_overrides: dict[str, Any],
           device_model_id: int | None = None, device_id: int | None = None,
           description: str = "", safety_factor: float | None = None) -> Job:
    device_model_id, device_id = target(session, device_model_id=device_model_id,
                                        device_id=device_id)
    seq, summary = _validated(session, profile_id=profile_id, sequence=sequence,
                              controller_overrides=controller_overrides)
    row = Job(name=name, description=description, profile_id=profile_id,
              device_model_id=device_model_id, device_id=device_id, strategy=strategy, sequence=seq,
              criteria=criteria.model_dump(mode="json", exclude_none=True),
              controller_overrides=dict(controller_overrides), safety_factor=safety_factor)
    _store_summary(row, summary)
    session.add(row)
    session.flush()
    return row


def replace(session: Session, job_id: int, *, if_match: int | None = None, name: str,
            profile_id: int, strategy: str, sequence: list[Step],
            criteria: Criteria, controller_overrides: dict[str, Any],
            device_model_id: int | None = None, device_id: int | None = None,
            description: str = "", safety_factor: float | None = None) -> Job:
    row = get(session, job_id)
    check_revision(f"job {job_id}", row.revision, if_match)
    device_model_id, device_id = target(session, device_model_id=device_model_id,
                                        device_id=device_id)
    seq, summary = _validated(session, profile_id=profile_id, sequence=sequence,
                              controller_overrides=controller_overrides)
    row.name, row.description, row.strategy = name, description, strategy
    row.profile_id, row.sequence = profile_id, seq
    row.device_model_id, row.device_id = device_model_id, device_id
    # the relationship loaded with the row follows the new id
    session.expire(row, ["device_model"])
    _store_summary(row, summary)
    row.criteria = criteria.model_dump(mode="json", exclude_none=True)
    row.controller_overrides = dict(controller_overrides)
    row.safety_factor = safety_factor
    row.revision += 1
    row.updated_at = utcnow()
    session.flush()
    return row


def get(session: Session, job_id: int) -> Job:
    row = session.get(Job, job_id)
    if row is None:
        raise NotFoundError([Issue(("job_id",), f"job {job_id} does not exist")], where="path")
    return row


def list_(session: Session, *, include_retired: bool = False, limit: int = 50,
          offset: int = 0) -> tuple[list[Job], int]:
    """A page of jobs without their sequences (not even loaded: the steps as written can be
    megabytes); each carries its stored summary instead."""
    stmt = select(Job)
    if not include_retired:
        stmt = stmt.where(Job.retired.is_(False))
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    page = stmt.options(defer(Job.sequence, raiseload=True))
    return list(session.scalars(page.order_by(Job.id).limit(limit).offset(offset))), total


def set_retired(session: Session, job_id: int, retired: bool) -> Job:
    return set_retired_row(session, get(session, job_id), retired)


def preview(session: Session, *, profile_id: int, sequence: list[Step]) -> dict[str, Any]:
    """The expanded sequence for a profile's run: duration, (the first 2000) segments and the
    operator prompts (each at its sequence time; they take none). A
    sequence beyond the size limits is refused before anything is expanded."""
    profile = _referenced(session, Profile, profile_id, "profile_id", "profile")
    try:
        seq = expand(sequence, profile.run_deg)
    except SequenceError as err:
        raise invalid(err, "sequence") from err
    return {"duration_s": seq.duration_s, "n_segments": seq.n,
            "segments": seq.summary(limit=2000),
            "prompts": [{"t_s": pp.t_s, "step": pp.step, "message": pp.message,
                         "timeout_s": pp.timeout_s} for pp in seq.prompts]}
