"""A Gymnasium environment for one node: :class:`NodeEnv`.

Observation: the node's estimate and its task's reference (``envs/observations.py``); action: one
Offboard setpoint per step, normalised (``envs/actions.py``); reward: the task's (``envs/tasks.py``).
An episode ends *terminated* when the node crashes and *truncated* after ``episode_s`` of flight.
``reset(seed=s)`` rebuilds the scenario with a scenario seed drawn from the environment's generator
seeded with ``s``, and draws the waypoint from it: two resets with one seed fly one trajectory.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from imflysim.envs.actions import action_space, checked_action, to_setpoint
from imflysim.envs.config import ActionKind, EnvConfig
from imflysim.envs.flight import Flight
from imflysim.envs.observations import estimated_ned, observation_fields, observation_space, observe
from imflysim.envs.tasks import assign_roles, draw_targets, references, rewards
from imflysim.sim.node import NodeStatus

_SEED_LIMIT = 2**31 - 1
"""Scenario seeds are drawn below this (the scenario schema's bound)."""


class NodeEnv(gymnasium.Env):
    """One node of a scenario flown by an agent (see module docstring). ``NodeEnv(config)`` or keyword
    arguments of :class:`EnvConfig` (``NodeEnv(task="pursuit", scenario="scenarios/red-vs-blue.yaml")``)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, config: EnvConfig | None = None, **settings):
        if config is not None and settings:
            raise ValueError(f"NodeEnv: give a config or settings, not both (settings {sorted(settings)})")
        self.config = config if config is not None else EnvConfig(**settings)
        wanted = None if self.config.node_id is None else (self.config.node_id,)
        self.flight = Flight(self.config, wanted, "NodeEnv", single=True)
        self.node = self.flight.nodes[int(self.flight.indices[0])]
        self.roles = assign_roles(
            self.config, self.flight.nodes, self.flight.indices, self.flight.start_ned_m, "NodeEnv"
        )
        self.observation_space = observation_space(self.config.sensors)
        self.action_space = action_space(self.config.action)
        self.observation_fields = observation_fields(self.config.sensors)
        self.targets_ned_m = np.zeros((1, 3))
        """The waypoint drawn at the last reset (scenario frame)."""
        self._agent_ned_m = np.zeros((1, 3))
        self._ref_ned_m = np.zeros((1, 3))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        scenario_seed = int(rng.integers(0, _SEED_LIMIT))
        self.targets_ned_m = draw_targets(self.config, self.flight.start_ned_m[self.flight.indices], rng)
        snapshot = self.flight.reset(scenario_seed)
        obs, distance = self._observe(snapshot)
        return obs, self._info(snapshot, distance)

    def step(self, action):
        flight = self.flight
        a = checked_action(action, self.config.action, "NodeEnv.step")
        snapshot = flight.snapshot
        if snapshot is None:
            raise gymnasium.error.ResetNeeded("NodeEnv.step() before reset()")
        est_local = None
        if self.config.action is ActionKind.POSITION:
            est_local = estimated_ned(snapshot, flight.indices, flight.node_frames[0])[0]
        snapshot = flight.step((to_setpoint(a, self.config, est_local),))
        obs, distance = self._observe(snapshot)
        reward = float(rewards(self.roles, self._agent_ned_m, self._ref_ned_m, flight.dt_s)[0])
        terminated = bool(snapshot.status[flight.indices[0]] != NodeStatus.ACTIVE)
        if terminated:
            reward -= self.config.crash_penalty
        truncated = not terminated and flight.steps >= self.config.episode_steps
        return obs, reward, terminated, truncated, self._info(snapshot, distance)

    def _observe(self, snapshot) -> tuple[np.ndarray, float]:
        flight = self.flight
        self._agent_ned_m = flight.truth_ned(snapshot)
        ref, ref_vel = references(snapshot, self.roles, self._agent_ned_m, self.targets_ned_m)
        self._ref_ned_m = ref
        est = estimated_ned(snapshot, flight.indices, flight.frame)
        obs = observe(snapshot, flight.indices, est, ref, ref_vel, self.config.sensors)[0]
        return obs, float(np.linalg.norm(ref[0] - self._agent_ned_m[0]))

    def _info(self, snapshot, distance_m: float) -> dict[str, Any]:
        return {"time_s": snapshot.time_s, "distance_m": distance_m, "node_id": self.node.node_id}

    def close(self) -> None:
        self.flight.close()
