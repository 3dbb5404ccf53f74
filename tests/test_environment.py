"""The wind: altitude profile, "1 − cos" gusts, weather presets, changes while running — flown in JSBSim."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from imflysim.errors import ScenarioError
from imflysim.physics.environment import Environment
from imflysim.sim.client import NodeClient
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario, scenario_dict

WEST_WIND = {"speed_mps": 8.0, "from_deg": 270.0, "profile": {"type": "power_law"}}


def _wind_test_sim(estimator: str = "ekf") -> Simulation:
    group = {"name": "wing", "model": "imfly_fw", "camp": "red", "altitude_m": 120, "estimator": estimator}
    return Simulation(make_scenario(groups=[group], environment={"wind": WEST_WIND}))


@pytest.mark.slow
def test_fixed_wing_ground_velocity_minus_air_velocity_is_the_configured_wind():
    sim = _wind_test_sim()
    h = NodeClient(sim, 0)
    fdm = sim.shards[0].nodes[0].fdm
    for _ in range(150):
        sim.step()
    assert h.hold().ok  # orbit: every heading, so the wind states are observable
    env = sim.shards[0]._environments[0]
    worst = 0.0
    while sim.time_s < 90.0:
        snap = sim.step()
        st = snap.states[0]
        air = fdm.air_velocity_ned_mps()
        ground = st[4:7]
        expected = 8.0 * (st[3] / 10.0) ** (1 / 7)  # the power law at the node's height
        # JSBSim's wind was set for this snapshot's height: ground − air is it (east, from the west)
        assert ground[1] - air[1] == pytest.approx(float(env.wind_ned_at(st[3], 0.0, 0.0)[1]), abs=0.05)
        worst = max(worst, abs(ground[1] - air[1] - expected), abs(ground[0] - air[0]))
    assert worst < 0.5  # the height moves within a snapshot period
    assert 8.0 * (120 / 10) ** (1 / 7) == pytest.approx(ground[1] - air[1], abs=0.5)
    # and the EKF, fusing the pitot in the orbits, has found it
    wind = sim.shards[0].fleet.groups[0].estimator.ekf.w[0]
    assert wind[1] == pytest.approx(8.0 * (120 / 10) ** (1 / 7), abs=1.5) and abs(wind[0]) < 1.5


def test_profiles_and_gusts_follow_their_laws():
    power = Environment(wind_speed_mps=10.0, wind_profile="power_law", wind_profile_exponent=1 / 7)
    assert power.profile_factor(10.0) == pytest.approx(1.0)
    assert power.profile_factor(80.0) == pytest.approx(8.0 ** (1 / 7))
    log = Environment(wind_speed_mps=10.0, wind_profile="log", wind_roughness_m=0.03)
    assert log.profile_factor(100.0) == pytest.approx(math.log(100 / 0.03) / math.log(10 / 0.03))
    assert log.profile_factor(0.0) == 0.0
    gust = Environment(wind_speed_mps=5.0, gust_amplitude_mps=4.0, gust_duration_s=2.0, gust_interval_s=10.0)
    t = np.arange(0.0, 10.0, 0.01)
    g = np.asarray(gust.gust_mps(t, 0.0))
    assert g.max() == pytest.approx(4.0, abs=1e-3) and g[t >= 2.0].max() == 0.0
    assert t[np.argmax(g)] == pytest.approx(1.0, abs=0.01)  # 1 − cos peaks mid-gust
    assert gust.gust_phase_s(7) != gust.gust_phase_s(8)


def test_weather_presets_set_wind_and_turbulence_and_fields_override():
    windy = make_scenario(environment={"weather": "windy", "wind": {"from_deg": 270}})
    env = windy.environment
    assert env.wind.speed_mps == 9.0 and env.wind.from_deg == 270 and env.turbulence.type == "milspec"
    assert env.wind.profile.type == "power_law"
    storm = make_scenario(environment={"weather": "storm"}).environment
    assert storm.wind.gusts.amplitude_mps > 0 and storm.turbulence.severity == "severe"
    with pytest.raises(ScenarioError, match="environment.weather"):
        validate_scenario(scenario_dict(environment={"weather": "hurricane"}))
    with pytest.raises(ScenarioError, match="duration_s"):
        validate_scenario(scenario_dict(environment={"wind": {"gusts": {"duration_s": 30, "interval_s": 10}}}))


@pytest.mark.slow
def test_gusts_are_flown_and_deterministic():
    env = {"wind": {"speed_mps": 5.0, "gusts": {"amplitude_mps": 6.0, "duration_s": 2.0, "interval_s": 6.0}}}
    runs = []
    for _ in range(2):
        sim = Simulation(make_scenario(environment=env))
        for _ in range(240):
            snap = sim.step()
        runs.append(snap.states.copy())
    assert np.array_equal(runs[0], runs[1])
    calm = Simulation(make_scenario(environment={"wind": {"speed_mps": 5.0}}))
    for _ in range(240):
        calm_snap = calm.step()
    assert not np.array_equal(runs[0], calm_snap.states)


def test_weather_changes_while_running_over_rest(api_settings, api_runtime):
    from imflysim.api import create_app

    with TestClient(create_app(api_settings, api_runtime)) as client:
        r = client.put("/api/sim/weather", json={"weather": "gusty", "wind": {"from_deg": 90}})
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["weather"] == "gusty" and body["wind"]["from_deg"] == 90
        assert body["wind"]["gusts"]["amplitude_mps"] > 0
        sim = api_runtime.runner.simulation
        assert sim.scenario.environment.weather == "gusty"
        bad = client.put("/api/sim/weather", json={"wind": {"speed_mps": -3}})
        assert bad.status_code == 422 or bad.status_code == 400
        assert sim.scenario.environment.wind.from_deg == 90  # unchanged by the refusal
        sim.step()
        env = sim.shards[0]._environments[0]
        assert env.wind_from_deg == 90 and env.gust_amplitude_mps == 5.0
