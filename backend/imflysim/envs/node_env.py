"""A Gymnasium environment for one node: :class:`NodeEnv`.

Observation: the node's estimate and its task's reference (``envs/observations.py``), with ``camera`` a Dict
of that and the node's camera frame (``envs/camera_feed.py``); action: one
Offboard setpoint per step, normalised (``envs/actions.py``); reward: the task's (``envs/tasks.py``).
An episode ends *terminated* when the node crashes and *truncated* after ``episode_s`` of flight.
``reset(seed=s)`` seeds the environment's generator with ``s`` and draws the scenario seed and the
waypoint from it (``envs/flight.py``): two resets with one seed fly one trajectory.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from imflysim.envs.actions import action_space, checked_action
from imflysim.envs.camera_feed import CameraFeed
from imflysim.envs.config import EnvConfig
from imflysim.envs.flight import Flight, View
from imflysim.envs.observations import observation_fields, observation_space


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
        self.observation_fields = observation_fields(self.config.sensors)
        self.camera: CameraFeed | None = None
        """The node's camera frames (``config.camera``), else ``None``."""
        state_space = observation_space(self.config.sensors)
        self.observation_space: gymnasium.spaces.Space = state_space
        if self.config.camera is not None:
            self.camera = CameraFeed(self.flight.scenario, self.node, self.config.camera, "NodeEnv")
            self.observation_space = gymnasium.spaces.Dict({"state": state_space, "camera": self.camera.space})
        self.action_space = action_space(self.config.action)
        self._episode_steps = self.config.episode_steps
        """Control periods per episode (the frozen config's, computed once)."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        snapshot = self.flight.reset(self.np_random)
        view = self.flight.look(snapshot)
        return self._observation(view), self._info(snapshot.time_s, view)

    def step(self, action):
        flight = self.flight
        if flight.snapshot is None:
            raise gymnasium.error.ResetNeeded("NodeEnv.step() before reset()")
        snapshot = flight.step((checked_action(action, self.config.action, "NodeEnv.step"),))
        view = flight.look(snapshot)
        terminated = bool(view.crashed[0])
        truncated = not terminated and flight.steps >= self._episode_steps
        obs = self._observation(view)
        return obs, float(view.rewards[0]), terminated, truncated, self._info(snapshot.time_s, view)

    def _observation(self, view: View):
        if self.camera is None:
            return view.observations[0]
        sim, snapshot = self.flight.simulation, self.flight.snapshot
        assert sim is not None and snapshot is not None
        return {"state": view.observations[0], "camera": self.camera.frame(sim.scenario, snapshot)}

    def _info(self, time_s: float, view: View) -> dict[str, Any]:
        return {"time_s": time_s, "distance_m": float(view.distance_m[0]), "node_id": self.node.node_id}

    @property
    def targets_ned_m(self) -> np.ndarray:
        """The waypoint drawn at the last reset (scenario frame), one row."""
        return self.flight.targets_ned_m

    def close(self) -> None:
        self.flight.close()
        if self.camera is not None:
            self.camera.close()
