"""valverig.physics: pure numerics of the rig, the positioner under test and both torque
controllers (no I/O, no web, no database). See physics.md for the equations cited."""

from .parameters import STRATEGIES, ControllerSettings, PositionerParameters, RigParameters
from .profiles import TorqueProfile, builtin_names, builtin_profile, load_profile
from .record import SimOptions
from .sequence import default_sequence, expand, parse_sequence
from .simulate import RunSpec, SimResult, simulate, simulate_batch

__all__ = [
    "STRATEGIES", "ControllerSettings", "PositionerParameters", "RigParameters", "RunSpec",
    "SimOptions", "SimResult", "TorqueProfile", "builtin_names", "builtin_profile",
    "default_sequence", "expand", "load_profile", "parse_sequence", "simulate",
    "simulate_batch",
]
