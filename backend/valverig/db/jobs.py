"""Test jobs: a profile version on a device, with strategy, sequence and criteria."""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from valverig.criteria import Criteria
from valverig.physics.errors import Issue, SequenceError
from valverig.physics.parameters import ControllerSettings
from valverig.physics.sequence import Step, dump_sequence, expand, parse_sequence

from .common import check_revision, issues_from_validation
from .errors import InvalidError, NotFoundError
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


def sequence_duration_s(sequence: list[Any], run_deg: float) -> float:
    return expand(parse_sequence(sequence), run_deg).duration_s


def _validated(session: Session, *, profile_id: int, device_id: int, sequence: list[Step],
               controller_overrides: dict[str, Any]) -> list[dict]:
    profile = _referenced(session, Profile, profile_id, "profile_id", "profile")
    _referenced(session, Device, device_id, "device_id", "device")
    try:
        expand(sequence, profile.run_deg)
    except SequenceError as err:
        raise InvalidError([Issue(("sequence", *i.loc), i.reason) for i in err.issues]) from err
    check_overrides(controller_overrides)
    return dump_sequence(sequence)


def create(session: Session, *, name: str, profile_id: int, device_id: int, strategy: str,
           sequence: list[Step], criteria: Criteria, controller_overrides: dict[str, Any],
           description: str = "", safety_factor: float | None = None) -> Job:
    seq = _validated(session, profile_id=profile_id, device_id=device_id, sequence=sequence,
                     controller_overrides=controller_overrides)
    row = Job(name=name, description=description, profile_id=profile_id, device_id=device_id,
              strategy=strategy, sequence=seq,
              criteria=criteria.model_dump(mode="json", exclude_none=True),
              controller_overrides=dict(controller_overrides), safety_factor=safety_factor)
    session.add(row)
    session.flush()
    return row


def replace(session: Session, job_id: int, *, if_match: int | None = None, name: str,
            profile_id: int, device_id: int, strategy: str, sequence: list[Step],
            criteria: Criteria, controller_overrides: dict[str, Any],
            description: str = "", safety_factor: float | None = None) -> Job:
    row = get(session, job_id)
    check_revision(f"job {job_id}", row.revision, if_match)
    seq = _validated(session, profile_id=profile_id, device_id=device_id, sequence=sequence,
                     controller_overrides=controller_overrides)
    row.name, row.description, row.strategy = name, description, strategy
    row.profile_id, row.device_id, row.sequence = profile_id, device_id, seq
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
    stmt = select(Job)
    if not include_retired:
        stmt = stmt.where(Job.retired.is_(False))
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    return list(session.scalars(stmt.order_by(Job.id).limit(limit).offset(offset))), total


def set_retired(session: Session, job_id: int, retired: bool) -> Job:
    row = get(session, job_id)
    row.retired = retired
    row.updated_at = utcnow()
    session.flush()
    return row


def profile_run_deg(session: Session, job: Job) -> float:
    return session.scalar(select(Profile.run_deg).where(Profile.id == job.profile_id)) or 0.0


def preview(session: Session, *, profile_id: int, sequence: list[Step]) -> dict[str, Any]:
    """The expanded sequence for a profile's run: duration and (the first 2000) segments."""
    profile = _referenced(session, Profile, profile_id, "profile_id", "profile")
    try:
        seq = expand(sequence, profile.run_deg)
    except SequenceError as err:
        raise InvalidError([Issue(("sequence", *i.loc), i.reason) for i in err.issues]) from err
    return {"duration_s": seq.duration_s, "n_segments": seq.n,
            "segments": seq.summary()[:2000]}
