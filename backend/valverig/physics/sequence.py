"""The test-sequence vocabulary and its expansion into primitive segments.

First version of the vocabulary (field names are stored in jobs for good):

- ``hold {duration_s}``: keep the setpoint;
- ``ramp {target_deg, speed_deg_s}``: move the setpoint at constant speed;
- ``stroke {speed_deg_s?, start_hold_s?, open_hold_s?}``: the nominal run of physics.md
  sec. 8.6: hold 1 s closed, open at 0.143 rad/s, hold 2 s (reversal), close;
- ``cycles {count, dwell_s, steps?}``: repeat ``steps`` (default: one stroke); from the second
  repetition on, the closed-end hold is ``dwell_s`` (>= 1.5 s: the reversal takes 1.09 s).

The simulator and the control worker execute the same :class:`ExpandedSequence`, which starts
from the shared initial state (valve closed, sec. 8.6), so its duration is known beforehand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from .errors import Issue, SequenceError

NOMINAL_SPEED_DEG_S = 0.143 * 180.0 / math.pi  # Table I nominal, 8.1933 deg/s
MAX_SPEED_DEG_S = 12.0
MIN_DWELL_S = 1.5
MAX_DURATION_S = 7 * 24 * 3600.0
MAX_SEGMENTS = 200_000

HOLD, RAMP = 0, 1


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


class Cycles(_Step):
    type: Literal["cycles"] = "cycles"
    count: int = Field(ge=1, le=100_000)
    dwell_s: float = Field(
        MIN_DWELL_S, ge=MIN_DWELL_S, le=3600.0,
        description="closed-end hold between repetitions (replaces the next start hold)",
    )
    steps: list[Step] = Field(default_factory=lambda: [Stroke()], min_length=1, max_length=1000)


Step = Annotated[Hold | Ramp | Stroke | Cycles, Field(discriminator="type")]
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

    def summary(self) -> list[dict]:
        return [
            {"kind": "hold" if k == HOLD else "ramp", "t0_s": float(a), "t1_s": float(b),
             "from_deg": float(p0), "to_deg": float(p1)}
            for k, a, b, p0, p1 in zip(self.kind, self.t0_s, self.t1_s, self.phi0_deg,
                                       self.phi1_deg, strict=True)
        ]


def expand(steps: list[Step], run_deg: float) -> ExpandedSequence:
    """Expand a validated sequence for a profile of run ``run_deg`` (targets must lie in it)."""
    prims: list[tuple[int, float, float]] = []  # (kind, duration, target)
    issues: list[Issue] = []
    _expand_into(steps, run_deg, prims, issues, ())
    if issues:
        raise SequenceError(issues)
    kinds, t0s, t1s, p0s, p1s = [], [], [], [], []
    t, phi = 0.0, 0.0
    for kind, dur, target in prims:
        if kind == RAMP and abs(target - phi) < 1e-12:
            continue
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
    return ExpandedSequence(kind, np.array(t0s), np.array(t1s), p0, p1, dir_, next_dir,
                            float(run_deg))


def _expand_into(steps, run_deg, prims, issues, loc) -> None:
    for j, s in enumerate(steps):
        here = (*loc, j)
        if isinstance(s, Hold):
            prims.append((HOLD, s.duration_s, math.nan))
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
        elif isinstance(s, Cycles):
            for k in range(s.count):
                start = len(prims)
                _expand_into(s.steps, run_deg, prims, issues, (*here, "steps"))
                if k > 0:
                    if start < len(prims) and prims[start][0] == HOLD:
                        prims[start] = (HOLD, s.dwell_s, math.nan)
                    else:
                        prims.insert(start, (HOLD, s.dwell_s, math.nan))
                if issues or len(prims) > MAX_SEGMENTS:
                    return


def _current(prims) -> float:
    for kind, _dur, target in reversed(prims):
        if kind == RAMP:
            return target
    return 0.0
