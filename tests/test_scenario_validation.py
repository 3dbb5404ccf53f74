"""Scenario files: every shipped file validates; bad ones say file, field and problem."""

from pathlib import Path

import pytest

from imflysim.cli import main
from imflysim.errors import ScenarioError
from imflysim.sim.scenarios import load_scenario, parse_scenario, validate_scenario
from scenario_factory import scenario_dict

SCENARIOS = sorted((Path(__file__).parents[1] / "scenarios").glob("*.yaml"))


def test_the_required_scenarios_ship():
    names = {p.name for p in SCENARIOS}
    assert {"default.yaml", "single-fixedwing.yaml", "single-quadrotor.yaml"} <= names
    assert {"formation-diamond-quadrotor.yaml", "formation-diamond-fixedwing.yaml", "red-vs-blue.yaml"} <= names


def test_the_formation_experiments_fly_14_nodes_diamond_then_diagonal():
    for name in ("formation-diamond-quadrotor.yaml", "formation-diamond-fixedwing.yaml"):
        s = load_scenario(Path(__file__).parents[1] / "scenarios" / name)
        (group,) = s.groups
        assert group.count == 14 and group.formation.shape == "diamond"
        assert [c.shape for c in group.formation.changes] == ["echelon_right"]


def test_red_vs_blue_has_formations_on_both_sides_and_engagement_rules():
    s = load_scenario(Path(__file__).parents[1] / "scenarios" / "red-vs-blue.yaml")
    assert {g.camp for g in s.groups if g.formation is not None} == {"red", "blue"}
    assert s.engagement is not None and s.engagement.weapon.dwell_s > 0


def test_the_default_scenarios_wing_groups_fly_their_formations_through_the_swarm_layer():
    s = load_scenario(Path(__file__).parents[1] / "scenarios" / "default.yaml")
    shapes = {g.name: g.formation.shape.value for g in s.groups if g.formation is not None}
    assert shapes == {"red-wing": "diamond", "blue-wing": "echelon_right"}


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_shipped_scenarios_validate(path):
    scenario = load_scenario(path)
    assert scenario.node_count >= 1


def test_default_scenario_is_14_nodes_mixed_two_camps():
    s = load_scenario(Path(__file__).parents[1] / "scenarios" / "default.yaml")
    assert s.node_count == 14
    assert len(s.camps) == 2
    assert {g.model for g in s.groups} >= {"imfly_fw", "imfly_quad"}


def _problems(exc: ScenarioError) -> dict[str, str]:
    return dict(exc.problems)


def test_yaml_syntax_error_names_line():
    text = "name: x\norigin: {lat_deg: 1, lon_deg: 2\ncamps: []\n"
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text, "broken.yaml")
    assert err.value.source == "broken.yaml"
    where, msg = err.value.problems[0]
    assert where.startswith("line ") and "YAML syntax error" in msg
    assert "broken.yaml" in str(err.value)


def test_unknown_model_is_reported_at_its_path():
    data = scenario_dict()
    data["groups"][1]["model"] = "no_such_plane"
    with pytest.raises(ScenarioError) as err:
        validate_scenario(data, "s.yaml")
    problems = _problems(err.value)
    assert "groups[1].model" in problems
    assert "no_such_plane" in problems["groups[1].model"] and "imfly_fw" in problems["groups[1].model"]


def test_unknown_field_is_reported_at_its_path():
    data = scenario_dict()
    data["groups"][0]["altitud_m"] = 100
    with pytest.raises(ScenarioError) as err:
        validate_scenario(data, "s.yaml")
    assert _problems(err.value) == {"groups[0].altitud_m": "unknown field"}


@pytest.mark.parametrize(
    "mutate, path",
    [
        (lambda d: d["groups"][0].update(count=0), "groups[0].count"),
        (lambda d: d["origin"].update(lat_deg=123), "origin.lat_deg"),
        (lambda d: d["camps"][0].update(color="red"), "camps[0].color"),
        (lambda d: d.update(physics={"rate_hz": 120, "snapshot_hz": 50}), "physics"),
        (lambda d: d.update(environment={"turbulence": {"type": "hurricane"}}), "environment.turbulence.type"),
        (lambda d: d["groups"][0].update(layout={"type": "blob"}), "groups[0].layout.type"),
    ],
)
def test_wrong_values_are_reported_at_their_path(mutate, path):
    data = scenario_dict()
    mutate(data)
    with pytest.raises(ScenarioError) as err:
        validate_scenario(data, "s.yaml")
    assert path in _problems(err.value)


def test_group_naming_a_missing_camp():
    data = scenario_dict()
    data["groups"][0]["camp"] = "green"
    with pytest.raises(ScenarioError) as err:
        validate_scenario(data, "s.yaml")
    assert "green" in str(err.value)


def test_hil_is_refused_until_it_exists():
    data = scenario_dict()
    data["groups"][0]["link"] = "hil"
    with pytest.raises(ScenarioError, match="hil"):
        validate_scenario(data, "s.yaml")


def test_cli_prints_file_field_and_problem_and_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: bad\norigin: {lat_deg: 32, lon_deg: 116}\ncamps: [{name: a}]\n"
        "groups: [{name: g, model: imfly_fw, camp: a, count: -3}]\n"
    )
    assert main(["run", str(bad), "--duration", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "groups[0].count" in err and "greater than or equal to 1" in err


def test_cli_missing_file_exits_2(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.yaml"), "--duration", "1", "--quiet"]) == 2
    assert "cannot read file" in capsys.readouterr().err
