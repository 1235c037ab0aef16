"""Setting up a robustness campaign: the request validated against the model (every row's
extremes runnable, the profile reachable, an actuator for it, a sequence that expands) and
its definition planned, reading only; :func:`valverig.db.campaigns.store` writes it."""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError
from sqlalchemy.orm import Session

from valverig.db import campaigns as campaigns_db
from valverig.db import profiles as profiles_svc
from valverig.db import rigs as rigs_svc
from valverig.db.campaigns import PreparedCampaign
from valverig.db.common import issues_from_validation
from valverig.db.errors import InvalidError, invalid
from valverig.db.models import Campaign, Device, Job, Profile
from valverig.errors import Issue
from valverig.physics import campaign as pc
from valverig.physics.errors import PhysicsError, ProfileError, ReachError, SequenceError
from valverig.physics.parameters import ControllerSettings, RigParameters
from valverig.physics.profiles import BUILTIN_SCALES, builtin_profile, check_reach, fmt_number
from valverig.physics.sequence import expand
from valverig.snapshot import resolve_setup

DEFAULT_CHUNK_SIZE = 8
MAX_UNITS = 200_000


def _referenced(session: Session, model: type, key: int, field: str, kind: str) -> Any:
    row = session.get(model, key)
    if row is None:
        raise InvalidError([Issue((field,), f"{kind} {key} does not exist")])
    if getattr(row, "retired", False):
        raise InvalidError([Issue((field,), f"{kind} {key} is retired")])
    return row


def resolve_rows(perturbations: list[str | pc.PerturbationRow] | None
                 ) -> tuple[pc.PerturbationRow, ...]:
    """The campaign's rows: default row keys and custom rows, keys unique."""
    if perturbations is None:
        return pc.DEFAULT_ROWS
    if not perturbations:
        raise InvalidError([Issue(("perturbations",), "at least one perturbation row is needed")])
    by_key = {r.key: r for r in pc.DEFAULT_ROWS}
    out: list[pc.PerturbationRow] = []
    for i, p in enumerate(perturbations):
        if isinstance(p, str):
            if p not in by_key:
                raise InvalidError([Issue(("perturbations", i), f"unknown default row {p!r}; "
                                          "choose one of " + ", ".join(pc.DEFAULT_ROW_KEYS)
                                          + ", or give a custom row")])
            out.append(by_key[p])
        else:
            out.append(p)
    seen: set[str] = set()
    for i, r in enumerate(out):
        if r.key in seen:
            raise InvalidError([Issue(("perturbations", i, "key"),
                                      f"row key {r.key!r} appears twice")])
        seen.add(r.key)
    return tuple(out)


def _check_rows_runnable(definition: pc.CampaignDefinition) -> None:
    """Every row's extremes and both ends of its distribution give a run the model accepts
    (parameters in range, a reachable profile), so a campaign never fails on its own input
    half-way through."""
    from valverig.physics.simulate import prepare

    base = definition.base
    for i, (row, srow) in enumerate(zip(definition.rows, definition.study_rows, strict=True)):
        for s in definition.strategies:
            for f in (*row.extremes, row.low, row.high):
                try:
                    prepare(srow.apply(base, s, f))
                except (ValidationError, PhysicsError, ValueError, ZeroDivisionError,
                        OverflowError) as err:
                    reason = str(err).splitlines()[0] if str(err) else type(err).__name__
                    raise InvalidError([Issue(("perturbations", i), (
                        f"row {row.key!r}: factor {f} gives a run the model refuses "
                        f"({s}): {reason}"))]) from err


def create(session: Session, *, name: str, description: str = "", profile_id: int | None,
           builtin: str | None, device_id: int | None, job_id: int | None,
           strategies: list[str], perturbations: list[str | pc.PerturbationRow] | None,
           samples_per_row: int, seed: int, sequence: list[dict[str, Any]] | None,
           rig_name: str | None, rig_parameters: dict[str, Any] | None,
           chunk_size: int | None, control_rate_hz: float,
           created_by: str | None) -> Campaign:
    """:func:`prepare` and :func:`~valverig.db.campaigns.store` in the caller's transaction
    (status queued)."""
    prepared = prepare(
        session, description=description, profile_id=profile_id, builtin=builtin,
        device_id=device_id, job_id=job_id, strategies=strategies, perturbations=perturbations,
        samples_per_row=samples_per_row, seed=seed, sequence=sequence, rig_name=rig_name,
        rig_parameters=rig_parameters, chunk_size=chunk_size, control_rate_hz=control_rate_hz)
    return campaigns_db.store(session, prepared, name=name or prepared.default_name,
                              created_by=created_by)


def prepare(session: Session, *, description: str = "", profile_id: int | None,
            builtin: str | None, device_id: int | None, job_id: int | None,
            strategies: list[str], perturbations: list[str | pc.PerturbationRow] | None,
            samples_per_row: int, seed: int, sequence: list[dict[str, Any]] | None,
            rig_name: str | None, rig_parameters: dict[str, Any] | None,
            chunk_size: int | None, control_rate_hz: float) -> PreparedCampaign:
    """Validate a campaign and build its definition; reads only. InvalidError names the
    field of anything wrong."""
    job = None
    # the job's device model's simulation parameters, unless a device is named
    job_simulation: dict[str, Any] | None = None
    if job_id is not None:
        job = _referenced(session, Job, job_id, "job_id", "job")
        profile_id = job.profile_id if profile_id is None else profile_id
        device_id = job.device_id if device_id is None else device_id
        job_simulation = job.device_model.simulation
        if sequence is None:
            sequence = job.sequence
    if profile_id is not None and builtin is not None:
        raise InvalidError([Issue(("builtin_profile",), "give profile_id or builtin_profile, "
                                  "not both")])
    if profile_id is not None:
        prow = _referenced(session, Profile, profile_id, "profile_id", "profile")
        profile = profiles_svc.to_torque_profile(profiles_svc.get(session, prow.id))
    else:
        builtin = builtin or "paper-nominal"
        if builtin not in BUILTIN_SCALES:
            raise InvalidError([Issue(("builtin_profile",), f"unknown built-in profile "
                                      f"{builtin!r}; choose one of " + ", ".join(BUILTIN_SCALES))])
        profile = builtin_profile(builtin)
    simulation = job_simulation
    if device_id is not None:
        simulation = _referenced(session, Device, device_id, "device_id", "device").simulation
    rig = RigParameters()
    if rig_name is not None:
        names = rigs_svc.names(session)
        if rig_name not in names:
            raise InvalidError([Issue(("rig",), f"unknown rig {rig_name!r}; choose one of "
                                      + (", ".join(names) or "(none registered)"))])
        rig = rigs_svc.parameters_of(rigs_svc.get_by_name(session, rig_name))
    if rig_parameters:
        try:
            # JSON types, as every body (strict: `true` is no number, 4096.0 no count)
            rig = RigParameters.model_validate({**rig.model_dump(), **rig_parameters},
                                               strict=True)
        except ValidationError as err:
            raise InvalidError(issues_from_validation(err, "rig_parameters")) from err
        except TypeError as err:
            raise InvalidError([Issue(("rig_parameters",), str(err))]) from err
    try:
        check_reach(profile, rig)
    except ReachError as err:
        # None: no pressure reaches it (a dead centre of the rig inside the run, or a need
        # beyond floating point); the reason then says why
        needed = getattr(err, "pressure_needed_bar", None)
        issues = []
        for i in err.issues:
            if needed is not None:
                issues.append(Issue(("rig_parameters", "pressure_limit_bar"),
                                    f"the rig cannot reach the profile: it needs "
                                    f"{fmt_number(needed, 1)} bar, the limit is "
                                    f"{rig.pressure_limit_bar:g} bar ({i.reason})"))
            else:
                field = "pivot_y_m" if i.loc == ("rig", "pivot_y_m") else "pressure_limit_bar"
                issues.append(Issue(("rig_parameters", field),
                                    f"the rig cannot reach the profile: {i.reason}"))
        raise InvalidError(issues, type="rig_cannot_reach") from err
    try:
        seq = pc.normalise_sequence(sequence or [{"type": "stroke"}])
        # the actuator: the device's simulation parameters, else the default actuator sized
        # to the profile, as the CLI and the simulated rig do; a campaign runs the service's
        # controller defaults (a perturbation row varies them, not the job's overrides)
        setup = resolve_setup(strategy=strategies[0] if strategies else "pressure_limitation",
                              profile=profile, rig=rig, device_simulation=simulation,
                              controller=ControllerSettings(rate_hz=control_rate_hz),
                              sequence=seq)
        expand(setup.steps, profile.run_deg)
    except SequenceError as err:
        raise invalid(err, "sequence") from err
    except (ValidationError, TypeError) as err:
        raise InvalidError([Issue(("device_id",), f"device {device_id}: its simulation "
                                  f"parameters are not usable: {err}")]) from err
    except ProfileError as err:
        field = ("rig_parameters", "nominal_torque_nm") if rig_parameters and \
            "nominal_torque_nm" in rig_parameters else \
            ("profile_id",) if profile_id is not None else ("rig",)
        raise invalid(err, at=field, type="no_simulated_actuator") from err
    rows = resolve_rows(perturbations)
    try:
        definition = pc.CampaignDefinition(
            profile=profile.to_dict(), rig=setup.rig, positioner=setup.positioner,
            controller=setup.controller, sequence=seq,
            strategies=tuple(strategies), rows=rows, samples_per_row=samples_per_row, seed=seed)
        total = definition.total_units
    except ValidationError as err:
        raise InvalidError(issues_from_validation(err)) from err
    except (PhysicsError, ValueError) as err:
        raise InvalidError([Issue(("perturbations",), str(err))]) from err
    _check_rows_runnable(definition)
    if total > MAX_UNITS:
        raise InvalidError([Issue(("samples_per_row",), f"the campaign would simulate {total} "
                                  f"runs; at most {MAX_UNITS} are accepted")])
    return PreparedCampaign(
        description=description, profile_id=profile_id,
        builtin_profile=None if profile_id is not None else builtin, device_id=device_id,
        job_id=job.id if job is not None else None, strategies=list(strategies),
        samples_per_row=samples_per_row, seed=seed, chunk_size=chunk_size or DEFAULT_CHUNK_SIZE,
        total_units=total, definition=definition.model_dump(mode="json"))
