"""A run's stored snapshot as the physics package describes the run: the one reading of it
that the control worker, the simulated rig node and tests share.

The snapshot is copied when the run is queued (``valverig.db.runs.build_snapshot``): the
profile version, the device (with its simulation parameters, if any), the rig's parameters,
the job's sequence, criteria and controller settings. :func:`run_spec` turns it into the
:class:`~valverig.physics.simulate.RunSpec` that ``valverig simulate`` runs, so a lockstep
run and an offline simulation of the same snapshot give the same numbers.
"""

from __future__ import annotations

from typing import Any

from .physics import ControllerSettings, PositionerParameters, RigParameters
from .physics.default_actuator import default_positioner
from .physics.profiles import profile_from_dict
from .physics.record import SimOptions
from .physics.sequence import parse_sequence
from .physics.simulate import RunSpec


def run_spec(snapshot: dict[str, Any], *, seed: int = 1) -> RunSpec:
    """The RunSpec of a run's snapshot: controllers, sequence, rig; the positioner model is
    the device's simulation parameters, or (a device without them) the default actuator
    sized to the profile, the one the job checks and ``valverig simulate`` use."""
    prof = profile_from_dict(snapshot["profile"])
    dev = snapshot.get("device") or {}
    sim = dev.get("simulation")
    rig_part = snapshot.get("rig") or {}
    rig = RigParameters(**rig_part["parameters"]) if "parameters" in rig_part else (
        RigParameters())
    positioner = PositionerParameters(**sim) if sim else default_positioner(prof, rig)
    ctrl = ControllerSettings(**snapshot.get("controller", {}))
    seq_part = snapshot["sequence"]
    steps = seq_part["steps"] if isinstance(seq_part, dict) else seq_part
    return RunSpec(strategy=snapshot["strategy"], profile=prof, rig=rig, positioner=positioner,
                   controller=ctrl, sequence=parse_sequence(steps),
                   options=SimOptions(seed=seed))


def rig_name(snapshot: dict[str, Any]) -> str | None:
    """The rig the run was queued for."""
    return (snapshot.get("rig") or {}).get("name")
