"""Runs: the rig a run is queued for, the archive, a unit's history, cancellation (queueing,
with its checks and snapshot: :mod:`valverig.services.run_queue`)."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import ColumnElement, func, or_, select, update
from sqlalchemy.orm import Session, undefer

from valverig.errors import Issue

from . import rigs as rigs_svc
from .devices import serial_key
from .errors import ConflictError, InvalidError, NotFoundError
from .models import ACTIVE_STATUSES, TERMINAL_STATUSES, Device, LotRun, Profile, Rig, Run, utcnow

SORTABLE = {
    "id": Run.id, "queued_at": Run.queued_at, "started_at": Run.started_at,
    "finished_at": Run.finished_at, "status": Run.status, "verdict": Run.verdict,
}
DEFAULT_SORT = "-queued_at"


def _pick_rig(session: Session, rig_name: str | None) -> Rig:
    available = rigs_svc.names(session)
    if rig_name is None:
        if len(available) == 1:
            return rigs_svc.get_by_name(session, available[0])
        reason = ("no rig is registered; PUT /rigs/{name} registers one" if not available else
                  f"{len(available)} rigs are registered: choose one of " + ", ".join(available))
        raise InvalidError([Issue(("rig",), reason)], type="missing",
                           ctx={"choices": available})
    if rig_name not in available:
        raise InvalidError([Issue(("rig",), f"unknown rig {rig_name!r}; choose one of "
                                  + (", ".join(available) or "(none registered)"))],
                           ctx={"choices": available})
    return rigs_svc.get_by_name(session, rig_name)


def get(session: Session, run_id: int, *, with_snapshot: bool = True) -> Run:
    stmt = select(Run).where(Run.id == run_id)
    if with_snapshot:
        stmt = stmt.options(undefer(Run.snapshot))
    row = session.scalar(stmt)
    if row is None:
        raise NotFoundError([Issue(("run_id",), f"run {run_id} does not exist")], where="path")
    return row


@dataclass(frozen=True)
class RunFilter:
    status: list[str] | None = None
    verdict: list[str] | None = None
    validity: list[str] | None = None  # valid, degraded, invalid; unjudged: NULL
    device: int | None = None
    profile: int | None = None
    profile_name: str | None = None
    job: int | None = None
    rig: str | None = None
    since: datetime | None = None
    until: datetime | None = None
    # the unit's serial starts with this (compared normalised, as serials are)
    serial: str | None = None
    lot: int | None = None
    # the user who queued the run: exactly, or (a trailing *) the names starting with the rest
    operator: str | None = None


def operator_condition(operator: str, column: Any) -> ColumnElement[bool]:
    """The runs of ``operator`` (exact), or of the operators starting with it less its
    trailing ``*``."""
    if operator.endswith("*"):
        return column.startswith(operator.rstrip("*"), autoescape=True)
    return column == operator


def unit_conditions(f: RunFilter, device_id: Any, run_id: Any) -> list[ColumnElement[bool]]:
    """The filters on the unit and the lot, on the runs' ``device_id`` and ``id`` columns
    (the archive's runs and the statistics' subquery)."""
    conds: list[ColumnElement[bool]] = []
    if f.serial is not None:
        conds.append(device_id.in_(select(Device.id).where(
            Device.serial_key.startswith(serial_key(f.serial), autoescape=True))))
    if f.lot is not None:
        conds.append(run_id.in_(select(LotRun.run_id).where(LotRun.lot_id == f.lot)))
    return conds


def parse_sort(sort: str | None) -> list[ColumnElement[Any]]:
    keys = [k.strip() for k in (sort or DEFAULT_SORT).split(",") if k.strip()]
    order: list[ColumnElement[Any]] = []
    for k in keys:
        desc = k.startswith("-")
        name = k.lstrip("+-")
        if name not in SORTABLE:
            raise InvalidError([Issue(("sort",), f"cannot sort by {name!r}; choose from "
                                      + ", ".join(sorted(SORTABLE)) + " (prefix - for "
                                      "descending)")], where="query")
        col = SORTABLE[name]
        if not col.nullable:
            # NULLS LAST on a column without NULLs changes nothing but PostgreSQL's plan: it
            # would not scan an index backwards for DESC NULLS LAST, and sorted the archive
            order.append(col.desc() if desc else col.asc())
            continue
        order.append(col.desc().nulls_last() if desc else col.asc().nulls_last())
    # a stable order makes paging deterministic when the sort keys tie
    if "id" not in {k.lstrip("+-") for k in keys}:
        order.append(Run.id.desc())
    return order


def list_(session: Session, *, filters: RunFilter, sort: str | None = None, limit: int = 50,
          offset: int = 0) -> tuple[list[Run], int]:
    order = parse_sort(sort)
    conds: list[ColumnElement[bool]] = []
    f = filters
    if f.status:
        conds.append(Run.status.in_(f.status))
    if f.verdict:
        conds.append(Run.verdict.in_(f.verdict))
    if f.validity:
        judged = [v for v in f.validity if v != "unjudged"]
        either = [Run.validity.in_(judged)] if judged else []
        if "unjudged" in f.validity:
            either.append(Run.validity.is_(None))
        conds.append(or_(*either))
    if f.device is not None:
        conds.append(Run.device_id == f.device)
    if f.profile is not None:
        conds.append(Run.profile_id == f.profile)
    if f.profile_name is not None:
        conds.append(Run.profile_id.in_(select(Profile.id).where(Profile.name == f.profile_name)))
    if f.job is not None:
        conds.append(Run.job_id == f.job)
    if f.rig is not None:
        conds.append(Run.rig_id.in_(select(Rig.id).where(Rig.name == f.rig)))
    if f.operator:
        conds.append(operator_condition(f.operator, Run.operator))
    if f.since is not None:
        conds.append(Run.queued_at >= f.since)
    if f.until is not None:
        conds.append(Run.queued_at < f.until)
    conds.extend(unit_conditions(f, Run.device_id, Run.id))
    # count(*), not count(id): an index without the id (any of the archive's) can answer it
    total = session.scalar(select(func.count()).select_from(Run).where(*conds)) or 0
    rows = session.scalars(select(Run).where(*conds).order_by(*order).limit(limit).offset(offset))
    return list(rows), total


def cancel(session: Session, run_id: int) -> Run:
    """A queued run is cancelled at once; a running one (or one waiting for the operator) is
    asked to stop (its worker sees ``cancel_requested``); a finished one cannot be cancelled
    (409)."""
    now = utcnow()
    # conditional updates: a worker may claim the run between our read and our write
    done = session.execute(
        update(Run).where(Run.id == run_id, Run.status == "queued")
        .values(status="cancelled", finished_at=now, abort_reason="cancelled before it started")
        .execution_options(synchronize_session=False)
    ).rowcount
    if not done:
        session.execute(
            update(Run).where(Run.id == run_id, Run.status.in_(ACTIVE_STATUSES))
            .values(cancel_requested=True).execution_options(synchronize_session=False)
        )
    session.expire_all()
    row = get(session, run_id)
    if row.status in TERMINAL_STATUSES and not done:
        raise ConflictError([Issue(("run_id",), f"run {run_id} is {row.status}; only a queued "
                                   "or running run can be cancelled")], where="path",
                            type="state")
    return row


def confirm_prompt(session: Session, run_id: int, *, step: int | None = None) -> Run:
    """The operator's confirmation of the prompt the run waits at: the run is ``running``
    again and its worker goes on (it polls the status). 409 naming the reason when the run is
    not waiting for the operator, or (``step`` given) waits at another step's prompt."""
    conds = [Run.id == run_id, Run.status == "waiting_for_operator"]
    if step is not None:
        conds.append(Run.prompt_step == step)
    # one conditional update: the worker may time the prompt out between a read and a write
    done = session.execute(
        update(Run).where(*conds)
        .values(status="running", prompt_message=None, prompt_step=None, prompt_since=None,
                prompt_timeout_s=None)
        .execution_options(synchronize_session=False)
    ).rowcount
    session.expire_all()
    row = get(session, run_id)
    if done:
        return row
    if row.status == "waiting_for_operator":
        raise ConflictError([Issue(("step",), f"run {run_id} waits at the prompt of step "
                                   f"{row.prompt_step}, not of step {step}")], where="body",
                            type="state")
    raise ConflictError([Issue(("run_id",), f"run {run_id} is {row.status}, not waiting for the "
                               "operator; only a run waiting at a prompt can be confirmed")],
                        where="path", type="state")


def pick_rig(session: Session, rig_name: str | None) -> Rig:
    """The named rig, or the only registered one (422 naming the choices otherwise)."""
    return _pick_rig(session, rig_name)


def runs_of_device(session: Session, device_id: int, *, limit: int = 50
                   ) -> tuple[list[Run], int]:
    """A unit's runs, newest first (at most ``limit``; without snapshots), and how many it
    has. A run names its unit itself (``runs.device_id``, copied when it was queued), so a
    job retargeted later never moves its runs to another unit."""
    cond = Run.device_id == device_id
    total = session.scalar(select(func.count()).select_from(Run).where(cond)) or 0
    rows = session.scalars(select(Run).where(cond)
                           .order_by(Run.queued_at.desc(), Run.id.desc()).limit(limit))
    return list(rows), total
