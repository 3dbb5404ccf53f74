"""The scenario's swarm sections: ``groups[].onboard``, ``groups[].formation``, ``engagement`` — the worked
example of docs/scenarios.md validates, and bad values are refused at their field path."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from imflysim.errors import ScenarioError
from imflysim.schema.swarm import FormationControl, FormationShape, OnHit, SafeMode
from imflysim.sim.scenarios import validate_scenario
from scenario_factory import BASE, scenario_dict

DOCS = Path(__file__).parents[1] / "docs"


def _example() -> dict:
    text = (DOCS / "scenarios.md").read_text()
    block = text.split("<!-- swarm example -->", 1)[1].split("```yaml", 1)[1].split("```", 1)[0]
    return yaml.safe_load(block)


def _problems(data: dict) -> list[tuple[str, str]]:
    with pytest.raises(ScenarioError) as err:
        validate_scenario(data, "s.yaml")
    return list(err.value.problems)


def _groups(**quad) -> list[dict]:
    groups = copy.deepcopy(BASE["groups"])
    groups[1].update(quad)
    return groups


def test_the_worked_example_validates():
    s = validate_scenario(_example(), "example.yaml")
    red = s.groups[0]
    assert red.formation.shape is FormationShape.DIAMOND and red.formation.control is FormationControl.CONSENSUS
    assert red.formation.changes[0].shape is FormationShape.ECHELON_RIGHT
    blue = s.groups[1]
    assert blue.onboard.class_ == "imflysim.swarm.examples.pursuit:Pursuit" and blue.onboard.safe_mode is SafeMode.RTL
    assert s.engagement.on_hit is OnHit.LAND and s.engagement.weapon_of("blue").pk == pytest.approx(0.5)


def test_no_swarm_sections_mean_none():
    s = validate_scenario(scenario_dict(), "s.yaml")
    assert s.engagement is None and all(g.onboard is None and g.formation is None for g in s.groups)


@pytest.mark.parametrize(
    "quad, path, words",
    [
        (
            {"onboard": {"class": "imflysim.swarm.examples.pursuit:Pursuit", "config": {"max_speed_mps": -1}}},
            "groups[1].onboard",
            "config.max_speed_mps: Input should be greater than 0",
        ),
        (
            {"onboard": {"class": "imflysim.swarm.examples.pursuit:Pursuit", "config": {"speed": 3}}},
            "groups[1].onboard",
            "config.speed: Extra inputs are not permitted",
        ),
        (
            {"onboard": {"class": "no_such_package.algo:Mine"}},
            "groups[1].onboard",
            "module 'no_such_package.algo' not found",
        ),
        (
            {"onboard": {"class": "imflysim.swarm.examples.pursuit"}},
            "groups[1].onboard.class",
            "is not 'package.module:ClassName'",
        ),
        (
            {"onboard": {"class": "imflysim.swarm.examples.pursuit:Pursuit", "rate_hz": 0}},
            "groups[1].onboard.rate_hz",
            "greater than 0",
        ),
        (
            {"onboard": {"class": "imflysim.swarm.examples.pursuit:Pursuit", "safe_mode": "land"}},
            "groups[1].onboard.safe_mode",
            "'hold' or 'rtl'",
        ),
        ({"formation": {"shape": "triangle"}}, "groups[1].formation.shape", "'diamond'"),
        ({"formation": {"spacing_m": 0}}, "groups[1].formation.spacing_m", "greater than 0"),
        ({"formation": {"leader": "quad-9"}}, "groups[1]", "formation.leader: 'quad-9' is not a node of the group"),
        (
            {"formation": {"shape": "user", "slots": [{}, {"forward_m": -5}, {"forward_m": -10}]}},
            "groups[1]",
            "formation.slots: 3 slots for 2 nodes",
        ),
        (
            {"formation": {"shape": "user", "slots": [{"forward_m": 1}, {"forward_m": -5}]}},
            "groups[1].formation",
            "slots[0] is the leader's and must be at the origin",
        ),
        (
            {"formation": {"changes": [{"at_s": 20, "shape": "column"}, {"at_s": 10, "shape": "v"}]}},
            "groups[1].formation",
            "changes must be in time order",
        ),
        (
            {"formation": {"changes": [{"at_s": 20, "shape": "hexagon"}]}},
            "groups[1].formation.changes[0].shape",
            "'diamond'",
        ),
        ({"count": 1, "formation": {}}, "groups[1]", "a formation needs at least two nodes"),
    ],
)
def test_bad_group_values_are_refused_at_their_field_path(quad, path, words):
    problems = _problems(scenario_dict(groups=_groups(**quad)))
    assert any(p == path and words in m for p, m in problems), problems


@pytest.mark.parametrize(
    "engagement, path, words",
    [
        ({"weapon": {"pk": 1.5}}, "engagement.weapon.pk", "less than or equal to 1"),
        ({"weapon": {"half_angle_deg": 0}}, "engagement.weapon.half_angle_deg", "greater than 0"),
        ({"weapon": {"ammunition": -1}}, "engagement.weapon.ammunition", "greater than or equal to 0"),
        ({"weapon": {"range_m": 100, "min_range_m": 200}}, "engagement.weapon", "min_range_m (200.0) must be below"),
        ({"camp_weapons": {"green": {}}}, "", "engagement.camp_weapons names camp 'green'"),
        ({"unarmed_camps": ["red"], "camp_weapons": {"red": {}}}, "", "both in camp_weapons and unarmed_camps"),
        ({"on_hit": "explode"}, "engagement.on_hit", "'land' or 'remove'"),
    ],
)
def test_bad_engagement_values_are_refused_at_their_field_path(engagement, path, words):
    problems = _problems(scenario_dict(engagement=engagement))
    assert any(p == path and words in m for p, m in problems), problems
