"""The checks of a run of a job on a rig, made before it is queued (issue 7, issue 14): whether
the rig reaches the profile within its pressure limit, whether the model can run it at all,
the device's sizing against the profile, the coupled stability of rig and positioner, the
rig's calibration state; and which of them refuse the run.

The job's parts are read once (:func:`job_run`) into the set-up the physics runs
(:func:`valverig.snapshot.resolve_setup`); the checks and the queue share it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from valverig.db import calibrations as cal_svc
from valverig.db import profiles as profiles_svc
from valverig.db import rigs as rigs_svc
from valverig.db.errors import InvalidError, invalid
from valverig.db.models import Device, DeviceModel, Job, Profile, Rig
from valverig.errors import Issue
from valverig.physics.errors import ProfileError, ReachError
from valverig.physics.parameters import PositionerParameters, RigParameters
from valverig.physics.profiles import TorqueProfile, check_reach
from valverig.physics.runnable import run_issues
from valverig.physics.sequence import NOMINAL_SPEED_DEG_S, RAMP, expand
from valverig.physics.sizing import DEFAULT_SAFETY_FACTOR, sizing_check
from valverig.physics.stability import stability_check
from valverig.snapshot import RunSetup, controller_settings, resolve_setup


@dataclass(frozen=True)
class JobRun:
    """A run of ``job`` on ``rig``, its parts read once: the profile version, the device model
    (the type data every check uses), the unit the job pins (None: none), the rig's
    parameters and the set-up the physics runs (:func:`valverig.snapshot.resolve_setup`)."""

    job: Job
    rig: Rig
    profile_row: Profile
    device_model: DeviceModel
    pinned_unit: Device | None
    setup: RunSetup
    # the pressure the profile needs, and why the rig cannot reach it (None: it can)
    pressure_needed_bar: float | None
    unreachable: ReachError | None


def job_run(session: Session, *, job: Job, rig: Rig, control_rate_hz: float,
            refuse_unreachable: bool = False) -> JobRun:
    """The parts of a run of ``job`` on ``rig``. The positioner model is the device model's
    simulation parameters; on a simulated rig without them, the default actuator scaled to
    the profile (what the simulated node runs); none on a real rig without them. 422
    ``no_simulated_actuator`` when there is no default actuator for the profile; with
    ``refuse_unreachable``, 422 ``rig_cannot_reach`` before that (queueing)."""
    prow = profiles_svc.get(session, job.profile_id)
    profile = profiles_svc.to_torque_profile(prow)
    model = job.device_model
    unit = None if job.device_id is None else session.get(Device, job.device_id)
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
            device_simulation=model.simulation,
            controller=controller_settings(control_rate_hz, job.controller_overrides),
            sequence=job.sequence, model_default=rig.simulated)
    except ProfileError as err:
        raise invalid(err, at=("job_id",), says=f"job {job.id}: ", where="path",
                      type="no_simulated_actuator") from err
    return JobRun(job=job, rig=rig, profile_row=prow, device_model=model, pinned_unit=unit,
                  setup=setup, pressure_needed_bar=needed, unreachable=unreachable)


# where a physics.runnable issue lies, as the job's fields: its device model's simulation
# parameters, its controller overrides, its profile; the rig's parameters are the rig's
_RUNNABLE_FIELDS = {"positioner": ("device_model_id", "simulation"),
                    "controller": ("controller_overrides",), "profile": ("profile_id",)}


def runnable_check(setup: RunSetup) -> tuple[dict[str, Any], list[Issue]]:
    """Whether the model can run the job (:mod:`valverig.physics.runnable`): the checks'
    ``runnable`` entry ``{ok, reasons, fields}`` and the issues, located in the job's fields
    (``("job_id", "device_model_id", "simulation", NAME)``) or the rig's (``("rig", "parameters",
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


def refuse_unrunnable(job: Job, rig: Rig, issues: list[Issue]) -> None:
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


def checks_of(session: Session, jr: JobRun) -> dict[str, Any]:
    """The job checks of :func:`job_checks`, from the parts read once."""
    setup, device = jr.setup, jr.device_model
    sf = jr.job.safety_factor if jr.job.safety_factor is not None else DEFAULT_SAFETY_FACTOR
    sizing = sizing_check(setup.profile.six_points(), rated_torque_nm=device.rated_torque_nm,
                          max_allowable_torque_nm=device.max_allowable_torque_nm,
                          safety_factor=sf).to_dict()
    runnable, _ = runnable_check(setup)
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
    return checks_of(session, job_run(session, job=job, rig=rig,
                                      control_rate_hz=control_rate_hz))


def refuse_checks(checks: dict[str, Any], *, override_sizing: bool,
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
