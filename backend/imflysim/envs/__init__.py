"""Gymnasium and PettingZoo environments over the simulation (``pip install imflysim[learn]``).

:class:`NodeEnv` is a Gymnasium ``Env`` for one node; :class:`SwarmEnv` a PettingZoo ``ParallelEnv``
with one agent per node (camps as teams). Both fly the real simulation — JSBSim per vehicle, our
autopilot in Offboard, headless, no pacing — one control period per ``step()``; ``reset(seed)``
rebuilds the scenario from the seed, so one seed gives one trajectory (docs/learning.md).

``gymnasium.make("IMFlySim/Node-v0", ...)`` builds a :class:`NodeEnv` (registered on import).
"""

from __future__ import annotations

try:
    import gymnasium
    import pettingzoo  # noqa: F401  (SwarmEnv's base)
except ImportError as exc:  # the optional extra is missing: say which and how to get it
    raise ImportError(
        f"imflysim.envs needs gymnasium and pettingzoo ({exc.name} is missing): pip install 'imflysim[learn]'"
    ) from exc

from imflysim.envs.config import ActionKind, EnvConfig, TaskKind
from imflysim.envs.node_env import NodeEnv
from imflysim.envs.swarm_env import SwarmEnv

__all__ = ["ActionKind", "EnvConfig", "NodeEnv", "SwarmEnv", "TaskKind", "NODE_ENV_ID"]

NODE_ENV_ID = "IMFlySim/Node-v0"
"""The Gymnasium id of :class:`NodeEnv` (``gymnasium.make(NODE_ENV_ID, config=...)``)."""

if NODE_ENV_ID not in gymnasium.registry:
    gymnasium.register(id=NODE_ENV_ID, entry_point="imflysim.envs.node_env:NodeEnv")
