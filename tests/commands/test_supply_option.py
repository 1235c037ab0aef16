"""Issue 20 item 4: strategy A's supply follows the rig's pressure limit (or --supply-bar), and
A is warned on light profiles as B is."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from valverig.cli import app
from valverig.commands import simulation as cli_sim
from valverig.physics import RigParameters, builtin_profile
from valverig.physics.errors import PhysicsError
from valverig.physics.strategy_a_range import supply_set_bar

runner = CliRunner()


def _spec(profile: str, limit: float = 250.0, supply: float | None = None,
          strategy: str = "flow_control"):
    return cli_sim.cli_run_spec(profile=profile, strategy=strategy, cycles=1, seed=1,
                                pressure_limit_bar=limit, supply_bar=supply)


def test_strategy_a_supply_follows_the_torque_class_within_the_limit():
    assert supply_set_bar(builtin_profile("paper-nominal"), RigParameters()) == 210.0
    assert supply_set_bar(builtin_profile("table1-min"), RigParameters()) == 210.0
    rig400 = RigParameters(pressure_limit_bar=400.0)
    assert supply_set_bar(builtin_profile("table1-max"), rig400) == 400.0
    # what the robustness study gives table1-max (sec. 8.6): 400 bar
    spec, _ = _spec("table1-max", 400.0)
    assert spec.rig.supply_set_bar == 400.0
    spec, _ = _spec("paper-nominal", 400.0)
    assert spec.rig.supply_set_bar == 210.0


def test_supply_bar_sets_strategy_a_supply_and_must_fit_under_the_limit():
    spec, _ = _spec("table1-max", 400.0, supply=350.0)
    assert spec.rig.supply_set_bar == 350.0
    with pytest.raises(PhysicsError, match="--supply-bar"):
        _spec("paper-nominal", 250.0, supply=300.0)
    res = runner.invoke(app, ["simulate", "--strategy", "flow_control", "--supply-bar", "300"])
    assert res.exit_code == 2 and "--supply-bar" in res.output and "Traceback" not in res.output


def test_table1_max_on_a_400_bar_rig_tracks_with_strategy_a():
    # with the 210-bar supply it read 4.10 % RMS; on the supply of the 400-bar rig about 2 %
    res = runner.invoke(app, ["simulate", "--profile", "table1-max", "--strategy",
                              "flow_control", "--pressure-limit-bar", "400", "--json"])
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)["metrics"]
    assert m["stable"] and m["torque_rms_error_pct"] < 3.0


def test_strategy_a_is_warned_on_a_light_profile_as_b_is():
    _, warnings = _spec("table1-min")
    assert any("port compliance" in w and "poor tracking" in w for w in warnings), warnings
    for name in ("paper-nominal", "table1-nominal"):
        _, warnings = _spec(name)
        assert not any("port compliance" in w for w in warnings)
    _, warnings = _spec("table1-max", 400.0)
    assert not any("port compliance" in w for w in warnings)
    _, b_warnings = _spec("table1-min", strategy="pressure_limitation")
    assert not any("port compliance" in w for w in b_warnings)
    res = runner.invoke(app, ["simulate", "--profile", "table1-min", "--strategy",
                              "flow_control", "--json"])
    assert res.exit_code == 0 and "port compliance" in res.stderr
