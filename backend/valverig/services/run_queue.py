"""Queueing a run: the unit under test (by serial, among the job's model's units, or
registered on the fly), the refusals (reach, runnable, sizing and stability unless
overridden) and the snapshot of what it will run with, copied now so that later edits never
change it. A lot queues one run per serial with the checks made once (:func:`queue_lot`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy.orm import Session

from valverig.criteria import Criteria
from valverig.db import devices as devices_svc
from valverig.db import jobs as jobs_svc
from valverig.db import runs as runs_db
from valverig.db.errors import InvalidError
from valverig.db.models import Device, Job, Lot, LotRun, Profile, Run, utcnow
from valverig.errors import Issue
from valverig.physics.sequence import expand
from valverig.physics.sizing import DEFAULT_SAFETY_FACTOR
from valverig.snapshot import DevicePart, JobPart, ProfilePart, RigPart, RunSnapshot, SequencePart
from valverig.validity import ValidityLimits
from valverig.version import SOFTWARE_VERSION

from .job_checks import JobRun, checks_of, job_run, refuse_checks, refuse_unrunnable, runnable_check


@dataclass(frozen=True)
class Prepared:
    """A job's run on a rig, checked once: what every run queued from it shares."""

    jr: JobRun
    duration_s: float
    checks: dict[str, Any]


@dataclass
class Units:
    """The units found for serials, and those registered on the fly (to audit)."""

    units: list[Device] = field(default_factory=list)
    registered: list[Device] = field(default_factory=list)


def _snapshot(prep: Prepared, unit: Device) -> RunSnapshot:
    """What the run will run with, copied now so that later edits never change it."""
    jr = prep.jr
    job, prow, model, rig, setup = jr.job, jr.profile_row, jr.device_model, jr.rig, jr.setup
    criteria = Criteria.model_validate(job.criteria)
    return RunSnapshot(
        software_version=SOFTWARE_VERSION, strategy=job.strategy,
        job=JobPart(id=job.id, name=job.name, revision=job.revision),
        profile=ProfilePart(id=prow.id, version=prow.version, run_deg=prow.run_deg,
                            max_torque_nm=prow.max_torque_nm, six_points_nm=prow.six_points_nm,
                            **setup.profile.to_dict()),
        device=DevicePart(
            id=unit.id, serial=unit.serial, revision=unit.revision,
            device_model_id=model.id, device_model_revision=model.revision,
            model=model.model, manufacturer=model.manufacturer,
            actuator_type=model.actuator_type, rated_torque_nm=model.rated_torque_nm,
            max_allowable_torque_nm=model.max_allowable_torque_nm,
            supply_pressure_bar=model.supply_pressure_bar, simulation=model.simulation),
        sequence=SequencePart(steps=job.sequence, duration_s=prep.duration_s),
        criteria=criteria.model_dump(mode="json", exclude_none=True),
        criteria_text=[str(c) for c in criteria.items()],
        controller=setup.controller, controller_overrides=job.controller_overrides,
        rig=RigPart(id=rig.id, name=rig.name, simulated=rig.simulated, parameters=setup.rig,
                    validity_limits=ValidityLimits.model_validate(rig.validity_limits or {})),
        pressure_needed_bar=jr.pressure_needed_bar,
        safety_factor=job.safety_factor if job.safety_factor is not None
        else DEFAULT_SAFETY_FACTOR,
        checks=prep.checks, calibration=prep.checks["calibration"],
        golden_run_id=job.golden_run_id)


def queueable_job(session: Session, job_id: int) -> Job:
    """The job, refused (422) when it, its profile or its device model is retired."""
    job = jobs_svc.get(session, job_id)
    if job.retired:
        raise InvalidError([Issue(("job_id",), f"job {job_id} is retired")], where="path")
    # retired means out of service: no new run through an old job either
    profile = session.get(Profile, job.profile_id)
    for kind, ref, key in (("profile", profile, job.profile_id),
                           ("device model", job.device_model, job.device_model_id)):
        if ref is not None and ref.retired:
            raise InvalidError([Issue(("job_id",), f"job {job_id} uses {kind} {key}, which is "
                                      f"retired (restore it, or edit the job)")],
                               where="path", type="retired")
    return job


def unit_for(session: Session, job: Job, serial: str | None, *, register: bool,
             found: Units, at: tuple[str | int, ...] = ("serial",)) -> Device:
    """The unit a run of ``job`` tests: the one whose serial reads as ``serial`` among the
    job's model's units, else a new unit of that model when ``register`` (collected in
    ``found.registered``); without a serial, the unit the job pins. 422 at ``at``: no serial
    and no pinned unit, a serial of another model's unit (naming both models), a retired
    unit, an unknown serial when units are not registered on the fly."""
    model = job.device_model
    if serial is None:
        if job.device_id is None:
            raise InvalidError([Issue(at, f"Field required: job {job.id} tests device model "
                                      f"{model.id} ({model.model!r}) and pins no unit: give "
                                      "the serial of the unit under test")], type="missing")
        unit = session.get(Device, job.device_id)
        assert unit is not None  # the foreign key guarantees it
    else:
        problem = devices_svc.serial_problem(serial.strip())
        if problem:
            raise InvalidError([Issue(at, problem)])
        existing = devices_svc.find(session, serial)
        if existing is None:
            if not register:
                raise InvalidError([Issue(at, f"no unit has the serial {serial.strip()!r}, and "
                                          "this lab does not register units on the fly "
                                          "(VALVERIG_REGISTER_UNITS_ON_THE_FLY=false): "
                                          f"register it with POST /devices (device_model_id "
                                          f"{model.id}) first")], type="unknown_serial")
            unit = devices_svc.register(session, serial=serial, device_model=model)
            found.registered.append(unit)
            found.units.append(unit)
            return unit
        unit = existing
        if unit.device_model_id != model.id:
            other = unit.device_model
            raise InvalidError(
                [Issue(at, f"serial {unit.serial!r} is device {unit.id}, a unit of device "
                       f"model {other.id} ({other.model!r}); job {job.id} tests device model "
                       f"{model.id} ({model.model!r})")], type="wrong_model",
                ctx={"device_id": unit.id, "device_model_id": other.id,
                     "job_device_model_id": model.id})
    if unit.retired:
        raise InvalidError([Issue(at, f"device {unit.id} ({unit.serial!r}) is retired "
                                  "(restore it to test it)")], type="retired")
    found.units.append(unit)
    return unit


def prepare(session: Session, job: Job, *, rig_name: str | None, control_rate_hz: float,
            override_sizing: bool = False, override_stability: bool = False,
            override_reason: str | None = None) -> Prepared:
    """The checks of a run of ``job`` on the rig, made once. Refused (422) when the rig
    cannot reach the profile or the model cannot run the job (``not_runnable``, naming the
    field), when the device model is undersized (unless ``override_sizing``) or the job is
    predicted unstable (unless ``override_stability``); overrides are recorded in the
    checks (and audited by the route)."""
    rig = runs_db.pick_rig(session, rig_name)
    jr = job_run(session, job=job, rig=rig, control_rate_hz=control_rate_hz,
                 refuse_unreachable=True)
    assert jr.pressure_needed_bar is not None  # reachable: a finite need
    duration = expand(jr.setup.steps, jr.setup.profile.run_deg).duration_s
    refuse_unrunnable(job, rig, runnable_check(jr.setup)[1])
    checks = checks_of(session, jr)
    overrides = refuse_checks(checks, override_sizing=override_sizing,
                              override_stability=override_stability)
    checks = {**checks, "overridden": overrides,
              "override_reason": override_reason if overrides else None}
    return Prepared(jr=jr, duration_s=duration, checks=checks)


def queue_unit(session: Session, prep: Prepared, unit: Device, *, operator: str | None,
               lot: Lot | None = None, position: int | None = None) -> Run:
    """Queue the prepared run for ``unit`` (in ``lot`` at ``position``)."""
    job, rig = prep.jr.job, prep.jr.rig
    run = Run(job_id=job.id, profile_id=job.profile_id, device_id=unit.id, rig_id=rig.id,
              status="queued", strategy=job.strategy, operator=operator,
              software_version=SOFTWARE_VERSION, expected_duration_s=prep.duration_s,
              snapshot=_snapshot(prep, unit).stored(), queued_at=utcnow())
    session.add(run)
    session.flush()
    if lot is not None:
        assert position is not None
        session.add(LotRun(run_id=run.id, lot_id=lot.id, position=position))
        session.flush()
        session.expire(run, ["lot_entry"])
    return run


def queue(session: Session, *, job_id: int, rig_name: str | None, control_rate_hz: float,
          operator: str | None = None, serial: str | None = None,
          register_units: bool = True, found: Units | None = None,
          override_sizing: bool = False, override_stability: bool = False,
          override_reason: str | None = None) -> Run:
    """Queue a run of the job for the unit with ``serial`` (:func:`unit_for`; none: the
    unit the job pins) with its snapshot, after the checks of :func:`prepare`."""
    job = queueable_job(session, job_id)
    unit = unit_for(session, job, serial, register=register_units,
                    found=found if found is not None else Units())
    prep = prepare(session, job, rig_name=rig_name, control_rate_hz=control_rate_hz,
                   override_sizing=override_sizing, override_stability=override_stability,
                   override_reason=override_reason)
    return queue_unit(session, prep, unit, operator=operator)


def queue_lot(session: Session, *, job_id: int, serials: Sequence[str], name: str | None,
              rig_name: str | None, control_rate_hz: float, operator: str | None = None,
              register_units: bool = True, found: Units | None = None,
              override_sizing: bool = False, override_stability: bool = False,
              override_reason: str | None = None) -> tuple[Lot, list[Run]]:
    """A lot: one run per serial, in order, all or nothing (the caller's transaction rolls
    back on any error; a serial's error names it at ``("serials", index)``)."""
    first: dict[str, int] = {}
    for i, serial in enumerate(serials):
        j = first.setdefault(devices_svc.serial_key(serial), i)
        if j != i:
            raise InvalidError([Issue(("serials", i), f"{serial.strip()!r} is serials[{j}] "
                                      f"({serials[j].strip()!r}) again: a lot tests each unit "
                                      "once (serials are compared ignoring case and Unicode "
                                      "compatibility forms)")], type="duplicate",
                               ctx={"first_index": j})
    job = queueable_job(session, job_id)
    found = found if found is not None else Units()
    units = [unit_for(session, job, s, register=register_units, found=found,
                      at=("serials", i)) for i, s in enumerate(serials)]
    prep = prepare(session, job, rig_name=rig_name, control_rate_hz=control_rate_hz,
                   override_sizing=override_sizing, override_stability=override_stability,
                   override_reason=override_reason)
    default = f": {len(units)} units"
    lot = Lot(name=name or job.name[:200 - len(default)] + default, job_id=job.id,
              rig_id=prep.jr.rig.id, size=len(units), created_by=operator,
              created_at=utcnow())
    session.add(lot)
    session.flush()
    runs = [queue_unit(session, prep, u, operator=operator, lot=lot, position=i)
            for i, u in enumerate(units)]
    return lot, runs

