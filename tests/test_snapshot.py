"""The typed run snapshot: stored snapshots keep reading, into the same run (issue 16)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from valverig.physics import ControllerSettings, PositionerParameters, RigParameters
from valverig.physics.default_actuator import default_positioner
from valverig.physics.errors import ProfileError
from valverig.physics.profiles import profile_from_dict
from valverig.physics.simulate import RunSpec
from valverig.snapshot import (
    SNAPSHOT_VERSION,
    SnapshotError,
    read_snapshot,
    resolve_setup,
    run_spec,
)

DATA = Path(__file__).parent / "data" / "snapshots"
STORED = sorted(p for p in DATA.glob("v1_*.json") if not p.name.endswith(".spec.json"))


def _digest(spec: RunSpec) -> dict[str, Any]:
    """A RunSpec as JSON, the form its fixture was written in (by the code before the typed
    snapshot)."""
    assert spec.profile is not None
    return {"strategy": spec.strategy, "profile": spec.profile.to_dict(),
            "rig": spec.rig.model_dump(mode="json"),
            "positioner": spec.positioner.model_dump(mode="json"),
            "controller": spec.controller.model_dump(mode="json"),
            "sequence": [s.model_dump(mode="json") for s in spec.sequence],
            "seed": spec.options.seed, "check_reach": spec.check_reach}


def test_the_fixtures_are_there():
    assert {p.stem for p in STORED} == {"v1_demo_job_sim1", "v1_custom_job_default_actuator"}


@pytest.mark.parametrize("path", STORED, ids=lambda p: p.stem)
def test_a_stored_version_1_snapshot_reads_into_the_same_run(path: Path):
    stored = json.loads(path.read_text())
    expected = json.loads(path.with_suffix(".spec.json").read_text())
    assert stored["snapshot_version"] == 1
    snap = read_snapshot(stored)
    # read as the current version (2, issue 17): the unit's model is unknown in version 1
    assert snap.snapshot_version == SNAPSHOT_VERSION == 2
    assert (snap.device.device_model_id, snap.device.device_model_revision) == (None, None)
    # JSON floats survive the round trip bit for bit, so the comparison is exact
    assert _digest(run_spec(stored, seed=7)) == expected
    assert _digest(snap.setup().run_spec(seed=7)) == expected
    # nothing is lost, and nothing is added but the version and the model's two keys
    upgraded = {**stored, "snapshot_version": 2,
                "device": {**stored["device"], "device_model_id": None,
                           "device_model_revision": None}}
    assert snap.stored() == upgraded
    assert read_snapshot(snap.stored()) == snap


def test_the_demo_fixture_runs_the_devices_model_and_the_custom_one_the_default_actuator():
    demo = read_snapshot(json.loads((DATA / "v1_demo_job_sim1.json").read_text()))
    assert demo.device.simulation and demo.setup().own_positioner and demo.device_simulated
    custom = read_snapshot(json.loads(
        (DATA / "v1_custom_job_default_actuator.json").read_text()))
    assert custom.device.simulation is None and not custom.setup().own_positioner
    assert custom.setup().positioner == default_positioner(custom.profile.torque_profile(),
                                                           custom.rig.parameters)
    assert custom.controller.flow_crossover_hz == 4.0 and custom.strategy == "flow_control"
    assert custom.rig.name == "sim-1" and custom.rig.simulated


def _curve() -> dict[str, list[float]]:
    return {"angle_deg": [0.0, 80.0], "torque_nm": [3000.0, 3000.0]}


def test_an_unversioned_snapshot_is_read_as_version_1_with_a_bare_list_sequence():
    snap = read_snapshot({"profile": {"name": "flat", "opening": _curve(), "closing": _curve()},
                          "sequence": [{"type": "stroke"}], "strategy": "flow_control"})
    # version 1, read as the current version
    assert snap.snapshot_version == 2 and snap.sequence.steps == [{"type": "stroke"}]
    assert snap.rig.parameters == RigParameters() and snap.rig.name is None
    assert not snap.device_simulated


def test_a_newer_or_unknown_version_is_refused_by_name():
    base = json.loads((DATA / "v1_demo_job_sim1.json").read_text())
    with pytest.raises(SnapshotError, match="snapshot version 3 is not one"):
        read_snapshot({**base, "snapshot_version": SNAPSHOT_VERSION + 1})
    with pytest.raises(SnapshotError, match="'1'"):
        read_snapshot({**base, "snapshot_version": "1"})
    with pytest.raises(ValidationError, match="no_such_key"):
        read_snapshot({**base, "no_such_key": 1})


def test_resolve_setup_takes_the_devices_model_or_the_default_actuator_or_none():
    profile = profile_from_dict({"name": "flat", "opening": _curve(), "closing": _curve()})
    kw: dict[str, Any] = dict(strategy="pressure_limitation", profile=profile,
                              rig=RigParameters(), controller=ControllerSettings(),
                              sequence=[{"type": "stroke"}])
    own = resolve_setup(device_simulation={"kp_per_rad": 30.0}, **kw)
    assert own.own_positioner and own.positioner == PositionerParameters(kp_per_rad=30.0)
    dflt = resolve_setup(device_simulation=None, **kw)
    assert not dflt.own_positioner
    assert dflt.positioner == default_positioner(profile, RigParameters())
    real = resolve_setup(device_simulation=None, model_default=False, **kw)
    assert real.positioner is None
    with pytest.raises(ValueError, match="no positioner model"):
        real.run_spec()
    with pytest.raises(ValidationError):
        resolve_setup(device_simulation={"kp_per_rad": -1}, **kw)
    flat0 = profile_from_dict({"name": "none", "opening": {"angle_deg": [0.0, 80.0],
                                                          "torque_nm": [0.0, 0.0]},
                               "closing": {"angle_deg": [0.0, 80.0], "torque_nm": [0.0, 0.0]}})
    with pytest.raises(ProfileError, match="no torque"):
        resolve_setup(device_simulation=None, **{**kw, "profile": flat0})


def test_a_version_2_snapshot_names_the_unit_and_its_model():
    """Issue 17: the unit (id, serial, revision) and its model (id, revision) are kept."""
    base = json.loads((DATA / "v1_demo_job_sim1.json").read_text())
    v2 = {**base, "snapshot_version": 2,
          "device": {**base["device"], "device_model_id": 7, "device_model_revision": 3}}
    snap = read_snapshot(v2)
    assert (snap.device.id, snap.device.serial) == (base["device"]["id"],
                                                    base["device"]["serial"])
    assert (snap.device.device_model_id, snap.device.device_model_revision) == (7, 3)
    assert snap.stored() == v2
