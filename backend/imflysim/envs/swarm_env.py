"""A PettingZoo ``ParallelEnv`` for a swarm: :class:`SwarmEnv`, one agent per node, camps as teams.

Agents are named by node id; each has the observation and action spaces of :class:`NodeEnv`
(one shared object per kind), and ``infos[agent]["camp"]`` says its team. Every ``step(actions)``
sends each live agent's setpoint and advances the whole simulation one control period, in lockstep.
A crashed agent is terminated (and leaves ``agents``); all are truncated after ``episode_s``.
Pursuit makes teams of the camps: ``pursuer_camp`` pursues, the others evade (``envs/tasks.py``).
With ``camera`` (``eo`` or ``ir``) each agent's observation is a Dict of ``state`` (the vector) and ``camera``
(its node's preview frame at the resolution its group's camera has, ``envs/camera_feed.py``); every agent's
group must carry that camera. One camera process renders every agent's frames.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from imflysim.camera.service import CameraService
from imflysim.envs.actions import action_space, checked_action
from imflysim.envs.camera_feed import CameraFeed
from imflysim.envs.config import EnvConfig
from imflysim.envs.flight import Flight, View
from imflysim.envs.observations import observation_fields, observation_space
from imflysim.sim.snapshot import FIELD_INDEX

_VEL = [FIELD_INDEX["vel_n_mps"], FIELD_INDEX["vel_e_mps"], FIELD_INDEX["vel_d_mps"]]


class SwarmEnv(ParallelEnv):
    """The agents of a scenario, flown together (see module docstring). ``SwarmEnv(config)`` or keyword
    arguments of :class:`EnvConfig`."""

    metadata: dict[str, Any] = {"name": "imflysim_swarm_v0", "render_modes": []}

    def __init__(self, config: EnvConfig | None = None, **settings):
        if config is not None and settings:
            raise ValueError(f"SwarmEnv: give a config or settings, not both (settings {sorted(settings)})")
        self.config = config if config is not None else EnvConfig(**settings)
        self.flight = Flight(self.config, self.config.agents, "SwarmEnv")
        nodes = self.flight.nodes
        self.possible_agents: list[str] = [nodes[int(i)].node_id for i in self.flight.indices]
        self.agents: list[str] = []
        self.camps: dict[str, str] = {nodes[int(i)].node_id: nodes[int(i)].camp for i in self.flight.indices}
        """Each agent's camp: its team."""
        self.observation_fields = observation_fields(self.config.sensors)
        state_space = observation_space(self.config.sensors)
        self._observation_spaces: dict[str, gymnasium.spaces.Space] = {a: state_space for a in self.possible_agents}
        self.cameras: dict[str, CameraFeed] = {}
        """Each agent's camera feed (``config.camera``), else empty."""
        self._camera_service: CameraService | None = None
        if self.config.camera is not None:
            self._camera_service = CameraService()
            for j, agent in enumerate(self.possible_agents):
                node = nodes[int(self.flight.indices[j])]
                feed = CameraFeed(self.flight.scenario, node, self.config.camera, "SwarmEnv", self._camera_service)
                self.cameras[agent] = feed
                self._observation_spaces[agent] = gymnasium.spaces.Dict({"state": state_space, "camera": feed.space})
        self._action_space = action_space(self.config.action)
        self._rng: np.random.Generator | None = None
        self._slot = {a: j for j, a in enumerate(self.possible_agents)}

    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._action_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None or self._rng is None:
            self._rng, _ = gymnasium.utils.seeding.np_random(seed)
        snapshot = self.flight.reset(self._rng)
        self.agents = list(self.possible_agents)
        view = self.flight.look(snapshot)
        obs = {a: self._observation(view, a) for a in self.possible_agents}
        return obs, {a: self._info(snapshot.time_s, view, a) for a in self.possible_agents}

    def step(self, actions: dict[str, Any]):
        flight = self.flight
        if flight.snapshot is None:
            raise gymnasium.error.ResetNeeded("SwarmEnv.step() before reset()")
        unknown = sorted(set(actions) - set(self._slot))
        if unknown:
            raise ValueError(f"SwarmEnv.step: no agents {unknown} (agents: {self.possible_agents})")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"SwarmEnv.step: no action for the live agents {missing}")
        live = list(self.agents)
        vectors = [checked_action(actions[a], self.config.action, f"SwarmEnv.step: agent {a!r}") for a in live]
        snapshot = flight.step(vectors, [self._slot[a] for a in live])
        view = flight.look(snapshot)
        out_of_time = flight.steps >= self.config.episode_steps
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for a in live:
            j = self._slot[a]
            observations[a] = self._observation(view, a)
            rewards[a] = float(view.rewards[j])
            terminations[a] = bool(view.crashed[j])
            truncations[a] = bool(out_of_time and not view.crashed[j])
            infos[a] = self._info(snapshot.time_s, view, a)
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def _observation(self, view: View, agent: str):
        state = view.observations[self._slot[agent]]
        feed = self.cameras.get(agent)
        if feed is None:
            return state
        sim, snapshot = self.flight.simulation, self.flight.snapshot
        assert sim is not None and snapshot is not None
        return {"state": state, "camera": feed.frame(sim.scenario, snapshot)}

    def _info(self, time_s: float, view: View, agent: str) -> dict[str, Any]:
        j = self._slot[agent]
        return {"time_s": time_s, "distance_m": float(view.distance_m[j]), "camp": self.camps[agent]}

    def state(self) -> np.ndarray:
        """Every agent's true position and velocity (scenario frame), one row of six per agent, float32."""
        snapshot = self.flight.snapshot
        if snapshot is None:
            raise gymnasium.error.ResetNeeded("SwarmEnv.state() before reset()")
        view = self.flight.look(snapshot)
        velocity = snapshot.states[self.flight.indices][:, _VEL]
        return np.concatenate([view.truth_ned_m, velocity], axis=1).astype(np.float32)

    def close(self) -> None:
        self.flight.close()
        if self._camera_service is not None:
            self._camera_service.close()
