"""Tasks: each agent's reference (where it should be, how that point moves) and its reward.

Rewards are computed on ground truth (the snapshot's state), observations on the estimate
(``envs/observations.py``): the usual privileged-reward arrangement. Every reward is a distance
integrated over the control period, ``−distance_m · dt_s`` (an episode's return is −∫d dt, in m·s),
with ``crash_penalty`` taken off in the step an agent crashes. The roles:

* ``WAYPOINT`` — a target point drawn at each reset from the environment's generator, within
  ``target_radius_m`` (horizontally) and ``target_height_m`` (vertically) of the node's start.
* ``FOLLOWER`` (task formation) — the slot beside the group's leader (the group's first node)
  that the scenario's layout put it in at the start, moving with the leader.
* ``PURSUER`` (task pursuit) — the nearest active node of another camp.
* ``EVADER`` (task pursuit, a swarm's other camps) — the nearest active pursuer, rewarded
  ``+distance_m · dt_s``: the game is zero-sum per pair.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from imflysim.envs.config import EnvConfig, TaskKind
from imflysim.sim.node import NodeInfo, NodeStatus
from imflysim.sim.snapshot import FIELD_INDEX, Snapshot

_VEL = [FIELD_INDEX["vel_n_mps"], FIELD_INDEX["vel_e_mps"], FIELD_INDEX["vel_d_mps"]]
_ACTIVE = int(NodeStatus.ACTIVE)
"""As a plain int (numpy compares an array with an ``IntEnum`` member several times slower)."""


class Role(enum.IntEnum):
    WAYPOINT = 0
    FOLLOWER = 1
    PURSUER = 2
    EVADER = 3


@dataclass(frozen=True)
class AgentRoles:
    """The agents' roles, fixed for the environment's life (the targets are drawn per reset)."""

    roles: np.ndarray
    """(k,) :class:`Role` values."""
    leaders: np.ndarray
    """(k,) the node index a follower keeps its slot to (−1: none)."""
    slot_offsets_ned_m: np.ndarray
    """(k, 3) a follower's slot relative to its leader."""
    opponents: tuple[np.ndarray, ...]
    """Per agent, the node indices it pursues or evades (empty: none)."""

    signs: np.ndarray
    """(k,) +1 for an evader, −1 for the others: the sign of the distance in the reward."""
    needs_others: bool
    """Whether a reference is another node (a leader, an opponent): then every node's position is needed."""


def assign_roles(
    config: EnvConfig, nodes: tuple[NodeInfo, ...], indices: np.ndarray, start_ned_m: np.ndarray, where: str
) -> AgentRoles:
    """The roles of agents ``indices`` under ``config.task`` (``start_ned_m``: every node's start, scenario frame).

    A formation agent that leads its group flies to a waypoint; a pursuit with no node to pursue is a
    ``ValueError`` saying which node and why, as is a swarm's unknown ``pursuer_camp``."""
    k = len(indices)
    roles = np.full(k, Role.WAYPOINT, np.int8)
    leaders = np.full(k, -1, np.intp)
    offsets = np.zeros((k, 3))
    opponents: list[np.ndarray] = [np.zeros(0, np.intp)] * k
    camps = [n.camp for n in nodes]
    if config.task is TaskKind.FORMATION:
        first_of_group: dict[str, int] = {}
        for n in nodes:
            first_of_group.setdefault(n.group, n.index)
        for j, i in enumerate(indices):
            leader = first_of_group[nodes[i].group]
            if leader != i:
                roles[j], leaders[j] = Role.FOLLOWER, leader
                offsets[j] = start_ned_m[i] - start_ned_m[leader]
    elif config.task is TaskKind.PURSUIT:
        pursuer_camp = config.pursuer_camp
        if pursuer_camp is not None and pursuer_camp not in camps:
            raise ValueError(
                f"{where}: pursuer_camp {pursuer_camp!r} is not a camp of the scenario ({sorted(set(camps))})"
            )
        single = k == 1 and pursuer_camp is None
        pursuers = pursuer_camp or camps[indices[0]]
        for j, i in enumerate(indices):
            if single or camps[i] == pursuers:
                roles[j] = Role.PURSUER
                opponents[j] = np.array([n.index for n in nodes if n.camp != camps[i]], np.intp)
            else:
                roles[j] = Role.EVADER
                opponents[j] = np.array([n.index for n in nodes if n.camp == pursuers], np.intp)
            if not opponents[j].size:
                raise ValueError(
                    f"{where}: task pursuit: node {nodes[i].node_id!r} has no node of another camp to face"
                )
    signs = np.where(roles == Role.EVADER, 1.0, -1.0)
    return AgentRoles(roles, leaders, offsets, tuple(opponents), signs, bool((roles != Role.WAYPOINT).any()))


def draw_targets(config: EnvConfig, start_ned_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(k, 3) waypoint targets about the agents' starts ``start_ned_m`` (uniform over the disc and the height band)."""
    k = len(start_ned_m)
    radius = config.target_radius_m * np.sqrt(rng.random(k))
    bearing = rng.uniform(0.0, 2.0 * np.pi, k)
    up = rng.uniform(-config.target_height_m, config.target_height_m, k)
    offset = np.stack([radius * np.cos(bearing), radius * np.sin(bearing), -up], axis=1)
    return start_ned_m + offset


def references(
    snapshot: Snapshot, roles: AgentRoles, agent_ned_m: np.ndarray, targets_ned_m: np.ndarray, truth: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Each agent's reference point and its velocity (ground truth, scenario frame): ``(k, 3)`` each.

    ``agent_ned_m``: where the agents are (the nearest opponent is chosen from there); ``truth``: every node's
    true position, needed unless every agent flies to a waypoint (:attr:`AgentRoles.needs_others`)."""
    ref = targets_ned_m.copy()
    vel = np.zeros_like(ref)
    if not roles.needs_others:
        return ref, vel
    assert truth is not None
    for j, role in enumerate(roles.roles):
        if role == Role.FOLLOWER:
            leader = roles.leaders[j]
            ref[j] = truth[leader] + roles.slot_offsets_ned_m[j]
            vel[j] = snapshot.states[leader, _VEL]
        elif role >= Role.PURSUER:
            candidates = roles.opponents[j]
            active = candidates[snapshot.status[candidates] == _ACTIVE]
            if active.size == 0:
                active = candidates
            nearest = active[int(np.argmin(np.linalg.norm(truth[active] - agent_ned_m[j], axis=1)))]
            ref[j] = truth[nearest]
            vel[j] = snapshot.states[nearest, _VEL]
    return ref, vel


def rewards(roles: AgentRoles, distance_m: np.ndarray, dt_s: float) -> np.ndarray:
    """(k,) ``−distance · dt`` (evaders ``+``), ``distance_m`` from the agents' true positions to their references."""
    return roles.signs * distance_m * dt_s
