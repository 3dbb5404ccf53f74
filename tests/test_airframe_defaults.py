"""The real airframes (carbonz_t28, crazyflie21) have their own PX4 defaults and fly scenario missions on them."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from imflysim.autopilot.params import AIRFRAME_DEFAULTS, ParamStore
from imflysim.errors import ModelError
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.sim.client import NodeClient
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.simulation import Simulation
from scenario_factory import scenario_dict


@pytest.mark.parametrize("model", sorted(AIRFRAME_DEFAULTS))
def test_every_airframe_default_is_a_value_its_parameter_takes(model):
    store = ParamStore(resolve_model(model).type, model)
    for name, value in AIRFRAME_DEFAULTS[model].items():
        assert name in store, f"{model}: {name} is not a parameter of a {store.defs[0].group} vehicle"
        assert store.check(name, value) == "", f"{model}: {store.check(name, value)}"
        assert store[name] == value


def _fly(scenario: dict, seconds: float):
    sim = Simulation(validate_scenario(scenario, "<test>"))
    states, autopilot = [], []
    while sim.time_s < seconds:
        snap = sim.step()
        states.append(snap.node_state(0))
        autopilot.append(snap.node_autopilot(0))
        assert snap.status[0] == 0, f"the vehicle crashed at t = {sim.time_s:.2f} s"
    return sim, states, autopilot


@pytest.mark.slow
def test_the_crazyflie_flies_a_room_sized_mission_and_lands_at_home():
    """Take off to 1.5 m, two waypoints 1.5 m apart, land at home: in 20 s, along the path (no loops while it turns
    to face the next waypoint), landed and disarmed, with most of its 250 mAh cell left."""
    mission = {
        "items": [
            {"command": "takeoff", "alt_m": 1.5},
            {"command": "waypoint", "north_m": 1.5, "east_m": 0.0, "alt_m": 1.5},
            {"command": "waypoint", "north_m": 1.5, "east_m": 1.5, "alt_m": 1.5},
            {"command": "land", "north_m": 0.0, "east_m": 0.0},
        ]
    }
    # estimator: truth — a room-sized flight navigates on motion capture (as NanoBench's were flown), not on a GPS
    # whose own slow error is metres
    scenario = scenario_dict(
        groups=[
            {
                "name": "cf",
                "model": "crazyflie21",
                "camp": "red",
                "altitude_m": 0,
                "mission": mission,
                "estimator": "truth",
            }
        ],
        physics={"rate_hz": 500.0, "snapshot_hz": 100.0},
    )  # a 27 g quad: physics at 500 Hz
    sim, states, autopilot = _fly(scenario, 20.0)
    ned = np.array([s["position_ned_m"] for s in states])
    assert autopilot[-1]["mission_current"] == 3 and autopilot[-1]["landed"] and not autopilot[-1]["armed"]
    assert ned[:, 2].min() < -1.3  # it did climb
    assert np.hypot(*ned[-1, :2]) < 0.3  # home
    assert ned[:, 0].min() > -0.5 and ned[:, 0].max() < 2.1 and ned[:, 1].min() > -0.5 and ned[:, 1].max() < 2.1
    assert autopilot[-1]["battery_pct"] > 90.0


@pytest.mark.slow
def test_the_carbon_z_t28_flies_a_mission_on_its_own_cruise():
    """From 100 m: three waypoints 500 m apart, in 90 s, at its own cruise (ALFA's 16 m/s) and on height: the TECS
    feed-forward starts from the model's trim throttle (0.13), not PX4's 0.6, and holds the height within a metre
    (on PX4's defaults it strays 1.5 m)."""
    mission = {
        "items": [
            {"command": "waypoint", "north_m": 500.0, "east_m": 0.0, "alt_m": 100.0},
            {"command": "waypoint", "north_m": 500.0, "east_m": 500.0, "alt_m": 100.0},
            {"command": "waypoint", "north_m": 0.0, "east_m": 500.0, "alt_m": 100.0},
        ]
    }
    # estimator: truth — this is the TECS trim's test; the estimate's height error is tests/test_estimator.py's
    scenario = scenario_dict(
        groups=[
            {
                "name": "t28",
                "model": "carbonz_t28",
                "camp": "red",
                "altitude_m": 100,
                "mission": mission,
                "estimator": "truth",
            }
        ]
    )
    sim, states, autopilot = _fly(scenario, 90.0)
    h = NodeClient(sim, 0)
    assert [h.param_get(n).value for n in ("FW_AIRSPD_TRIM", "FW_THR_TRIM", "BAT1_N_CELLS")] == [16.0, 0.13, 6]
    assert autopilot[-1]["mission_current"] >= 2
    settled = [s for s in states if s["time_s"] > 10.0]
    airspeed = np.array([s["airspeed_mps"] for s in settled])
    height = np.array([s["alt_agl_m"] for s in settled])
    assert np.abs(airspeed - 16.0).max() < 0.5
    assert np.abs(height - 100.0).max() < 1.0


def _crazyflie_with(tmp_path: Path, **meta) -> Path:
    shutil.copytree(DEFAULT_AIRCRAFT_DIR / "crazyflie21", tmp_path / "crazyflie21")
    meta_file = tmp_path / "crazyflie21" / "imflysim.yaml"
    meta_file.write_text(yaml.safe_dump({**yaml.safe_load(meta_file.read_text()), **meta}))
    return meta_file


def test_each_real_airframe_gives_the_battery_its_own_power_scale():
    assert resolve_model("crazyflie21").electric_power_max_w == 9.0
    assert resolve_model("carbonz_t28").electric_power_max_w == 1330.0
    assert resolve_model("imfly_quad").electric_power_max_w is None  # the battery model's default for its type


@pytest.mark.parametrize("bad", [-9.0, 0, "lots", True, float("nan")])
def test_a_bad_power_scale_is_refused_naming_the_file_and_the_key(tmp_path, bad):
    meta_file = _crazyflie_with(tmp_path, electric_power_max_w=bad)
    with pytest.raises(ModelError, match="electric_power_max_w must be a positive number") as err:
        resolve_model("crazyflie21", tmp_path)
    assert str(meta_file) in str(err.value)
