"""A run's snapshot, typed and versioned, and the one set-up of a run that the service, the
control worker, the simulated rig node and tests share.

The snapshot is copied when the run is queued (:mod:`valverig.db.runs`): the profile
version, the device (with its simulation parameters, if any), the rig's parameters, the
job's sequence, criteria and controller settings, the checks made and the rig's calibration
state. It is stored as JSON on the run row, and :class:`RunSnapshot` is that JSON's one
description: :meth:`RunSnapshot.stored` writes it, :func:`read_snapshot` reads any version
stored so far (upgrading older ones) into the current model.

:func:`resolve_setup` is the one rule that turns a job's parts into what the physics runs
(:class:`RunSetup`): the positioner model is the device's simulation parameters or, without
them, the default actuator sized to the profile; the sequence is parsed once. The queue
checks, campaigns and :func:`run_spec` (the worker and the simulated node) all call it, so a
lockstep run and an offline simulation of the same snapshot give the same numbers.

Versions: 1 is what the service wrote since runs were first stored; 2 (device models,
issue 17) adds, in ``device``, the unit's model: ``device_model_id`` and
``device_model_revision`` (the unit's own ``id``, ``serial`` and ``revision`` as in 1; the
type fields are the model's). A version 1 snapshot reads as version 2 with those two null
(unknown then: migration 0011 made each device of then a model with the device's id). A
snapshot without ``snapshot_version`` (hand-written ones in tests and scripts) is read as
version 1, its sequence allowed as a bare list of steps. ``golden_run_id`` (issue 17) and
``rig.validity_limits`` (issue 18) are optional keys, written only when set.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from .physics import ControllerSettings, PositionerParameters, RigParameters
from .physics.default_actuator import default_positioner
from .physics.profiles import TorqueProfile, profile_from_dict
from .physics.record import SimOptions
from .physics.sequence import Step, parse_sequence
from .physics.simulate import RunSpec
from .validity import ValidityLimits

SNAPSHOT_VERSION = 2


class SnapshotError(ValueError):
    """A stored snapshot this code cannot read (a version newer than the code)."""


class _Part(BaseModel):
    # what was stored is read back as it was: unknown keys are an error, not silently lost
    model_config = ConfigDict(extra="forbid")


class JobPart(_Part):
    """The job the run was queued from, at its revision then."""

    id: int
    name: str
    revision: int


class Curve(_Part):
    """One run of the profile: opening angle (0 = closed) and the resisting torque."""

    angle_deg: list[float]
    torque_nm: list[float]


class ProfilePart(_Part):
    """The profile version: its curves (the REST shape) and the figures stored with it."""

    id: int | None = None
    version: int | None = None
    name: str
    description: str = ""
    valve_type: str | None = "ball"
    run_deg: float | None = None
    max_torque_nm: float | None = None
    six_points_nm: dict[str, Any] | None = None
    opening: Curve
    closing: Curve

    def torque_profile(self) -> TorqueProfile:
        return profile_from_dict(self.model_dump(include={"name", "description", "valve_type",
                                                          "opening", "closing"}))


class DevicePart(_Part):
    """The device under test: the unit (``id``, ``serial``, ``revision``) and its model
    (``device_model_id``, ``device_model_revision`` since version 2; the type fields) and, if
    it has them, the model's simulation parameters as stored (a partial set is filled with
    defaults when read)."""

    id: int | None = None
    serial: str | None = None
    device_model_id: int | None = None
    device_model_revision: int | None = None
    model: str | None = None
    manufacturer: str | None = None
    actuator_type: str | None = None
    rated_torque_nm: float | None = None
    max_allowable_torque_nm: float | None = None
    supply_pressure_bar: float | None = None
    simulation: dict[str, Any] | None = None
    revision: int | None = None


class SequencePart(_Part):
    """The job's sequence as the job held it, and its expanded duration."""

    steps: list[dict[str, Any]]
    duration_s: float | None = None


class RigPart(_Part):
    """The rig the run was queued for, with its parameters then."""

    id: int | None = None
    name: str | None = None
    simulated: bool = False
    parameters: RigParameters = Field(default_factory=RigParameters)
    # the limits the run's validity is judged by (issue 18; None in snapshots stored
    # before: the defaults)
    validity_limits: ValidityLimits | None = None


class RunSnapshot(_Part):
    """What a run ran with, as stored on its row (``runs.snapshot``, JSON)."""

    snapshot_version: Literal[2] = SNAPSHOT_VERSION
    software_version: str | None = None
    # the CAN protocol's version; the service that writes snapshots knows no CAN (db never
    # imports bus), so it is null in every snapshot stored so far, and the REST contract
    # keeps the key
    dbc_version: str | None = None
    strategy: str
    job: JobPart | None = None
    profile: ProfilePart
    device: DevicePart = Field(default_factory=DevicePart)
    sequence: SequencePart
    criteria: dict[str, Any] | None = None
    criteria_text: list[str] = Field(default_factory=list)
    controller: ControllerSettings = Field(default_factory=ControllerSettings)
    controller_overrides: dict[str, Any] = Field(default_factory=dict)
    rig: RigPart = Field(default_factory=RigPart)
    pressure_needed_bar: float | None = None
    safety_factor: float | None = None
    # set when the run is queued: the job checks (with what was overridden) and the rig's
    # calibration state
    checks: dict[str, Any] | None = None
    calibration: dict[str, Any] | None = None
    # the job's golden run when the run was queued (issue 17, item 5): the worker compares
    # the run's torque-angle signature with that run's (signature_deviation_pct). Absent from
    # what is stored when there is none, so snapshots stored before keep reading as they were
    golden_run_id: int | None = Field(None, exclude_if=lambda v: v is None)

    def stored(self) -> dict[str, Any]:
        """The JSON stored on the run row."""
        out = self.model_dump(mode="json")
        if out["rig"].get("validity_limits") is None:
            del out["rig"]["validity_limits"]  # as snapshots before it: nothing was set
        return out

    def setup(self) -> RunSetup:
        """The run's set-up (:func:`resolve_setup`) as the simulated rig runs it: the device's
        model, else the default actuator sized to the profile."""
        return resolve_setup(strategy=self.strategy, profile=self.profile.torque_profile(),
                             rig=self.rig.parameters, device_simulation=self.device.simulation,
                             controller=self.controller, sequence=self.sequence.steps)

    @property
    def device_simulated(self) -> bool:
        """Whether the run simulates the device: a simulated rig runs a positioner model even
        without the device's own parameters."""
        return self.rig.simulated or bool(self.device.simulation)


def _unversioned(data: Mapping[str, Any]) -> dict[str, Any]:
    """A snapshot without ``snapshot_version`` as version 1 (the sequence may be a bare
    list of steps)."""
    out = dict(data)
    if isinstance(out.get("sequence"), list):
        out["sequence"] = {"steps": out["sequence"]}
    out["snapshot_version"] = 1
    return out


def read_snapshot(data: RunSnapshot | Mapping[str, Any]) -> RunSnapshot:
    """A stored snapshot of any version as the current :class:`RunSnapshot`. Raises
    :class:`SnapshotError` for a version newer than this code, pydantic's ValidationError
    for one that is not a snapshot."""
    if isinstance(data, RunSnapshot):
        return data
    version = data.get("snapshot_version")
    if version is None:
        data, version = _unversioned(data), 1
    elif not isinstance(version, int) or not 1 <= version <= SNAPSHOT_VERSION:
        raise SnapshotError(f"snapshot version {version!r} is not one this valverig reads "
                            f"(1 to {SNAPSHOT_VERSION}); upgrade valverig")
    if version == 1:
        data = _version_1(data)
    return RunSnapshot.model_validate(data)


def _version_1(data: Mapping[str, Any]) -> dict[str, Any]:
    """Version 1 as version 2: the same, the unit's model unknown (null)."""
    return {**data, "snapshot_version": 2}


@dataclass(frozen=True)
class RunSetup:
    """What the physics runs for a job: the parts resolved once (:func:`resolve_setup`)."""

    strategy: str
    profile: TorqueProfile
    rig: RigParameters
    # None: no model of the device (a real rig, a device without simulation parameters)
    positioner: PositionerParameters | None
    own_positioner: bool  # the device's own simulation parameters, not the default actuator
    controller: ControllerSettings
    steps: list[Step]

    def run_spec(self, *, seed: int = 1) -> RunSpec:
        """The simulated run (``valverig simulate``'s RunSpec) with noise seed ``seed``."""
        if self.positioner is None:
            raise ValueError("the run has no positioner model to simulate")
        return RunSpec(strategy=self.strategy, profile=self.profile, rig=self.rig,
                       positioner=self.positioner, controller=self.controller,
                       sequence=self.steps, options=SimOptions(seed=seed))


def controller_settings(control_rate_hz: float, overrides: Mapping[str, Any]
                        ) -> ControllerSettings:
    """The controller a job runs with: the defaults at the service's control rate, then the
    job's overrides (which may set the rate too)."""
    return ControllerSettings(**{"rate_hz": control_rate_hz, **overrides})


def resolve_setup(*, strategy: str, profile: TorqueProfile, rig: RigParameters,
                  device_simulation: Mapping[str, Any] | None, controller: ControllerSettings,
                  sequence: Sequence[Any], model_default: bool = True) -> RunSetup:
    """The set-up of a run. The positioner model is the device's simulation parameters;
    without them, the default actuator sized to the profile
    (:func:`~valverig.physics.default_actuator.default_positioner`, what ``valverig
    simulate`` runs) when ``model_default`` (a simulated rig), else none.

    Raises SequenceError (the sequence), pydantic's ValidationError (the device's simulation
    parameters) and ProfileError (no default actuator for the profile), in that order."""
    steps = parse_sequence(list(sequence))
    positioner: PositionerParameters | None
    if device_simulation:
        positioner = PositionerParameters.model_validate(dict(device_simulation))
    elif model_default:
        positioner = default_positioner(profile, rig)
    else:
        positioner = None
    return RunSetup(strategy=strategy, profile=profile, rig=rig, positioner=positioner,
                    own_positioner=bool(device_simulation), controller=controller, steps=steps)


def run_spec(snapshot: RunSnapshot | Mapping[str, Any], *, seed: int = 1) -> RunSpec:
    """The RunSpec of a run's snapshot: controllers, sequence, rig; the positioner model is
    the device's simulation parameters, or (a device without them) the default actuator
    sized to the profile, the one the job checks and ``valverig simulate`` use."""
    return read_snapshot(snapshot).setup().run_spec(seed=seed)

