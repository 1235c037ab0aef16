"""Queueing a run: the refusals (reach, runnable, sizing and stability unless overridden) and
the snapshot of what it will run with, copied now so that later edits never change it."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from valverig.criteria import Criteria
from valverig.db import jobs as jobs_svc
from valverig.db import runs as runs_db
from valverig.db.errors import InvalidError
from valverig.db.models import Device, Profile, Run, utcnow
from valverig.errors import Issue
from valverig.physics.sequence import expand
from valverig.physics.sizing import DEFAULT_SAFETY_FACTOR
from valverig.snapshot import DevicePart, JobPart, ProfilePart, RigPart, RunSnapshot, SequencePart
from valverig.validity import ValidityLimits
from valverig.version import SOFTWARE_VERSION

from .job_checks import JobRun, checks_of, job_run, refuse_checks, refuse_unrunnable, runnable_check


def _snapshot(jr: JobRun, *, duration_s: float, checks: dict[str, Any]) -> RunSnapshot:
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
        rig=RigPart(id=rig.id, name=rig.name, simulated=rig.simulated, parameters=setup.rig,
                    validity_limits=ValidityLimits.model_validate(rig.validity_limits or {})),
        pressure_needed_bar=jr.pressure_needed_bar,
        safety_factor=job.safety_factor if job.safety_factor is not None
        else DEFAULT_SAFETY_FACTOR,
        checks=checks, calibration=checks["calibration"], golden_run_id=job.golden_run_id)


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
    snapshot = _snapshot(jr, duration_s=duration, checks=checks)
    run = Run(job_id=job.id, profile_id=job.profile_id, device_id=job.device_id, rig_id=rig.id,
              status="queued", strategy=job.strategy, operator=operator,
              software_version=SOFTWARE_VERSION, expected_duration_s=duration,
              snapshot=snapshot.stored(), queued_at=utcnow())
    session.add(run)
    session.flush()
    return run
