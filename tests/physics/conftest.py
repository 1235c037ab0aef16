"""Shared fixtures of the physics tests: nominal runs are simulated once per session."""

from __future__ import annotations

import pytest

from valverig.physics import RunSpec, simulate


@pytest.fixture(scope="session")
def nominal_b():
    return simulate(RunSpec(strategy="pressure_limitation"), record=True)


@pytest.fixture(scope="session")
def nominal_a():
    return simulate(RunSpec(strategy="flow_control"), record=True)
