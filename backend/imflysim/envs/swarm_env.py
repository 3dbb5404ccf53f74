"""A PettingZoo ``ParallelEnv`` for a swarm: :class:`SwarmEnv`, one agent per node, camps as teams.

Agents are named by node id; each has the observation and action spaces of :class:`NodeEnv`
(one shared object per kind), and ``infos[agent]["camp"]`` says its team. Every ``step(actions)``
sends each live agent's setpoint and advances the whole simulation one control period, in lockstep.
A crashed agent is terminated (and leaves ``agents``); all are truncated after ``episode_s``.
Pursuit makes teams of the camps: ``pursuer_camp`` pursues, the others evade (``envs/tasks.py``).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from imflysim.envs.actions import action_space, checked_action, to_setpoint
from imflysim.envs.config import ActionKind, EnvConfig
from imflysim.envs.flight import Flight
from imflysim.envs.observations import estimated_ned, observation_fields, observation_space, observe
from imflysim.envs.tasks import assign_roles, draw_targets, references, rewards
from imflysim.sim.node import NodeStatus
from imflysim.sim.snapshot import FIELD_INDEX

_SEED_LIMIT = 2**31 - 1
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
        self.roles = assign_roles(self.config, nodes, self.flight.indices, self.flight.start_ned_m, "SwarmEnv")
        self.observation_fields = observation_fields(self.config.sensors)
        self._observation_space = observation_space(self.config.sensors)
        self._action_space = action_space(self.config.action)
        self._rng: np.random.Generator | None = None
        self.targets_ned_m = np.zeros((len(self.possible_agents), 3))
        self._live = np.zeros(len(self.possible_agents), bool)
        self._slot = {a: j for j, a in enumerate(self.possible_agents)}
        self._agent_ned_m = np.zeros((len(self.possible_agents), 3))
        self._ref_ned_m = np.zeros((len(self.possible_agents), 3))

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._observation_space

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._action_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None or self._rng is None:
            self._rng, _ = gymnasium.utils.seeding.np_random(seed)
        rng = self._rng
        scenario_seed = int(rng.integers(0, _SEED_LIMIT))
        self.targets_ned_m = draw_targets(self.config, self.flight.start_ned_m[self.flight.indices], rng)
        snapshot = self.flight.reset(scenario_seed)
        self._live[:] = True
        self.agents = list(self.possible_agents)
        obs, distance = self._observe(snapshot)
        return (
            {a: obs[j] for j, a in enumerate(self.possible_agents)},
            {a: self._info(snapshot, a, float(distance[j])) for j, a in enumerate(self.possible_agents)},
        )

    def step(self, actions: dict[str, Any]):
        flight = self.flight
        snapshot = flight.snapshot
        if snapshot is None:
            raise gymnasium.error.ResetNeeded("SwarmEnv.step() before reset()")
        unknown = sorted(set(actions) - set(self._slot))
        if unknown:
            raise ValueError(f"SwarmEnv.step: no agents {unknown} (agents: {self.possible_agents})")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"SwarmEnv.step: no action for the live agents {missing}")
        est_local = None
        if self.config.action is ActionKind.POSITION:
            est_local = [
                estimated_ned(snapshot, flight.indices[j : j + 1], f)[0] for j, f in enumerate(flight.node_frames)
            ]
        setpoints = []
        live = list(self.agents)
        for a in live:
            j = self._slot[a]
            vector = checked_action(actions[a], self.config.action, f"SwarmEnv.step: agent {a!r}")
            setpoints.append(to_setpoint(vector, self.config, None if est_local is None else est_local[j]))
        snapshot = flight.step(setpoints, [int(flight.indices[self._slot[a]]) for a in live])
        obs, distance = self._observe(snapshot)
        reward = rewards(self.roles, self._agent_ned_m, self._ref_ned_m, flight.dt_s)
        crashed = snapshot.status[flight.indices] != NodeStatus.ACTIVE
        out_of_time = flight.steps >= self.config.episode_steps
        observations, rewards_, terminations, truncations, infos = {}, {}, {}, {}, {}
        for a in live:
            j = self._slot[a]
            observations[a] = obs[j]
            rewards_[a] = float(reward[j]) - (self.config.crash_penalty if crashed[j] else 0.0)
            terminations[a] = bool(crashed[j])
            truncations[a] = bool(out_of_time and not crashed[j])
            infos[a] = self._info(snapshot, a, float(distance[j]))
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return observations, rewards_, terminations, truncations, infos

    def _observe(self, snapshot) -> tuple[np.ndarray, np.ndarray]:
        flight = self.flight
        self._agent_ned_m = flight.truth_ned(snapshot)
        ref, ref_vel = references(snapshot, self.roles, self._agent_ned_m, self.targets_ned_m)
        self._ref_ned_m = ref
        est = estimated_ned(snapshot, flight.indices, flight.frame)
        obs = observe(snapshot, flight.indices, est, ref, ref_vel, self.config.sensors)
        return obs, np.linalg.norm(ref - self._agent_ned_m, axis=1)

    def _info(self, snapshot, agent: str, distance_m: float) -> dict[str, Any]:
        return {"time_s": snapshot.time_s, "distance_m": distance_m, "camp": self.camps[agent]}

    def state(self) -> np.ndarray:
        """Every agent's true position and velocity (scenario frame), one row of six per agent, float32."""
        snapshot = self.flight.snapshot
        if snapshot is None:
            raise gymnasium.error.ResetNeeded("SwarmEnv.state() before reset()")
        rows = np.concatenate([self.flight.truth_ned(snapshot), snapshot.states[self.flight.indices][:, _VEL]], axis=1)
        return rows.astype(np.float32)

    def close(self) -> None:
        self.flight.close()
