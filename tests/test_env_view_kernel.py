"""``Flight.look`` through envs/view_kernel.py against the numpy code it replaced (commit 9cc672d: one
``LocalFrame.ned`` of the truth and the estimates, ``tasks.rewards``, ``np.linalg.norm``, ``observations.observe``),
bit for bit, on real snapshots (waypoint, formation and pursuit tasks, with and without the sensor columns, an EKF
and truth) and on made-up rows with NaN, infinities and values past the limits."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from imflysim.envs import EnvConfig, NodeEnv, SwarmEnv
from imflysim.envs.flight import Flight
from imflysim.envs.observations import OBSERVATION_LIMIT, SENSOR_COLUMNS, observe
from imflysim.envs.tasks import references, rewards
from imflysim.envs.view_kernel import score_and_observe
from imflysim.sim.node import NodeStatus
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.snapshot import FIELD_INDEX, Snapshot

_LAT, _LON, _ALT = FIELD_INDEX["lat_deg"], FIELD_INDEX["lon_deg"], FIELD_INDEX["alt_amsl_m"]


def _numpy_look(flight: Flight, snapshot: Snapshot):
    """``Flight.look`` at commit 9cc672d: (observations, rewards, distance, crashed, truth of the agents)."""
    k = len(flight.indices)
    truth_rows = flight._every_node if flight.roles.needs_others else flight.indices
    states = snapshot.states
    lat, lon, alt = states[truth_rows, _LAT], states[truth_rows, _LON], states[truth_rows, _ALT]
    e = snapshot.estimates
    if e is not None:
        i = flight.indices
        lat = np.concatenate([lat, e.lat_deg[i]])
        lon = np.concatenate([lon, e.lon_deg[i]])
        alt = np.concatenate([alt, e.alt_amsl_m[i]])
    n, east, d = flight.frame.ned(lat, lon, alt)
    ned = np.stack([np.asarray(n), np.asarray(east), np.asarray(d)], axis=1).reshape(-1, 3)
    m = len(truth_rows)
    truth = ned[:m]
    est = ned[m:] if e is not None else np.full((k, 3), np.nan)
    agents = truth[flight.indices] if flight.roles.needs_others else truth
    ref, ref_vel = references(snapshot, flight.roles, agents, flight.targets_ned_m, truth)
    distance = np.linalg.norm(ref - agents, axis=1)
    crashed = snapshot.status[flight.indices] != NodeStatus.ACTIVE
    reward = rewards(flight.roles, distance, flight.dt_s) - np.where(crashed, flight.config.crash_penalty, 0.0)
    obs = observe(snapshot, flight.indices, est, ref, ref_vel, flight.config.sensors)
    return obs, reward, distance, crashed, agents


def _scenario():
    quad = {"model": "imfly_quad", "altitude_m": 20}
    return validate_scenario(
        {
            "name": "look",
            "origin": {"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 25.0},
            "camps": [{"name": "blue"}, {"name": "red"}],
            "groups": [
                {**quad, "name": "b", "count": 3, "camp": "blue", "layout": {"type": "line", "spacing_m": 8}},
                {**quad, "name": "r", "count": 2, "camp": "red", "layout": {"center": {"north_m": 40.0}}},
            ],
        }
    )


@pytest.mark.parametrize(
    "make",
    [
        lambda: NodeEnv(EnvConfig(episode_s=2.0)),
        lambda: NodeEnv(EnvConfig(episode_s=2.0, estimator="truth", sensors=True)),
        lambda: SwarmEnv(EnvConfig(scenario=_scenario(), episode_s=2.0, task="formation", sensors=True)),
        lambda: SwarmEnv(EnvConfig(scenario=_scenario(), episode_s=2.0, task="pursuit", estimator="truth")),
    ],
    ids=["node-ekf", "node-truth-sensors", "swarm-formation-sensors", "swarm-pursuit"],
)
def test_look_gives_the_numpy_codes_bits(make):
    env = make()
    rng = np.random.default_rng(1)
    try:
        env.reset(seed=2)
        for _ in range(12):
            if isinstance(env, SwarmEnv):
                env.step({a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in env.agents})
            else:
                env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            flight = env.flight
            view = flight.look(flight.snapshot)
            want = _numpy_look(flight, flight.snapshot)
            for got, expected in zip(
                (view.observations, view.rewards, view.distance_m, view.crashed, view.truth_ned_m), want
            ):
                assert got.dtype == expected.dtype and got.shape == expected.shape
                assert got.tobytes() == expected.tobytes()
    finally:
        env.close()


def test_the_observation_clips_and_zeroes_as_the_numpy_code():
    """NaN → 0, ±inf and values past the limit → ±OBSERVATION_LIMIT, the rest as float32 rounds them; a crashed
    agent's reward loses the penalty; no estimate: the estimate's columns are 0."""
    rng = np.random.default_rng(4)
    k = 5
    special = np.array([np.nan, np.inf, -np.inf, 2e4, -2e4, 1e4, -1e4, 0.0, -0.0, 1.0000001])
    for trial in range(40):
        agents, ref, ref_vel, est = (rng.choice(special, (k, 3)) * rng.uniform(0.5, 2.0, (k, 3)) for _ in range(4))
        if trial % 2:
            agents, ref = rng.normal(0.0, 50.0, (k, 3)), rng.normal(0.0, 50.0, (k, 3))
        vel, euler = rng.choice(special, (k, 3)), rng.uniform(-4.0, 4.0, (k, 3))
        sensor_rows = rng.choice(special, (k, 7))
        crashed = rng.random(k) < 0.4
        signs = rng.choice([-1.0, 1.0], k)
        has_estimate = trial % 3 != 0
        rows = np.arange(k)
        got = score_and_observe(
            agents, ref, ref_vel, signs, crashed, 50.0, 0.02, has_estimate, est, vel, euler, rows, sensor_rows,
            OBSERVATION_LIMIT,
        )  # fmt: skip
        with np.errstate(invalid="ignore", over="ignore"):  # inf − inf and the like: NaN, as in a real flight's
            distance = np.linalg.norm(ref - agents, axis=1)
            reward = signs * distance * 0.02 - np.where(crashed, 50.0, 0.0)

        table = np.zeros((k, int(SENSOR_COLUMNS.max()) + 1))
        table[:, SENSOR_COLUMNS] = sensor_rows
        snapshot = SimpleNamespace(
            estimates=SimpleNamespace(vel_ned_mps=vel, euler_rad=euler) if has_estimate else None, sensor_rows=table
        )
        with np.errstate(invalid="ignore", over="ignore"):
            want = observe(snapshot, rows, est, ref, ref_vel, True)  # type: ignore[arg-type]
        assert got[0].tobytes() == distance.tobytes() and got[1].tobytes() == reward.tobytes()
        assert got[2].tobytes() == want.tobytes(), trial


def test_the_action_check_clips_as_np_clip_and_refuses_what_is_not_finite():
    """``checked_action`` (a few Python floats clipped with ``min``/``max``) gives ``np.clip``'s float64 bits: ±0,
    the limits, values past them, float32 input; NaN and infinities are a ``ValueError`` naming the action."""
    from imflysim.envs.actions import checked_action
    from imflysim.envs.config import ACTION_WIDTH, ActionKind

    rng = np.random.default_rng(9)
    special = np.array([0.0, -0.0, 1.0, -1.0, 1.0000001, -1.0000001, 5e-324, -5e-324, 3.0, -1e300])
    for kind in ActionKind:
        width = ACTION_WIDTH[kind]
        for trial in range(200):
            a = rng.choice(special, width) if trial % 2 else rng.normal(0.0, 1.5, width)
            action = a.astype(np.float32) if trial % 4 == 0 else a  # (float32 on the normal draws: no overflow)
            got = checked_action(action, kind, "test")
            want = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
            assert got.dtype == want.dtype and got.shape == want.shape and got.tobytes() == want.tobytes()
        for bad in (np.nan, np.inf, -np.inf):
            action = np.zeros(width)
            action[-1] = bad
            with pytest.raises(ValueError, match="non-finite"):
                checked_action(action, kind, "test")
