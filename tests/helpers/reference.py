"""Test helpers for physics.md's printed reference numbers."""

from __future__ import annotations

from numpy.testing import assert_allclose


def assert_printed(actual, printed: str, rtol: float = 0.0, err_msg: str = "") -> None:
    """``actual`` rounds to the figure ``printed`` in physics.md (half a unit of its last
    digit, plus ``rtol`` of the value where a printed input carries its own rounding)."""
    mant, _, exp = printed.lower().partition("e")
    decimals = len(mant.partition(".")[2])
    unit = 10.0 ** (-decimals) * 10.0 ** (int(exp) if exp else 0)
    value = float(printed)
    assert_allclose(actual, value, rtol=0, atol=0.5 * unit * (1 + 1e-9) + rtol * abs(value),
                    err_msg=err_msg)
