"""The learning environments (imflysim.envs): Gymnasium's and PettingZoo's checkers, determinism, the tasks,
the action kinds and bad input — each on the real simulation (JSBSim, our autopilot in Offboard)."""

from __future__ import annotations

import contextlib
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from imflysim.envs import NODE_ENV_ID, EnvConfig, NodeEnv, SwarmEnv
from imflysim.envs.observations import BASE_FIELDS
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.snapshot import FIELD_INDEX, SENSOR_INDEX

REL = slice(BASE_FIELDS.index("ref_north_m"), BASE_FIELDS.index("ref_down_m") + 1)
ORIGIN = {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0}


def _scenario(groups: list[dict], camps=("blue", "red")):
    return validate_scenario(
        {
            "name": "env-test",
            "seed": 0,
            "origin": ORIGIN,
            "camps": [{"name": c} for c in camps],
            "groups": groups,
        }
    )


def _quad(name: str, camp: str = "blue", count: int = 1, north_m: float = 0.0, altitude_m: float = 20.0, **extra):
    group = {"name": name, "count": count, "model": "imfly_quad", "camp": camp, "altitude_m": altitude_m}
    group["layout"] = {"type": "line", "spacing_m": 8, "center": {"north_m": north_m}}
    return group | extra


def _towards_reference(obs: np.ndarray) -> np.ndarray:
    """A proportional policy: fly at the reference (velocity actions, 5 m/s and 2 m/s limits)."""
    rel = obs[REL]
    return np.clip(np.array([rel[0] / 5.0, rel[1] / 5.0, rel[2] / 2.0]), -1.0, 1.0).astype(np.float32)


def test_node_env_passes_gymnasium_check_env():
    env = gymnasium.make(NODE_ENV_ID, config=EnvConfig(episode_s=1.0, estimator="truth"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_swarm_env_passes_pettingzoo_parallel_api_test():
    scenario = _scenario([_quad("b", "blue", count=2), _quad("r", "red", north_m=30.0)])
    env = SwarmEnv(scenario=scenario, episode_s=0.4, task="pursuit", estimator="truth")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=100)
    assert env.possible_agents == ["b-1", "b-2", "r"]
    _, infos = env.reset(seed=1)
    assert {a: i["camp"] for a, i in infos.items()} == {"b-1": "blue", "b-2": "blue", "r": "red"}
    env.close()


def _trajectory(env: NodeEnv, seed: int, steps: int) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    for k in range(steps):
        action = np.array([np.sin(0.1 * k), np.cos(0.07 * k), 0.3 * np.sin(0.05 * k)], np.float32)
        obs, reward, *_ = env.step(action)
        rows.append(np.append(obs, reward))
    truth = env.flight.snapshot.states.copy()
    return np.concatenate([np.concatenate([r.ravel() for r in rows]), truth.ravel()])


def test_reset_with_one_seed_flies_one_trajectory_on_the_ekf():
    env = NodeEnv(episode_s=5.0)
    first = _trajectory(env, seed=7, steps=60)
    second = _trajectory(env, seed=7, steps=60)
    other = _trajectory(env, seed=8, steps=60)
    env.close()
    assert np.array_equal(first, second)
    assert not np.array_equal(first, other)


def test_waypoint_reward_and_observation_lead_a_simple_policy_to_the_target():
    env = NodeEnv(episode_s=8.0, estimator="truth", target_radius_m=15.0)
    obs, info = env.reset(seed=3)
    start_distance = info["distance_m"]
    assert start_distance > 3.0
    assert np.isclose(np.linalg.norm(obs[REL]), start_distance, atol=0.05)
    hover_return, chase_return = 0.0, 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(_towards_reference(obs))
        chase_return += reward
        if terminated or truncated:
            break
    assert info["distance_m"] < 1.0
    env.reset(seed=3)
    while True:
        _, reward, terminated, truncated, _ = env.step(np.zeros(3, np.float32))
        hover_return += reward
        if terminated or truncated:
            break
    env.close()
    assert chase_return > 0.5 * hover_return  # returns are negative: the chase loses less than half the hover's


def test_formation_reference_is_the_slot_beside_the_group_leader():
    scenario = _scenario([_quad("wing", count=3, mission=None)])
    env = NodeEnv(scenario=scenario, node_id="wing-3", task="formation", estimator="truth", episode_s=4.0)
    obs, info = env.reset(seed=0)
    assert info["distance_m"] < 0.5  # it starts in its slot: 16 m east of the leader (a line across the heading)
    np.testing.assert_allclose(env.flight.roles.slot_offsets_ned_m[0], [0.0, 16.0, 0.0], atol=1e-3)
    for _ in range(100):  # fly away from the slot: the reward says so
        obs, reward, *_, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
    assert info["distance_m"] > 5.0
    assert reward < -0.1
    env.close()
    with pytest.raises(ValueError, match="node 'wing-1'"):
        NodeEnv(scenario=scenario, node_id="wing-1", task="pursuit")


def test_pursuit_reference_is_the_nearest_node_of_another_camp():
    scenario = _scenario([_quad("b", "blue"), _quad("r", "red", north_m=25.0), _quad("far", "red", north_m=-60.0)])
    env = NodeEnv(scenario=scenario, node_id="b", task="pursuit", estimator="truth")
    obs, info = env.reset(seed=0)
    np.testing.assert_allclose(obs[REL], [25.0, 0.0, 0.0], atol=0.5)
    env.close()
    swarm = SwarmEnv(scenario=scenario, task="pursuit", pursuer_camp="red", estimator="truth")
    obs, _ = swarm.reset(seed=0)
    _, rewards, *_ = swarm.step({a: np.zeros(3, np.float32) for a in swarm.agents})
    assert rewards["b"] > 0 > rewards["r"]  # the evader is paid the distance the pursuer is charged
    assert rewards["b"] == pytest.approx(-rewards["r"], rel=1e-6)
    swarm.close()


@pytest.mark.parametrize(
    "action_kind, action, axis, sign",
    [
        ("position", [1.0, 0.0, 0.0], 0, 1.0),
        ("attitude_thrust", [0.4, 0.0, 0.0, 0.0], 1, 1.0),  # roll right: accelerate east
        ("velocity", [0.0, 0.0, -1.0], 2, -1.0),  # climb
    ],
)
def test_each_action_kind_moves_the_node_its_way(action_kind, action, axis, sign):
    env = NodeEnv(action=action_kind, estimator="truth", episode_s=3.0)
    env.reset(seed=0)
    before = env.flight.look(env.flight.snapshot).truth_ned_m[0].copy()
    assert env.action_space.shape == (len(action),)
    for _ in range(75):
        _, _, terminated, _, _ = env.step(np.array(action, np.float32))
        assert not terminated
    moved = env.flight.look(env.flight.snapshot).truth_ned_m[0] - before
    env.close()
    assert sign * moved[axis] > 1.0


def test_a_crash_terminates_the_episode_with_the_penalty():
    env = NodeEnv(action="attitude_thrust", estimator="truth", episode_s=10.0, crash_penalty=50.0)
    env.reset(seed=0)
    for _ in range(500):
        _, reward, terminated, truncated, _ = env.step(np.array([0.0, 0.0, 0.0, -1.0], np.float32))  # motors idle
        if terminated or truncated:
            break
    env.close()
    assert terminated and not truncated
    assert reward < -50.0


def test_bad_settings_and_actions_are_refused_with_what_and_where():
    with pytest.raises(ValueError, match="EnvConfig.control_hz"):
        EnvConfig(control_hz=0)
    with pytest.raises(ValueError, match="EnvConfig.action: one of"):
        EnvConfig(action="teleport")
    with pytest.raises(ValueError, match="EnvConfig.physics_hz: must be a whole multiple"):
        EnvConfig(physics_hz=120.0)
    with pytest.raises(ValueError, match="no node 'ghost'"):
        NodeEnv(node_id="ghost")
    with pytest.raises(ValueError, match="pursuit: node 'quad' has no node of another camp"):
        NodeEnv(task="pursuit")
    env = NodeEnv(estimator="truth")
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(3, np.float32))
    env.reset(seed=0)
    frame = env.flight.simulation.frame
    with pytest.raises(ValueError, match=r"NodeEnv.step: an action is 3 numbers \(velocity\), not shape \(4,\)"):
        env.step(np.zeros(4, np.float32))
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([0.0, np.nan, 0.0]))
    assert env.flight.simulation.frame == frame  # nothing flew
    env.step(np.zeros(3, np.float32))
    env.close()
    swarm = SwarmEnv(scenario=_scenario([_quad("b", count=2)]), estimator="truth")
    swarm.reset(seed=0)
    with pytest.raises(ValueError, match=r"no action for the live agents \['b-2'\]"):
        swarm.step({"b-1": np.zeros(3)})
    with pytest.raises(ValueError, match=r"no agents \['x'\]"):
        swarm.step({"b-1": np.zeros(3), "b-2": np.zeros(3), "x": np.zeros(3)})
    swarm.close()


def test_gymnasium_vector_env_steps_several_environments_in_lockstep():
    envs = gymnasium.vector.SyncVectorEnv([lambda: NodeEnv(estimator="truth", episode_s=1.0)] * 2)
    obs, _ = envs.reset(seed=[1, 2])
    assert obs.shape == (2, len(BASE_FIELDS))
    assert not np.array_equal(obs[0], obs[1])  # two seeds, two waypoints
    obs, rewards, terminated, truncated, _ = envs.step(np.zeros((2, 3), np.float32))
    assert rewards.shape == (2,) and not terminated.any() and not truncated.any()
    envs.close()


def test_sensor_values_join_the_observation_on_request():
    env = NodeEnv(sensors=True, estimator="truth")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (len(env.observation_fields),) == (len(BASE_FIELDS) + 7,)
    fields = dict(zip(env.observation_fields, obs))
    assert fields["imu_accel_z_mps2"] == pytest.approx(-9.8, abs=1.0)  # hovering: the specific force is −g (FRD)
    rows = env.flight.snapshot.sensor_rows[env.flight.indices[0]]
    for name in ("imu_gyro_x_radps", "imu_accel_z_mps2", "baro_alt_m"):
        assert fields[name] == np.float32(rows[SENSOR_INDEX[name]])
    assert fields["baro_alt_m"] > 30.0  # the pressure altitude of a node 20 m above a field at 25 m
    env.close()


@pytest.mark.slow
def test_a_swarm_in_worker_processes_flies_as_in_one_process():
    scenario = _scenario([_quad("b", count=4)])
    runs = []
    for workers in (1, 2):
        env = SwarmEnv(scenario=scenario, workers=workers, episode_s=2.0)
        obs, _ = env.reset(seed=5)
        rows = [np.stack([obs[a] for a in env.possible_agents])]
        for _ in range(20):
            obs, *_ = env.step({a: np.array([0.5, -0.3, 0.1 * j], np.float32) for j, a in enumerate(env.agents)})
            rows.append(np.stack([obs[a] for a in env.possible_agents]))
        runs.append(np.stack(rows))
        assert len(env.flight.simulation.hosts) == workers
        env.close()
    assert np.array_equal(runs[0], runs[1])


def test_the_camera_frame_joins_the_observation_and_sees_another_vehicle():
    camera = {"kind": "eo", "width_px": 160, "height_px": 120, "hfov_deg": 60.0, "frame_rate_hz": 50.0}
    scenario = _scenario([_quad("eye", cameras=[camera]), _quad("other", "red", north_m=8.0)])
    env = NodeEnv(scenario=scenario, node_id="eye", camera="eo", estimator="truth", episode_s=1.0)
    assert env.observation_space["camera"].shape == (120, 160, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs["camera"].dtype == np.uint8 and obs["camera"].shape == (120, 160, 3)
    assert obs["state"].shape == (len(BASE_FIELDS),)
    cached = env.camera.service.cached("eye", env.camera.kind)
    labels = cached.describe["labels"]
    assert [label["node_id"] for label in labels] == ["other"]  # 8 m ahead, in view
    env.close()
    with pytest.raises(ValueError, match="node 'other' has no ir camera"):
        NodeEnv(scenario=scenario, node_id="other", camera="ir")


def test_swarm_env_gives_each_agent_its_camera_frame_and_passes_the_checker():
    eo = {"kind": "eo", "width_px": 320, "height_px": 240, "hfov_deg": 60.0, "frame_rate_hz": 50.0}
    ir = {"kind": "ir", "width_px": 80, "height_px": 64, "hfov_deg": 60.0, "frame_rate_hz": 50.0}
    # two blue quadrotors 8 m apart side by side, looking north; a red one 12 m north of them (18° off each axis)
    scenario = _scenario(
        [
            _quad("b", "blue", count=2, cameras=[eo, ir]),
            _quad("r", "red", north_m=12.0, cameras=[{**ir, "width_px": 40, "height_px": 32}]),
        ]
    )
    with contextlib.closing(
        SwarmEnv(scenario=scenario, episode_s=0.2, task="pursuit", camera="ir", estimator="truth")
    ) as env:
        assert {a: env.observation_space(a)["camera"].shape for a in env.possible_agents} == {
            "b-1": (64, 80, 1),
            "b-2": (64, 80, 1),
            "r": (32, 40, 1),  # each agent at its own group's resolution
        }
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            parallel_api_test(env, num_cycles=20)
    with contextlib.closing(
        SwarmEnv(scenario=scenario, agents=("b-1", "b-2"), episode_s=0.2, camera="eo", estimator="truth")
    ) as env:
        observations, _ = env.reset(seed=3)
        for agent, obs in observations.items():
            assert obs["camera"].dtype == np.uint8 and obs["camera"].shape == (240, 320, 3), agent
            assert env.observation_space(agent).contains(obs)
        service = env.cameras["b-1"].service
        assert env.cameras["b-2"].service is service  # one camera process for the swarm
        boxes = {
            a: {x["node_id"]: x["bbox_px"] for x in service.cached(a, env.config.camera).describe["labels"]}
            for a in observations
        }
        # the red one ahead of both: right of the image's centre for b-1 (west), left of it for b-2 (east)
        assert set(boxes["b-1"]) == {"r"} and set(boxes["b-2"]) == {"r"}, boxes
        assert boxes["b-1"]["r"][0] > 160 + 40 and boxes["b-2"]["r"][2] < 160 - 40, boxes
        assert not np.array_equal(observations["b-1"]["camera"], observations["b-2"]["camera"])  # two views, two frames
        observations, *_ = env.step({a: np.zeros(3, np.float32) for a in env.agents})
        assert all(obs["camera"].shape == (240, 320, 3) for obs in observations.values())
    with pytest.raises(ValueError, match=r"SwarmEnv: node 'r' has no eo camera \(its group 'r' carries: ir"):
        SwarmEnv(scenario=scenario, camera="eo")


def test_agents_of_a_ground_scenario_start_in_the_air_hovering_armed_in_offboard():
    from imflysim.autopilot.interface import MODE_CODES, FlightMode

    scenario = _scenario([_quad("q", altitude_m=0.0), _quad("parked", "red", north_m=30.0, altitude_m=0.0)])
    grounded = NodeEnv(scenario=scenario, node_id="q", episode_s=2.0)
    grounded.reset(seed=2)
    assert -grounded.flight.snapshot.ned_m[0, 2] < 1.0  # the scenario's start: on the ground
    grounded.close()
    env = NodeEnv(scenario=scenario, node_id="q", start_altitude_m=15.0, episode_s=4.0)
    env.reset(seed=2)
    snapshot, table = env.flight.snapshot, env.flight.snapshot.autopilot
    assert abs(-snapshot.ned_m[0, 2] - 15.0) < 1.5
    assert table.armed[0] and table.mode[0] == MODE_CODES[FlightMode.OFFBOARD]
    assert np.linalg.norm(snapshot.states[0, [FIELD_INDEX[f] for f in ("vel_n_mps", "vel_e_mps", "vel_d_mps")]]) < 1.0
    assert -snapshot.ned_m[1, 2] < 1.0 and not table.armed[1]  # the node that is no agent stays parked
    for _ in range(100):  # and it flies: 2 s asking for 2 m/s up (1.6 m in the first second, measured)
        env.step(np.array([0.0, 0.0, -1.0], np.float32))
    assert -env.flight.snapshot.ned_m[0, 2] > 15.0 + 2.0
    env.close()
    for bad in (-1.0, 0.0, 20_000.0, float("nan")):
        with pytest.raises(ValueError, match="EnvConfig.start_altitude_m"):
            EnvConfig(start_altitude_m=bad)


@pytest.mark.slow
def test_the_cem_example_trains_and_writes_its_learning_curve(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).parents[1] / "examples" / "train_waypoint_cem.py"
    out = tmp_path / "cem.json"
    args = ["--generations", "2", "--population", "2", "--elite", "1", "--episodes", "1", "--test-seeds", "1"]
    args += ["--envs", "2", "--episode-s", "0.4", "--estimator", "truth", "--json", str(out)]
    subprocess.run([sys.executable, str(script), *args], check=True, capture_output=True, timeout=240)
    result = json.loads(out.read_text())
    assert [row["generation"] for row in result["curve"]] == [1, 2]
    assert all(np.isfinite(row["test_return"]) and row["test_return"] < 0 for row in result["curve"])
    assert len(result["policy"]) == 3 * len(BASE_FIELDS) + 3


def test_without_the_learn_extra_the_import_says_what_to_install():
    import subprocess
    import sys

    code = "import sys; sys.modules['pettingzoo'] = None; import imflysim.envs"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    assert "imflysim.envs needs gymnasium and pettingzoo (pettingzoo is missing): pip install 'imflysim[learn]'" in (
        done.stderr
    )
