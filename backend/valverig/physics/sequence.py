"""The test-sequence vocabulary and its expansion into primitive segments.

First version of the vocabulary (field names are stored in jobs for good):

- ``hold {duration_s}``: keep the setpoint;
- ``ramp {target_deg, speed_deg_s}``: move the setpoint at constant speed;
- ``stroke {speed_deg_s?, start_hold_s?, open_hold_s?}``: the nominal run of physics.md
  sec. 8.6: hold 1 s closed, open at 0.143 rad/s, hold 2 s (reversal), close;
- ``cycles {count, dwell_s, steps?}``: repeat ``steps`` (default: one stroke); from the second
  repetition on, the closed-end hold is ``dwell_s`` (>= 1.5 s: the reversal takes 1.09 s).

Test types of the valve standards (issue 7), each expanding into the primitives above:

- ``step {target_deg, settle_s}``: the setpoint jumps to ``target_deg`` (a ramp of zero
  duration), then holds for ``settle_s`` (ISA-75.25.01 step response);
- ``step_series {positions_deg, step_sizes_pct, directions, settle_s, approach_speed_deg_s}``:
  at each position (approached at ``approach_speed_deg_s``, then settled), for each step size
  (% of span) and each direction: a step away from the position (``up``: opening, ``down``:
  closing) and the step back, each followed by ``settle_s``;
- ``ramp_loop {from_deg, to_deg, speed_deg_s, hold_s}``: approach ``from_deg`` at the
  nominal speed, hold, ramp slowly to ``to_deg``, hold, ramp back, hold (dead band and
  hysteresis, dynamic error band).

Operator prompts (issue 17):

- ``prompt {message, timeout_s?}``: the run stops at this point of the sequence, the rig in
  its safe hold, until the operator confirms (``POST /runs/{id}/confirm``); no answer within
  ``timeout_s`` (default :data:`DEFAULT_PROMPT_TIMEOUT_S`) aborts the run. A prompt takes no
  sequence time: it makes no segment, and the expansion lists it in
  :attr:`ExpandedSequence.prompts` at the time where the sequence stands when it comes. It is
  a top-level step (not inside ``cycles``), and a step must follow it. The offline simulator
  confirms every prompt at once.

Every segment carries a ``role`` (plain, step, loop leg) so the trace metrics
(:mod:`valverig.physics.trace_metrics`) know what each part of the run was for.

The simulator and the control worker execute the same :class:`ExpandedSequence`, which starts
from the shared initial state (valve closed, sec. 8.6), so its duration is known beforehand.

Size limits: at most :data:`MAX_SEGMENTS` segments (and :data:`MAX_PRIMITIVES` moves before
ramps that go nowhere are dropped). :func:`check_size` counts both arithmetically from the
step definitions, a ``cycles`` step's repetitions in closed form, before :func:`expand`
allocates anything: a sequence of a thousand step series or of nested cycles is refused in
milliseconds, naming the step (and its ``count`` or ``positions_deg``) that passes the limit.
"""

from __future__ import annotations

import math
import unicodedata
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    field_validator,
    model_validator,
)

from .errors import Issue, SequenceError

NOMINAL_SPEED_DEG_S = 0.143 * 180.0 / math.pi  # Table I nominal, 8.1933 deg/s
MAX_SPEED_DEG_S = 12.0
MIN_DWELL_S = 1.5
MAX_DURATION_S = 7 * 24 * 3600.0
MAX_SEGMENTS = 200_000
# moves before the zero-length ramps are dropped: ramps to where the setpoint already is,
# repeated in a cycle, would otherwise let a short sequence allocate without bound
MAX_PRIMITIVES = 2 * MAX_SEGMENTS

HOLD, RAMP = 0, 1
PROMPT = -1  # a primitive of the expansion only: it makes no segment
DEFAULT_PROMPT_TIMEOUT_S = 600.0
MAX_PROMPT_TIMEOUT_S = 86400.0
MAX_PROMPT_CHARS = 500
ROLE_PLAIN, ROLE_STEP, ROLE_LOOP = 0, 1, 2
DEFAULT_SETTLE_S = 5.0


class _Step(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Hold(_Step):
    type: Literal["hold"] = "hold"
    duration_s: float = Field(gt=0.0, le=86400.0, description="how long to keep the setpoint")


class Ramp(_Step):
    type: Literal["ramp"] = "ramp"
    target_deg: float = Field(ge=0.0, le=100.0, description="opening angle to reach (0 = closed)")
    speed_deg_s: float = Field(
        NOMINAL_SPEED_DEG_S, gt=0.0, le=MAX_SPEED_DEG_S, description="setpoint speed"
    )


class Stroke(_Step):
    type: Literal["stroke"] = "stroke"
    speed_deg_s: float = Field(NOMINAL_SPEED_DEG_S, gt=0.0, le=MAX_SPEED_DEG_S)
    start_hold_s: float = Field(1.0, ge=0.0, le=3600.0, description="hold closed before opening")
    open_hold_s: float = Field(2.0, ge=1.5, le=3600.0, description="hold open (reversal)")


def _prompt_message(v: str) -> str:
    text = v.strip()
    if not text:
        raise ValueError("the message is empty: say what the operator is to do")
    bad = next((c for c in text if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp")),
               None)
    if bad is not None:
        raise ValueError(f"the message holds the control character U+{ord(bad):04X}: one "
                         "line of plain text")
    return text


class Prompt(_Step):
    """``prompt``: wait for the operator's confirmation, the rig in its safe hold."""

    type: Literal["prompt"] = "prompt"
    message: str = Field(min_length=1, max_length=MAX_PROMPT_CHARS,
                         description="what the operator is to do before confirming (one line)")
    timeout_s: float = Field(
        DEFAULT_PROMPT_TIMEOUT_S, ge=1.0, le=MAX_PROMPT_TIMEOUT_S,
        description="no confirmation within this time aborts the run")

    @field_validator("message")
    @classmethod
    def _message(cls, v: str) -> str:
        return _prompt_message(v)


class Cycles(_Step):
    type: Literal["cycles"] = "cycles"
    count: int = Field(ge=1, le=100_000)
    dwell_s: float = Field(
        MIN_DWELL_S, ge=MIN_DWELL_S, le=3600.0,
        description="closed-end hold between repetitions (replaces the next start hold)",
    )
    steps: list[Step] = Field(default_factory=lambda: [Stroke()], min_length=1, max_length=1000)

    @field_validator("steps")
    @classmethod
    def _no_prompt(cls, v: list) -> list:
        if any(isinstance(s, Prompt) for s in v):
            raise ValueError("a prompt cannot be repeated inside cycles: put it between "
                             "steps at the top level of the sequence")
        return v


class StepChange(_Step):
    """``step``: an instantaneous setpoint change, then a settling hold (ISA-75.25.01)."""

    type: Literal["step"] = "step"
    target_deg: float = Field(ge=0.0, le=100.0, description="opening angle to step to")
    settle_s: float = Field(DEFAULT_SETTLE_S, ge=0.5, le=3600.0,
                            description="measured hold after the step")
    reversal_s: float = Field(
        3.0, ge=0.0, le=3600.0,
        description="hold after settle_s in which the rig may reverse its torque (0: none; "
                    "then a following reversal happens during settle_s)")


class StepSeries(_Step):
    """``step_series``: steps of several sizes, up and down, at several positions."""

    type: Literal["step_series"] = "step_series"
    positions_deg: list[float] = Field(
        default_factory=lambda: [22.5, 45.0, 67.5], min_length=1, max_length=20,
        description="opening angles the steps start from (default 25, 50, 75 % of a 90-deg run)")
    step_sizes_pct: list[float] = Field(
        default_factory=lambda: [0.5, 1.0, 2.0, 5.0, 10.0], min_length=1, max_length=20,
        description="step sizes in % of the profile's span")
    directions: list[Literal["up", "down"]] = Field(
        default_factory=lambda: ["up", "down"], min_length=1, max_length=2,
        description="up: a step towards open and back; down: towards closed and back")
    settle_s: float = Field(DEFAULT_SETTLE_S, ge=0.5, le=3600.0,
                            description="measured hold after each step")
    approach_speed_deg_s: float = Field(NOMINAL_SPEED_DEG_S, gt=0.0, le=MAX_SPEED_DEG_S,
                                        description="speed of the move to each position")
    reversal_s: float = Field(
        3.0, ge=MIN_DWELL_S, le=3600.0,
        description="hold after each settling hold in which the rig reverses its torque for "
                    "the next step (not measured)")

    @field_validator("positions_deg")
    @classmethod
    def _positions(cls, v: list[float]) -> list[float]:
        for x in v:
            if not (math.isfinite(x) and 0.0 <= x <= 100.0):
                raise ValueError(f"position {x:g} deg is outside 0-100 deg")
        return v

    @field_validator("step_sizes_pct")
    @classmethod
    def _sizes(cls, v: list[float]) -> list[float]:
        for x in v:
            if not (math.isfinite(x) and 0.0 < x <= 50.0):
                raise ValueError(f"step size {x:g} % must be above 0 and at most 50 % of span")
        return v


class RampLoop(_Step):
    """``ramp_loop``: slowly up and down between two angles (dead band plus hysteresis)."""

    type: Literal["ramp_loop"] = "ramp_loop"
    from_deg: float = Field(ge=0.0, le=100.0, description="lower end of the loop")
    to_deg: float = Field(ge=0.0, le=100.0, description="upper end of the loop")
    speed_deg_s: float = Field(0.5, gt=0.0, le=MAX_SPEED_DEG_S, description="loop speed")
    hold_s: float = Field(2.0, ge=MIN_DWELL_S, le=3600.0, description="hold at each end")

    @model_validator(mode="after")
    def _order(self) -> RampLoop:
        if self.to_deg <= self.from_deg:
            raise ValueError(f"to_deg ({self.to_deg:g}) must be above from_deg "
                             f"({self.from_deg:g})")
        return self


Step = Annotated[Hold | Ramp | Stroke | Cycles | StepChange | StepSeries | RampLoop | Prompt,
                 Field(discriminator="type")]
Cycles.model_rebuild()
SequenceSpec = list[Step]
_ADAPTER: TypeAdapter[list[Step]] = TypeAdapter(list[Step])


def default_sequence() -> list[Step]:
    return [Stroke()]


def parse_sequence(data) -> list[Step]:
    """Validate a JSON-like sequence (a list of steps); raise :class:`SequenceError`."""
    try:
        steps = _ADAPTER.validate_python(data)
    except ValidationError as err:
        raise SequenceError(
            [Issue(tuple(e["loc"]), e["msg"]) for e in err.errors(include_url=False)]
        ) from err
    if not steps:
        raise SequenceError([Issue((), "a sequence needs at least one step")])
    return steps


def check_prompts(steps: list[Step]) -> None:
    """A prompt must be followed by a step that does something: one at the end of the
    sequence would hold a run that has nothing left to do (SequenceError naming it)."""
    for j in range(len(steps) - 1, -1, -1):
        if not isinstance(steps[j], Prompt):
            return
        raise SequenceError([Issue((j,), "a prompt at the end of the sequence has nothing "
                                   "to wait for: put it before a step")])


def dump_sequence(steps: list[Step]) -> list[dict]:
    return [s.model_dump() for s in steps]


@dataclass(frozen=True)
class ExpandedSequence:
    """Primitive segments, as arrays for the compiled simulator.

    ``kind`` HOLD/RAMP; ``t0_s``/``t1_s`` start and end; ``phi0_deg``/``phi1_deg`` setpoint at
    start and end; ``dir`` the run direction in force (+1 opening, -1 closing); ``next_dir``
    the direction of the next ramp (a hold with next_dir != dir is a reversal)."""

    kind: np.ndarray
    t0_s: np.ndarray
    t1_s: np.ndarray
    phi0_deg: np.ndarray
    phi1_deg: np.ndarray
    dir: np.ndarray
    next_dir: np.ndarray
    run_deg: float
    role: np.ndarray | None = None  # ROLE_* per segment (None: all plain)
    prompts: tuple[PromptPoint, ...] = ()  # in sequence order


    def roles(self) -> np.ndarray:
        return self.role if self.role is not None else np.zeros(self.n, dtype=np.int64)

    @property
    def duration_s(self) -> float:
        return float(self.t1_s[-1]) if len(self.t1_s) else 0.0

    @property
    def n(self) -> int:
        return len(self.kind)

    def setpoint_deg(self, t_s):
        """Setpoint (opening angle) at times ``t_s``, vectorised."""
        t = np.asarray(t_s, dtype=float)
        i = np.clip(np.searchsorted(self.t1_s, t, side="right"), 0, self.n - 1)
        frac = np.clip((t - self.t0_s[i]) / np.maximum(self.t1_s[i] - self.t0_s[i], 1e-12), 0, 1)
        return self.phi0_deg[i] + frac * (self.phi1_deg[i] - self.phi0_deg[i])

    def summary(self, limit: int | None = None) -> list[dict]:
        """The segments as JSON-like dicts, the first ``limit`` of them (None: all)."""
        n = self.n if limit is None else min(limit, self.n)
        return [
            {"kind": "hold" if k == HOLD else ("step" if b == a else "ramp"),
             "t0_s": float(a), "t1_s": float(b), "from_deg": float(p0), "to_deg": float(p1),
             "role": _ROLE_NAMES[int(r)]}
            for k, a, b, p0, p1, r in zip(self.kind[:n], self.t0_s[:n], self.t1_s[:n],
                                          self.phi0_deg[:n], self.phi1_deg[:n],
                                          self.roles()[:n], strict=True)
        ]


_ROLE_NAMES = {ROLE_PLAIN: "plain", ROLE_STEP: "step", ROLE_LOOP: "loop"}


@dataclass(frozen=True)
class PromptPoint:
    """A prompt of the sequence: at sequence time ``t_s`` (before the segment that starts
    there), the top-level ``step`` index, its ``message`` and ``timeout_s``."""

    t_s: float
    step: int
    message: str
    timeout_s: float

    def period(self, tc: float) -> int:
        """The control period before which the run waits (t_k = k Tc)."""
        return round(self.t_s / tc)


def expand(steps: list[Step], run_deg: float) -> ExpandedSequence:
    """Expand a validated sequence for a profile of run ``run_deg`` (targets must lie in it).
    Its size is checked first (:func:`check_size`): nothing is allocated for one too big."""
    check_size(steps, run_deg)
    check_prompts(steps)
    prims: list[tuple] = []  # (kind, duration, target[, role])
    issues: list[Issue] = []
    _expand_into(steps, run_deg, prims, issues, ())
    if issues:
        raise SequenceError(issues)
    kinds, t0s, t1s, p0s, p1s, roles = [], [], [], [], [], []
    prompts: list[PromptPoint] = []
    t, phi = 0.0, 0.0
    for prim in prims:
        kind, dur, target = prim[0], prim[1], prim[2]
        if kind == PROMPT:
            prompts.append(PromptPoint(t, *target))
            continue
        if kind == RAMP and abs(target - phi) < 1e-12:
            continue
        roles.append(prim[3] if len(prim) > 3 else ROLE_PLAIN)
        kinds.append(kind)
        t0s.append(t)
        t1s.append(t + dur)
        p0s.append(phi)
        end = target if kind == RAMP else phi
        p1s.append(end)
        t += dur
        phi = end
        if len(kinds) > MAX_SEGMENTS:
            raise SequenceError([Issue((), f"expands to more than {MAX_SEGMENTS} segments")])
    if not kinds:
        raise SequenceError([Issue((), "the sequence does nothing")])
    if t > MAX_DURATION_S:
        raise SequenceError([Issue((), f"lasts {t:.0f} s, more than {MAX_DURATION_S:.0f} s")])
    kind = np.array(kinds, dtype=np.int64)
    p0 = np.array(p0s)
    p1 = np.array(p1s)
    motion = np.sign(p1 - p0).astype(np.int64)
    dir_ = np.empty(len(kind), dtype=np.int64)
    cur = 1
    for i in range(len(kind)):
        if motion[i] != 0:
            cur = int(motion[i])
        dir_[i] = cur
    next_dir = dir_.copy()
    nxt = dir_[-1]
    for i in range(len(kind) - 1, -1, -1):
        if motion[i] != 0:
            nxt = int(motion[i])
        next_dir[i] = nxt
    # a hold's direction is that of the ramp before it (the first: +1, the valve is closed)
    for i in range(len(kind)):
        if kind[i] == HOLD:
            dir_[i] = dir_[i - 1] if i > 0 else 1
            next_dir[i] = next_dir[i + 1] if i + 1 < len(kind) else dir_[i]
    # a step's settling hold followed by the rig's reversal hold keeps its direction, so the
    # reversal (distributor switch, sec. 8.2 step 7) does not disturb the step response
    role = np.array(roles, dtype=np.int64)
    for i in range(len(kind) - 1):
        if kind[i] == HOLD and kind[i + 1] == HOLD and role[i] == ROLE_STEP:
            next_dir[i] = dir_[i]
    return ExpandedSequence(kind, np.array(t0s), np.array(t1s), p0, p1, dir_, next_dir,
                            float(run_deg), role, tuple(prompts))


def _expand_into(steps, run_deg, prims, issues, loc) -> None:
    for j, s in enumerate(steps):
        here = (*loc, j)
        if isinstance(s, Hold):
            prims.append((HOLD, s.duration_s, math.nan))
        elif isinstance(s, Prompt):
            prims.append((PROMPT, 0.0, (j, s.message, s.timeout_s)))
        elif isinstance(s, Ramp):
            if s.target_deg > run_deg + 1e-9:
                issues.append(Issue((*here, "target_deg"),
                                    f"{s.target_deg:g} deg is beyond the profile's run of "
                                    f"{run_deg:g} deg"))
                continue
            cur = _current(prims)
            prims.append((RAMP, abs(s.target_deg - cur) / s.speed_deg_s, s.target_deg))
        elif isinstance(s, Stroke):
            cur = _current(prims)
            if s.start_hold_s > 0:
                prims.append((HOLD, s.start_hold_s, math.nan))
            if cur != 0.0:
                prims.append((RAMP, cur / s.speed_deg_s, 0.0))
            prims.append((RAMP, run_deg / s.speed_deg_s, run_deg))
            prims.append((HOLD, s.open_hold_s, math.nan))
            prims.append((RAMP, run_deg / s.speed_deg_s, 0.0))
        elif isinstance(s, StepChange):
            if s.target_deg > run_deg + 1e-9:
                issues.append(Issue((*here, "target_deg"),
                                    f"{s.target_deg:g} deg is beyond the profile's run of "
                                    f"{run_deg:g} deg"))
                continue
            prims.append((RAMP, 0.0, s.target_deg, ROLE_STEP))
            prims.append((HOLD, s.settle_s, math.nan, ROLE_STEP))
            if s.reversal_s > 0:
                prims.append((HOLD, s.reversal_s, math.nan))
        elif isinstance(s, StepSeries):
            _expand_step_series(s, run_deg, prims, issues, here)
        elif isinstance(s, RampLoop):
            for name in ("from_deg", "to_deg"):
                if getattr(s, name) > run_deg + 1e-9:
                    issues.append(Issue((*here, name), f"{getattr(s, name):g} deg is beyond "
                                        f"the profile's run of {run_deg:g} deg"))
            if issues:
                continue
            cur = _current(prims)
            if abs(cur - s.from_deg) > 1e-12:
                prims.append((RAMP, abs(cur - s.from_deg) / NOMINAL_SPEED_DEG_S, s.from_deg))
            span = s.to_deg - s.from_deg
            prims.append((HOLD, s.hold_s, math.nan))
            prims.append((RAMP, span / s.speed_deg_s, s.to_deg, ROLE_LOOP))
            prims.append((HOLD, s.hold_s, math.nan))
            prims.append((RAMP, span / s.speed_deg_s, s.from_deg, ROLE_LOOP))
            prims.append((HOLD, s.hold_s, math.nan))
        elif isinstance(s, Cycles):
            for k in range(s.count):
                start = len(prims)
                _expand_into(s.steps, run_deg, prims, issues, (*here, "steps"))
                if k > 0:
                    if start < len(prims) and prims[start][0] == HOLD:
                        prims[start] = (HOLD, s.dwell_s, math.nan)
                    else:
                        prims.insert(start, (HOLD, s.dwell_s, math.nan))
                if issues:
                    return


def _expand_step_series(s: StepSeries, run_deg: float, prims, issues, here) -> None:
    for i, pos in enumerate(s.positions_deg):
        if pos > run_deg + 1e-9:
            issues.append(Issue((*here, "positions_deg", i), f"{pos:g} deg is beyond the "
                                f"profile's run of {run_deg:g} deg"))
            continue
        for j, size in enumerate(s.step_sizes_pct):
            for d in s.directions:
                tgt = pos + (1.0 if d == "up" else -1.0) * size / 100.0 * run_deg
                if tgt < -1e-9 or tgt > run_deg + 1e-9:
                    issues.append(Issue(
                        (*here, "step_sizes_pct", j),
                        f"a {d} step of {size:g} % from {pos:g} deg leaves the run "
                        f"(0-{run_deg:g} deg)"))
    if issues:
        return
    for pos in s.positions_deg:
        cur = _current(prims)
        if abs(cur - pos) > 1e-12:
            prims.append((RAMP, abs(cur - pos) / s.approach_speed_deg_s, pos))
        prims.append((HOLD, s.settle_s, math.nan))
        for size in s.step_sizes_pct:
            for d in s.directions:
                tgt = pos + (1.0 if d == "up" else -1.0) * size / 100.0 * run_deg
                prims.append((RAMP, 0.0, tgt, ROLE_STEP))
                prims.append((HOLD, s.settle_s, math.nan, ROLE_STEP))
                prims.append((HOLD, s.reversal_s, math.nan))
                prims.append((RAMP, 0.0, pos, ROLE_STEP))
                prims.append((HOLD, s.settle_s, math.nan, ROLE_STEP))
                prims.append((HOLD, s.reversal_s, math.nan))


def _current(prims) -> float:
    for prim in reversed(prims):
        if prim[0] == RAMP:
            return prim[2]
    return 0.0


@dataclass(frozen=True)
class SequenceSize:
    """What :func:`expand` would make: ``segments`` (after zero-length ramps are dropped) and
    ``primitives`` (the moves before that)."""

    segments: int
    primitives: int


def check_size(steps: list[Step], run_deg: float) -> SequenceSize:
    """The size of the expansion, counted from the step definitions without building it;
    :class:`SequenceError` beyond :data:`MAX_SEGMENTS` or :data:`MAX_PRIMITIVES`, located at
    the step where the count passes the limit (a ``cycles`` step's ``count`` when its
    repetitions do, a ``step_series``' ``positions_deg``). Exact for a valid sequence; the
    targets' validity is :func:`expand`'s to report."""
    counter = _SizeCounter(float(run_deg))
    counter.steps(steps, ())
    return SequenceSize(counter.segments, counter.primitives)


class _SizeCounter:
    """Walks the steps as :func:`_expand_into` does, keeping only counts and the two
    positions the expansion's decisions depend on."""

    def __init__(self, run_deg: float) -> None:
        self.run_deg = run_deg
        self.phi = 0.0  # the setpoint after the segments so far (expand's ``phi``)
        self.cur = 0.0  # the target of the last ramp primitive (:func:`_current`)
        self.segments = 0
        self.primitives = 0
        # inside the second and later repetitions of a cycles step, the limit is passed
        # because of that step's count, whichever inner step the count passes it in
        self.blame: tuple[str | int, ...] | None = None

    def _check(self, loc: tuple[str | int, ...]) -> None:
        if self.segments <= MAX_SEGMENTS and self.primitives <= MAX_PRIMITIVES:
            return
        if self.segments > MAX_SEGMENTS:
            what = f"{MAX_SEGMENTS} segments (at least {self.segments} up to this step)"
        else:
            what = (f"{MAX_PRIMITIVES} moves, ramps that go nowhere included (at least "
                    f"{self.primitives} up to this step)")
        raise SequenceError([Issue(self.blame or loc, f"the sequence expands to more than "
                                   f"{what}; use fewer steps or repetitions")])

    def _hold(self) -> int:
        self.primitives += 1
        self.segments += 1
        return HOLD

    def _ramp(self, target: float) -> int:
        self.primitives += 1
        if not abs(target - self.phi) < 1e-12:  # expand drops a ramp that goes nowhere
            self.segments += 1
            self.phi = target
        self.cur = target
        return RAMP

    def steps(self, steps: list[Step], loc: tuple[str | int, ...]) -> int | None:
        """Count ``steps``; the kind of their first primitive (None: they make none)."""
        first = None
        for j, s in enumerate(steps):
            here = (*loc, j)
            kind = self._step(s, here)
            first = kind if first is None else first
            field = ("count" if isinstance(s, Cycles)
                     else "positions_deg" if isinstance(s, StepSeries) else None)
            self._check(here if field is None else (*here, field))
        return first

    def _beyond(self, angle_deg: float) -> bool:
        return angle_deg > self.run_deg + 1e-9

    def _step(self, s: Step, here: tuple[str | int, ...]) -> int | None:
        if isinstance(s, Hold):
            return self._hold()
        if isinstance(s, Prompt):
            return None  # no segment (and never inside cycles)
        if isinstance(s, Ramp):
            return None if self._beyond(s.target_deg) else self._ramp(s.target_deg)
        if isinstance(s, Stroke):
            cur = self.cur
            kinds = [self._hold()] if s.start_hold_s > 0 else []
            if cur != 0.0:
                kinds.append(self._ramp(0.0))
            kinds.append(self._ramp(self.run_deg))
            self._hold()
            self._ramp(0.0)
            return kinds[0]
        if isinstance(s, StepChange):
            if self._beyond(s.target_deg):
                return None
            self._ramp(s.target_deg)
            self._hold()
            if s.reversal_s > 0:
                self._hold()
            return RAMP
        if isinstance(s, StepSeries):
            return self._step_series(s)
        if isinstance(s, RampLoop):
            if self._beyond(s.from_deg) or self._beyond(s.to_deg):
                return None
            first = self._ramp(s.from_deg) if abs(self.cur - s.from_deg) > 1e-12 else HOLD
            self._hold()
            self._ramp(s.to_deg)
            self._hold()
            self._ramp(s.from_deg)
            self._hold()
            return first
        assert isinstance(s, Cycles)
        return self._cycles(s, here)

    def _step_series(self, s: StepSeries) -> int | None:
        run = self.run_deg
        for pos in s.positions_deg:
            if self._beyond(pos):
                return None
            for size in s.step_sizes_pct:
                for d in s.directions:
                    tgt = pos + (1.0 if d == "up" else -1.0) * size / 100.0 * run
                    if tgt < -1e-9 or self._beyond(tgt):
                        return None
        first = None
        for pos in s.positions_deg:
            kind = self._ramp(pos) if abs(self.cur - pos) > 1e-12 else HOLD
            first = kind if first is None else first
            self._hold()
            for size in s.step_sizes_pct:
                for d in s.directions:
                    self._ramp(pos + (1.0 if d == "up" else -1.0) * size / 100.0 * run)
                    self._hold()
                    self._hold()
                    self._ramp(pos)
                    self._hold()
                    self._hold()
        return first

    def _cycles(self, s: Cycles, here: tuple[str | int, ...]) -> int | None:
        inner = (*here, "steps")
        first = self.steps(s.steps, inner)
        outer_blame = self.blame
        self.blame = outer_blame or (*here, "count")
        try:
            entry_before: tuple[float, float] | None = None
            per_repetition = (0, 0)
            k = 1
            while k < s.count:
                entry = (self.phi, self.cur)
                if entry == entry_before:
                    # the repetition before started where this one does: every one left
                    # makes the same segments (in practice from the third on)
                    n = s.count - k
                    self.segments += n * per_repetition[0]
                    self.primitives += n * per_repetition[1]
                    self._check(here)
                    break
                segments, primitives = self.segments, self.primitives
                if self.steps(s.steps, inner) != HOLD:
                    self._hold()  # the dwell is inserted (else it replaces that hold)
                entry_before = entry
                per_repetition = (self.segments - segments, self.primitives - primitives)
                self._check(here)
                k += 1
        finally:
            self.blame = outer_blame
        return first
