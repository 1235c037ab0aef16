"""Whether the model can run a job: inputs that each pass their own validation but that the
simulator and the simulated rig node cannot take together.

Every parameter is validated alone, against its range (:mod:`.parameters`, :mod:`.profiles`,
:mod:`.sequence`). A run needs more than that; :func:`run_issues` checks, in this order:

1. the emulation floor: the profile's maximum torque is at least M_min of
   :func:`.emulation_range.min_emulated_torque_nm` (what the rig resolves and emulates; zero
   or a denormal torque leaves the model without a torque class s_M, which divides);
2. a control period of a whole number of plant steps, T_c = n_sub h (physics.md sec. 8.5;
   :func:`.record.build_record` refuses anything else);
3. no subnormal parameter: a value below the smallest normal double (2.2e-308) has lost its
   precision, and in SI units (5e-324 L is 0 m³) or divided by, it under- or overflows;
4. the model's own set-up, evaluated once: :func:`.simulate.run_start` (the shared initial
   state of sec. 8.6, its derivatives, the first measurement, the controllers' start, which
   the simulated rig node computes too) raises nothing, leaves every state finite and the
   rig angle within |α| <= 3 rad, the simulator's own test for a diverged run. A coupling so
   soft that its initial twist under Mref(0) is that large fails here.

That is what can be checked without running. A plant stiff enough to diverge later in a run
is caught while it runs: the control worker aborts that run, never itself.

Each :class:`~.errors.Issue` names the input to blame: ``("profile", "torque_nm")``,
``("controller", NAME)``, ``("positioner", NAME)``, ``("rig", NAME)``; the service maps them
to the job's fields. A set-up that fails is blamed on each parameter whose default value alone
makes it pass.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from pydantic import BaseModel

from .controllers.common import NC
from .emulation_range import MIN_TORQUE_STEPS, min_emulated_torque_nm
from .errors import Issue
from .parameters import ControllerSettings, PositionerParameters, RigParameters
from .plant import new_discrete
from .profiles import TorqueProfile, fmt_number
from .record import FIELDS, SimOptions, build_record, profile_arrays
from .sensors import IO_TORQUE, new_rng
from .simulate import NL, run_start
from .state import NM, NU, NX, X_ALPHA

SMALLEST_NORMAL = sys.float_info.min  # 2.2250738585072014e-308
DIVERGED_RAD = 3.0  # |α| beyond this: diverged (the test of simulate.run_periods)
# the controller's rate is checked by rule 2 and left to the service's setting otherwise
_NOT_BLAMED = frozenset({"rate_hz"})


def run_issues(*, strategy: str, profile: TorqueProfile, rig: RigParameters,
               positioner: PositionerParameters, controller: ControllerSettings,
               own_positioner: bool = True, options: SimOptions | None = None) -> list[Issue]:
    """Why the model cannot run ``profile`` with these parameters (empty: it can).

    ``own_positioner`` is False when ``positioner`` is the default actuator sized to the
    profile (:func:`.default_actuator.default_positioner`): its parameters are then nobody's
    input, and what fails with it is blamed on the profile."""
    options = options or SimOptions()
    floor = min_emulated_torque_nm(rig, profile.run_deg)
    peak = profile.max_torque_nm
    if not (math.isfinite(peak) and peak >= floor):
        return [Issue(("profile", "torque_nm"), (
            f"the profile peaks at {fmt_number(peak, 2)} N·m, below the "
            f"{fmt_number(floor, 2)} N·m this rig can emulate: the larger of "
            f"{MIN_TORQUE_STEPS} steps of its {IO_TORQUE[0]:g} N·m torque resolution and its "
            f"own friction floor ({rig.seal_friction_kinetic_n:g} N seal friction on the "
            "shortest lever arm)"))]
    if not _whole_plant_steps(controller.rate_hz, options.dt_s):
        return [Issue(("controller", "rate_hz"), (
            f"{controller.rate_hz:g} Hz: the control period must be a whole number of the "
            f"plant's {options.dt_s * 1e3:g} ms steps (e.g. 100, 200, 250, 500 or 1000 Hz)"))]
    groups: list[tuple[str, BaseModel]] = [("rig", rig), ("controller", controller)]
    if own_positioner:
        groups.insert(1, ("positioner", positioner))
    issues = [Issue((group, name), (
        f"{value!r} is a subnormal number (below {SMALLEST_NORMAL:.4g}): it has lost its "
        "precision, and the model's arithmetic on it under- or overflows"))
        for group, model in groups for name, value in _floats(model)
        if 0.0 < abs(value) < SMALLEST_NORMAL]
    if issues:
        return issues
    failure = setup_failure(strategy=strategy, profile=profile, rig=rig, positioner=positioner,
                            controller=controller, options=options)
    if failure is None:
        return []
    blamed = _blame(strategy, profile, rig, positioner, controller, options, own_positioner)
    if blamed:
        return [Issue((group, name), (
            f"{value!r}: the model cannot start a run with it ({failure}); with the default "
            f"{default!r} it can")) for group, name, value, default in blamed]
    return [Issue(("positioner",) if own_positioner else ("profile",), (
        f"the model cannot start a run with these parameters: {failure}"))]


def setup_failure(*, strategy: str, profile: TorqueProfile, rig: RigParameters,
                  positioner: PositionerParameters, controller: ControllerSettings,
                  options: SimOptions) -> str | None:
    """Why the model's set-up (rule 4 of the module doc) fails, in words; None if it works."""
    try:
        rec = build_record(strategy=strategy, rig=rig, positioner=positioner,
                           controller=controller, profile=profile, options=options)
        bad = [f for f in FIELDS if not math.isfinite(float(rec[f]))]
        if bad:
            return "non-finite model parameters: " + ", ".join(bad[:5])
        x, d, m, u, pending = np.zeros(NX), new_discrete(), np.zeros(NM), np.zeros(NU), \
            np.zeros(NU)
        cs, loop, scratch = np.zeros(NC), np.zeros(NL), np.zeros((6, NX))
        with np.errstate(all="ignore"):
            run_start(rec, *profile_arrays(profile), new_rng(options.seed), x, d, m, u, pending,
                      cs, loop, scratch)
    except (ArithmeticError, ValueError) as err:
        return f"{type(err).__name__}: {err}"
    for what, arr in (("state", x), ("discrete state", d), ("measurement", m),
                      ("commands", u), ("controller state", cs)):
        if not np.all(np.isfinite(arr)):
            return f"its initial {what} is not finite"
    if abs(x[X_ALPHA]) > DIVERGED_RAD:
        return (f"its initial rig angle is {x[X_ALPHA]:.4g} rad, beyond the {DIVERGED_RAD:g} "
                "rad at which a run counts as diverged")
    return None


def _whole_plant_steps(rate_hz: float, dt_s: float) -> bool:
    """The test of :func:`.record.build_record`: T_c = n_sub h with n_sub >= 1 whole."""
    n_sub = round(1.0 / (rate_hz * dt_s))
    return n_sub >= 1 and abs(n_sub * dt_s * rate_hz - 1.0) <= 1e-9


def _floats(model: BaseModel) -> list[tuple[str, float]]:
    return [(name, float(v)) for name, v in model.model_dump().items()
            if isinstance(v, float)]


def _blame(strategy: str, profile: TorqueProfile, rig: RigParameters,
           positioner: PositionerParameters, controller: ControllerSettings,
           options: SimOptions, own_positioner: bool
           ) -> list[tuple[str, str, float, float]]:
    """(group, name, value, default) of each parameter whose default alone lets the set-up
    pass; each probe costs a record and one set-up (about a millisecond)."""
    parts: dict[str, BaseModel] = {"rig": rig, "positioner": positioner,
                                   "controller": controller}
    defaults: dict[str, BaseModel] = {"rig": RigParameters(),
                                      "positioner": PositionerParameters(),
                                      "controller": ControllerSettings()}
    out = []
    for group in ("rig", "positioner", "controller"):
        if group == "positioner" and not own_positioner:
            continue
        model, base = parts[group], defaults[group]
        for name, value in model.model_dump().items():
            default = getattr(base, name)
            if name in _NOT_BLAMED or value == default:
                continue
            # model_copy skips validation: a default may break a cross-field rule here, which
            # the set-up does not care about
            copy = model.model_copy(update={name: default})
            if setup_failure(
                    strategy=strategy, profile=profile, options=options,
                    rig=copy if isinstance(copy, RigParameters) else rig,
                    positioner=copy if isinstance(copy, PositionerParameters) else positioner,
                    controller=copy if isinstance(copy, ControllerSettings) else controller,
            ) is None:
                out.append((group, name, value, default))
    return out
