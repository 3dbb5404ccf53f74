"""Small scenarios for tests, built as dicts (so a test can break one field at a time)."""

from __future__ import annotations

import copy

from imflysim.schema.scenario import Scenario
from imflysim.sim.scenarios import validate_scenario

BASE = {
    "name": "test",
    "seed": 7,
    "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
    "camps": [{"name": "red", "color": "#e03c31"}, {"name": "blue", "color": "#2f6fdf"}],
    "groups": [
        {
            "name": "wing",
            "count": 2,
            "model": "imfly_fw",
            "camp": "red",
            "altitude_m": 120,
            "layout": {"type": "line", "spacing_m": 60},
        },
        {
            "name": "quad",
            "count": 2,
            "model": "imfly_quad",
            "camp": "blue",
            "altitude_m": 30,
            "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": 200}},
        },
    ],
}


def scenario_dict(**overrides) -> dict:
    data = copy.deepcopy(BASE)
    data.update(copy.deepcopy(overrides))
    return data


def make_scenario(**overrides) -> Scenario:
    return validate_scenario(scenario_dict(**overrides), "<test>")
