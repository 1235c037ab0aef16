"""Runs: queueing (with the snapshot), the archive, cancellation."""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import ColumnElement, func, select, update
from sqlalchemy.orm import Session, undefer

from valverig.criteria import Criteria
from valverig.errors import Issue
from valverig.physics.errors import ProfileError, ReachError
from valverig.physics.parameters import PositionerParameters, RigParameters
from valverig.physics.profiles import TorqueProfile, check_reach
from valverig.physics.runnable import run_issues
from valverig.physics.sequence import NOMINAL_SPEED_DEG_S, RAMP, expand
from valverig.physics.sizing import DEFAULT_SAFETY_FACTOR, sizing_check
from valverig.physics.stability import stability_check
from valverig.snapshot import (
    DevicePart,
    JobPart,
    ProfilePart,
    RigPart,
    RunSetup,
    RunSnapshot,
    SequencePart,
    controller_settings,
    resolve_setup,
)
from valverig.version import SOFTWARE_VERSION

from . import calibrations as cal_svc
from . import jobs as jobs_svc
from . import profiles as profiles_svc
from . import rigs as rigs_svc
from .errors import ConflictError, InvalidError, NotFoundError, invalid
from .models import TERMINAL_STATUSES, Device, Job, Profile, Rig, Run, utcnow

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


@dataclass(frozen=True)
class _JobRun:
    """A run of ``job`` on ``rig``, its parts read once: the profile version, the device, the
    rig's parameters and the set-up the physics runs (:func:`valverig.snapshot.resolve_setup`)."""

    job: Job
    rig: Rig
    profile_row: Profile
    device: Device
    setup: RunSetup
    # the pressure the profile needs, and why the rig cannot reach it (None: it can)
    pressure_needed_bar: float | None
    unreachable: ReachError | None


def _job_run(session: Session, *, job: Job, rig: Rig, control_rate_hz: float,
             refuse_unreachable: bool = False) -> _JobRun:
    """The parts of a run of ``job`` on ``rig``. The positioner model is the device's
    simulation parameters; on a simulated rig without them, the default actuator scaled to
    the profile (what the simulated node runs); none on a real rig without them. 422
    ``no_simulated_actuator`` when there is no default actuator for the profile; with
    ``refuse_unreachable``, 422 ``rig_cannot_reach`` before that (queueing)."""
    prow = profiles_svc.get(session, job.profile_id)
    profile = profiles_svc.to_torque_profile(prow)
    device = session.get(Device, job.device_id)
    assert device is not None  # the foreign key guarantees it
    rig_params = rigs_svc.parameters_of(rig)
    needed, unreachable = _reach(profile, rig_params)
    if refuse_unreachable and unreachable is not None:
        raise invalid(
            unreachable, at=("rig",), says=f"rig {rig.name!r}: ", type="rig_cannot_reach",
            ctx={"rig": rig.name,
                 "pressure_needed_bar": round(needed, 1) if needed is not None else None,
                 "pressure_limit_bar": rig_params.pressure_limit_bar},
        ) from unreachable
    try:
        setup = resolve_setup(
            strategy=job.strategy, profile=profile, rig=rig_params,
            device_simulation=device.simulation,
            controller=controller_settings(control_rate_hz, job.controller_overrides),
            sequence=job.sequence, model_default=rig.simulated)
    except ProfileError as err:
        raise invalid(err, at=("job_id",), says=f"job {job.id}: ", where="path",
                      type="no_simulated_actuator") from err
    return _JobRun(job=job, rig=rig, profile_row=prow, device=device, setup=setup,
                   pressure_needed_bar=needed, unreachable=unreachable)


# where a physics.runnable issue lies, as the job's fields: its device's simulation
# parameters, its controller overrides, its profile; the rig's parameters are the rig's
_RUNNABLE_FIELDS = {"positioner": ("device_id", "simulation"),
                    "controller": ("controller_overrides",), "profile": ("profile_id",)}


def _runnable(setup: RunSetup) -> tuple[dict[str, Any], list[Issue]]:
    """Whether the model can run the job (:mod:`valverig.physics.runnable`): the checks'
    ``runnable`` entry ``{ok, reasons, fields}`` and the issues, located in the job's fields
    (``("job_id", "device_id", "simulation", NAME)``) or the rig's (``("rig", "parameters",
    NAME)``)."""
    model = setup.positioner if setup.positioner is not None else PositionerParameters()
    found = run_issues(strategy=setup.strategy, profile=setup.profile, rig=setup.rig,
                       positioner=model, controller=setup.controller,
                       own_positioner=setup.own_positioner)
    issues = []
    for i in found:
        group, rest = i.loc[0], i.loc[1:]
        where = ("rig", "parameters") if group == "rig" else (
            "job_id", *_RUNNABLE_FIELDS[str(group)])
        issues.append(Issue((*where, *rest), i.reason))
    fields = [".".join(str(x) for x in i.loc[1:]) if i.loc[0] == "job_id"
              else ".".join(str(x) for x in i.loc) for i in issues]
    return {"ok": not issues, "reasons": [f"{f}: {i.reason}" for f, i in
                                          zip(fields, issues, strict=True)],
            "fields": fields}, issues


def _refuse_unrunnable(job: Job, rig: Rig, issues: list[Issue]) -> None:
    """422 ``not_runnable`` naming the fields: the job's (in the path's job) first, else the
    rig's (the body's ``rig``)."""
    mine = [i for i in issues if i.loc[0] == "job_id"]
    if mine:
        raise InvalidError([Issue(i.loc, f"job {job.id}: {i.reason}") for i in mine],
                           where="path", type="not_runnable")
    if issues:
        raise InvalidError([Issue(i.loc, f"rig {rig.name!r}: {i.reason}") for i in issues],
                           type="not_runnable", ctx={"rig": rig.name})


def _stability(setup: RunSetup, runnable_ok: bool) -> dict[str, Any]:
    """The coupled stability check of the set-up at the sequence's fastest ramp, or why it
    was not checked."""
    if setup.positioner is None:
        stability: dict[str, Any] = {
            "verdict": "not_checked",
            "reason": "the device has no simulation parameters: no model of its positioner"}
    elif not runnable_ok:
        stability = {"verdict": "not_checked",
                     "reason": "the model cannot run the job (see runnable)"}
    else:
        seq = expand(setup.steps, setup.profile.run_deg)
        moving = (seq.kind == RAMP) & (seq.t1_s > seq.t0_s)
        speeds = np.abs(seq.phi1_deg - seq.phi0_deg)[moving] / (seq.t1_s - seq.t0_s)[moving]
        speed = float(speeds.max()) if len(speeds) else NOMINAL_SPEED_DEG_S
        try:
            stability = stability_check(
                strategy=setup.strategy, profile=setup.profile, rig=setup.rig,
                positioner=setup.positioner, controller=setup.controller,
                speed_deg_s=speed).to_dict()
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as err:
            # parameters outside what the linear model can take: say so, never a 500
            stability = {"verdict": "not_checked",
                         "reason": f"the linear model failed for these parameters: {err}"}
        else:
            stability.pop("points", None)
            for k in ("vector_margin", "tightest_hz", "small_gain_ratio"):
                if not math.isfinite(stability[k]):
                    stability[k] = None
        return {**stability, "speed_deg_s": speed}
    return stability


def _reach(profile: TorqueProfile, rig: RigParameters
           ) -> tuple[float | None, ReachError | None]:
    """The pressure the profile needs on the rig, and the ReachError when the rig cannot
    reach it (the need is then None when no pressure reaches it: a dead centre of the rig
    inside the run, or a need beyond floating point; JSON has no infinity)."""
    try:
        return check_reach(profile, rig), None
    except ReachError as err:
        return getattr(err, "pressure_needed_bar", None), err


def _checks(session: Session, jr: _JobRun) -> dict[str, Any]:
    """The job checks of :func:`job_checks`, from the parts read once."""
    setup, device = jr.setup, jr.device
    sf = jr.job.safety_factor if jr.job.safety_factor is not None else DEFAULT_SAFETY_FACTOR
    sizing = sizing_check(setup.profile.six_points(), rated_torque_nm=device.rated_torque_nm,
                          max_allowable_torque_nm=device.max_allowable_torque_nm,
                          safety_factor=sf).to_dict()
    runnable, _ = _runnable(setup)
    stability = _stability(setup, runnable["ok"])
    needed, unreachable = jr.pressure_needed_bar, jr.unreachable
    reach: dict[str, Any] = {"ok": unreachable is None, "reasons": [
        i.reason for i in unreachable.issues] if unreachable is not None else []}
    reach.update(pressure_needed_bar=None if needed is None else round(needed, 1),
                 pressure_limit_bar=setup.rig.pressure_limit_bar)
    refused = [] if reach["ok"] else ["reach"]
    if not runnable["ok"]:
        refused.append("runnable")
    if not sizing["ok"]:
        refused.append("sizing")
    if stability["verdict"] == "unstable":
        refused.append("stability")
    return {"rig": jr.rig.name, "reach": reach, "runnable": runnable, "sizing": sizing,
            "stability": stability, "calibration": cal_svc.state(session, jr.rig),
            "refused": refused}


def job_checks(session: Session, *, job: Job, rig: Rig, control_rate_hz: float) -> dict:
    """The checks of a run of ``job`` on ``rig`` (issue 7): whether the rig reaches the
    profile within its pressure limit, sizing of the device against the profile's six
    points, the coupled stability check, the rig's calibration state, and what of it refuses
    the run (``reach`` and ``runnable`` always; ``sizing`` and ``stability`` unless
    overridden). ``runnable``: whether the model can run it at all (the emulation floor of
    the profile's torque, parameters the model cannot start with; issue 14)."""
    return _checks(session, _job_run(session, job=job, rig=rig,
                                     control_rate_hz=control_rate_hz))


def _snapshot(jr: _JobRun, *, duration_s: float, checks: dict[str, Any]) -> RunSnapshot:
    """What the run will run with, copied now so that later edits never change it."""
    job, prow, device, rig, setup = jr.job, jr.profile_row, jr.device, jr.rig, jr.setup
    criteria = Criteria.model_validate(job.criteria)
    return RunSnapshot(
        software_version=SOFTWARE_VERSION, strategy=job.strategy,
        job=JobPart(id=job.id, name=job.name, revision=job.revision),
        profile=ProfilePart(id=prow.id, version=prow.version, run_deg=prow.run_deg,
                            max_torque_nm=prow.max_torque_nm, six_points_nm=prow.six_points_nm,
                            **setup.profile.to_dict()),
        device=DevicePart(
            id=device.id, serial=device.serial, model=device.model,
            manufacturer=device.manufacturer, actuator_type=device.actuator_type,
            rated_torque_nm=device.rated_torque_nm,
            max_allowable_torque_nm=device.max_allowable_torque_nm,
            supply_pressure_bar=device.supply_pressure_bar, simulation=device.simulation,
            revision=device.revision),
        sequence=SequencePart(steps=job.sequence, duration_s=duration_s),
        criteria=criteria.model_dump(mode="json", exclude_none=True),
        criteria_text=[str(c) for c in criteria.items()],
        controller=setup.controller, controller_overrides=job.controller_overrides,
        rig=RigPart(id=rig.id, name=rig.name, simulated=rig.simulated, parameters=setup.rig),
        pressure_needed_bar=jr.pressure_needed_bar,
        safety_factor=job.safety_factor if job.safety_factor is not None
        else DEFAULT_SAFETY_FACTOR,
        checks=checks, calibration=checks["calibration"])


def _refuse_checks(checks: dict[str, Any], *, override_sizing: bool,
                   override_stability: bool) -> list[str]:
    """422 ``undersized_device`` or ``unstable_job`` unless overridden; the checks that
    were overridden."""
    sizing, stab = checks["sizing"], checks["stability"]
    if not sizing["ok"] and not override_sizing:
        raise InvalidError(
            [Issue(("device",), "the device is undersized for the profile: "
                   + "; ".join(sizing["reasons"])
                   + " (queue with override_sizing and override_reason to run anyway)")],
            type="undersized_device", ctx={"sizing": sizing})
    if stab["verdict"] == "unstable" and not override_stability:
        where = stab["where"]
        raise InvalidError(
            [Issue(("stability",), "the job is predicted unstable: rig and positioner coupled "
                   f"lose stability near {stab['tightest_hz'] or 0:.1f} Hz ({where['direction']} "
                   f"run at {where['opening_deg']:.0f} deg, {where['pressure_bar']:.0f} bar); "
                   "queue with override_stability and override_reason to run anyway")],
            type="unstable_job", ctx={"stability": stab})
    return [n for n, on in (("sizing", override_sizing and not sizing["ok"]),
                            ("stability", override_stability
                             and stab["verdict"] == "unstable")) if on]


def queue(session: Session, *, job_id: int, rig_name: str | None, control_rate_hz: float,
          operator: str | None = None, override_sizing: bool = False,
          override_stability: bool = False, override_reason: str | None = None) -> Run:
    """Queue a run with its snapshot. Refused (422) when the rig cannot reach the profile or
    the model cannot run the job (``not_runnable``, naming the field), when the device is
    undersized (unless ``override_sizing``) or the job is predicted unstable (unless
    ``override_stability``); overrides are recorded in the snapshot (and audited by the
    route)."""
    job = jobs_svc.get(session, job_id)
    if job.retired:
        raise InvalidError([Issue(("job_id",), f"job {job_id} is retired")], where="path")
    # retired means out of service: no new run through an old job either
    for kind, model, key in (("profile", Profile, job.profile_id),
                             ("device", Device, job.device_id)):
        ref = session.get(model, key)
        if ref is not None and ref.retired:
            raise InvalidError([Issue(("job_id",), f"job {job_id} uses {kind} {key}, which is "
                                      f"retired (restore it, or edit the job)")],
                               where="path", type="retired")
    rig = _pick_rig(session, rig_name)
    jr = _job_run(session, job=job, rig=rig, control_rate_hz=control_rate_hz,
                  refuse_unreachable=True)
    assert jr.pressure_needed_bar is not None  # reachable: a finite need
    duration = expand(jr.setup.steps, jr.setup.profile.run_deg).duration_s
    _refuse_unrunnable(job, rig, _runnable(jr.setup)[1])
    checks = _checks(session, jr)
    overrides = _refuse_checks(checks, override_sizing=override_sizing,
                               override_stability=override_stability)
    checks = {**checks, "overridden": overrides,
              "override_reason": override_reason if overrides else None}
    snapshot = _snapshot(jr, duration_s=duration, checks=checks)
    run = Run(job_id=job.id, profile_id=job.profile_id, device_id=job.device_id, rig_id=rig.id,
              status="queued", strategy=job.strategy, operator=operator,
              software_version=SOFTWARE_VERSION, expected_duration_s=duration,
              snapshot=snapshot.stored(), queued_at=utcnow())
    session.add(run)
    session.flush()
    return run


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
    device: int | None = None
    profile: int | None = None
    profile_name: str | None = None
    job: int | None = None
    rig: str | None = None
    since: datetime | None = None
    until: datetime | None = None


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
    if f.since is not None:
        conds.append(Run.queued_at >= f.since)
    if f.until is not None:
        conds.append(Run.queued_at < f.until)
    # count(*), not count(id): an index without the id (any of the archive's) can answer it
    total = session.scalar(select(func.count()).select_from(Run).where(*conds)) or 0
    rows = session.scalars(select(Run).where(*conds).order_by(*order).limit(limit).offset(offset))
    return list(rows), total


def cancel(session: Session, run_id: int) -> Run:
    """A queued run is cancelled at once; a running one is asked to stop (its worker sees
    ``cancel_requested``); a finished one cannot be cancelled (409)."""
    now = utcnow()
    # conditional updates: a worker may claim the run between our read and our write
    done = session.execute(
        update(Run).where(Run.id == run_id, Run.status == "queued")
        .values(status="cancelled", finished_at=now, abort_reason="cancelled before it started")
        .execution_options(synchronize_session=False)
    ).rowcount
    if not done:
        session.execute(
            update(Run).where(Run.id == run_id, Run.status == "running")
            .values(cancel_requested=True).execution_options(synchronize_session=False)
        )
    session.expire_all()
    row = get(session, run_id)
    if row.status in TERMINAL_STATUSES and not done:
        raise ConflictError([Issue(("run_id",), f"run {run_id} is {row.status}; only a queued "
                                   "or running run can be cancelled")], where="path",
                            type="state")
    return row


def pick_rig(session: Session, rig_name: str | None) -> Rig:
    """The named rig, or the only registered one (422 naming the choices otherwise)."""
    return _pick_rig(session, rig_name)
