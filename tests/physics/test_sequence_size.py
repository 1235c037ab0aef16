"""The size of a sequence's expansion, counted from its steps before anything is allocated
(issue 14, item 4): exact, refused beyond the limits at the step (and field) that passes
them, and never a silently truncated ``cycles`` step."""

from __future__ import annotations

import random
import tracemalloc
from typing import Any

import pytest

from valverig.physics.errors import SequenceError
from valverig.physics.sequence import (
    MAX_SEGMENTS,
    NOMINAL_SPEED_DEG_S,
    check_size,
    expand,
    parse_sequence,
)


def _random_step(rng: random.Random, depth: int = 0) -> dict[str, Any]:
    kinds = ["hold", "ramp", "stroke", "step", "step_series", "ramp_loop"]
    kind = rng.choice(kinds + (["cycles", "cycles"] if depth < 2 else []))
    if kind == "hold":
        return {"type": "hold", "duration_s": rng.choice([0.5, 2.0])}
    if kind == "ramp":  # repeated targets: ramps that go nowhere, which the expansion drops
        return {"type": "ramp", "target_deg": rng.choice([0.0, 10.0, 45.0, 45.0, 90.0])}
    if kind == "stroke":
        return {"type": "stroke", "start_hold_s": rng.choice([0.0, 1.0])}
    if kind == "step":
        return {"type": "step", "target_deg": rng.choice([0.0, 45.0, 50.0]),
                "reversal_s": rng.choice([0.0, 3.0])}
    if kind == "step_series":
        return {"type": "step_series",
                "positions_deg": rng.sample([22.5, 45.0, 67.5], rng.randint(1, 3)),
                "step_sizes_pct": [1.0, 5.0][:rng.randint(1, 2)],
                "directions": rng.choice([["up"], ["down"], ["up", "down"]])}
    if kind == "ramp_loop":
        return {"type": "ramp_loop", "from_deg": rng.choice([0.0, 40.0, 45.0]), "to_deg": 50.0}
    return {"type": "cycles", "count": rng.randint(1, 7), "dwell_s": 2.0,
            "steps": [_random_step(rng, depth + 1) for _ in range(rng.randint(1, 3))]}


def test_the_counted_size_is_the_expansions_for_any_mix_of_steps():
    rng = random.Random(14)
    checked = 0
    for _ in range(400):
        steps = parse_sequence([_random_step(rng) for _ in range(rng.randint(1, 4))])
        try:
            seq = expand(steps, 90.0)
        except SequenceError:
            continue  # e.g. "does nothing": no size to compare
        assert check_size(steps, 90.0).segments == seq.n, steps
        checked += 1
    assert checked > 300


def test_a_cycles_step_near_the_limit_is_expanded_in_full_not_truncated():
    # each repetition: a ramp that goes nowhere (dropped), the dwell, the hold: 200,000
    # segments but 300,001 moves; the expansion once stopped at 200,000 moves (66,668 cycles)
    steps = parse_sequence([{"type": "cycles", "count": 100_000, "dwell_s": 1.5, "steps": [
        {"type": "ramp", "target_deg": 50.0}, {"type": "hold", "duration_s": 1.0}]}])
    seq = expand(steps, 90.0)
    assert seq.n == MAX_SEGMENTS == check_size(steps, 90.0).segments
    assert seq.duration_s == pytest.approx(50.0 / NOMINAL_SPEED_DEG_S + 100_000 * 1.0
                                           + 99_999 * 1.5)


@pytest.mark.parametrize(("steps", "loc"), [
    ([{"type": "step_series", "positions_deg": [float(p) for p in range(30, 50)],
       "step_sizes_pct": [0.5 * k for k in range(1, 21)]}] * 1000, (41, "positions_deg")),
    ([{"type": "cycles", "count": 100_000}], (0, "count")),
    # the body of one repetition is already too big: the inner step is named
    ([{"type": "cycles", "count": 2, "steps": [{"type": "hold", "duration_s": 1.0},
                                               {"type": "cycles", "count": 100_000}]}],
     (0, "steps", 1, "count")),
    # the outer repetitions pass the limit: the outer count is named
    ([{"type": "cycles", "count": 100_000, "steps": [{"type": "cycles", "count": 3}]}],
     (0, "count")),
    ([{"type": "hold", "duration_s": 1.0}] * 10
     + [{"type": "cycles", "count": 1000, "steps": [{"type": "stroke"}] * 100}], (10, "count")),
])
def test_a_sequence_beyond_the_limit_is_refused_at_its_step_without_allocating(steps, loc):
    parsed = parse_sequence(steps)
    tracemalloc.start()
    try:
        with pytest.raises(SequenceError) as err:
            expand(parsed, 90.0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    (issue,) = err.value.issues
    assert issue.loc == loc
    assert f"more than {MAX_SEGMENTS} segments" in issue.reason
    assert peak < 5 * 2**20  # counted, not built (a built expansion is tens of MB)
