"""The operator prompt step (issue 17) in the sequence vocabulary: validated once, no segment
and no time in the expansion, listed at the time the sequence stands at; offline it is
confirmed at once (the same run as without it)."""

from __future__ import annotations

import numpy as np
import pytest

from valverig.physics import RunSpec, simulate
from valverig.physics.errors import SequenceError
from valverig.physics.sequence import (
    DEFAULT_PROMPT_TIMEOUT_S,
    Prompt,
    PromptPoint,
    check_size,
    expand,
    parse_sequence,
)

STROKE = {"type": "stroke"}


def _prompt(message: str = "Mount the adapter", **kw) -> dict:
    return {"type": "prompt", "message": message, **kw}


def test_a_prompt_makes_no_segment_and_is_listed_where_the_sequence_stands():
    with_prompts = parse_sequence([_prompt("first"), STROKE, _prompt("second", timeout_s=30),
                                   {"type": "hold", "duration_s": 2.0}])
    without = parse_sequence([STROKE, {"type": "hold", "duration_s": 2.0}])
    e, plain = expand(with_prompts, 90.0), expand(without, 90.0)
    assert e.n == plain.n and e.duration_s == pytest.approx(plain.duration_s)
    np.testing.assert_array_equal(e.t1_s, plain.t1_s)
    stroke_s = plain.t1_s[-2]
    assert e.prompts == (PromptPoint(0.0, 0, "first", DEFAULT_PROMPT_TIMEOUT_S),
                         PromptPoint(stroke_s, 2, "second", 30.0))
    assert e.prompts[1].period(0.002) == round(stroke_s / 0.002)
    assert check_size(with_prompts, 90.0) == check_size(without, 90.0)
    assert plain.prompts == ()


def test_the_message_is_kept_trimmed_and_one_line():
    (p, _) = parse_sequence([_prompt("  Check the seal  "), STROKE])
    assert isinstance(p, Prompt) and p.message == "Check the seal"
    for bad, needle in (("", "at least 1 character"), (" \t", "the message is empty"),
                        ("a\tb", "U+0009"), ("a\rb", "U+000D"), ("x\u2028y", "U+2028"),
                        ("x" * 501, "at most 500")):
        with pytest.raises(SequenceError) as err:
            parse_sequence([_prompt(bad), STROKE])
        (issue,) = err.value.issues
        assert issue.loc == (0, "prompt", "message") and needle in issue.reason


def test_a_prompt_is_a_top_level_step_followed_by_another():
    with pytest.raises(SequenceError) as err:
        parse_sequence([{"type": "cycles", "count": 3, "steps": [STROKE, _prompt()]}])
    assert err.value.issues[0].loc == (0, "cycles", "steps")
    with pytest.raises(SequenceError) as err:
        expand(parse_sequence([STROKE, _prompt()]), 90.0)
    assert err.value.issues[0].loc == (1,)
    assert "nothing to wait for" in err.value.issues[0].reason
    with pytest.raises(SequenceError, match="does nothing"):
        expand(parse_sequence([_prompt(), {"type": "ramp", "target_deg": 0.0}]), 90.0)


def test_offline_a_prompt_is_confirmed_at_once():
    seq = [{"type": "ramp", "target_deg": 20.0}, _prompt(), {"type": "ramp", "target_deg": 0.0}]
    plain = [{"type": "ramp", "target_deg": 20.0}, {"type": "ramp", "target_deg": 0.0}]
    a = simulate(RunSpec(sequence=tuple(parse_sequence(seq))))
    b = simulate(RunSpec(sequence=tuple(parse_sequence(plain))))
    np.testing.assert_array_equal(a.trace["torque_nm"], b.trace["torque_nm"])
    assert a.metrics.torque_rms_error_pct == b.metrics.torque_rms_error_pct
