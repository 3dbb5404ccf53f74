"""A flight: the real simulation of a scenario with some of its nodes as agents, one control period a step.

What both environments stand on. :meth:`Flight.reset` rebuilds the :class:`~imflysim.sim.simulation.Simulation`
from the scenario with the seed it is given (every noise generator derives from it, so one seed gives one
trajectory, bit for bit), then *warms up*: each agent is sent a setpoint that holds its start velocity every
period and asked into Offboard, until every agent's estimator has converged and its autopilot flies Offboard.
:meth:`Flight.step` sends each agent's setpoint through the shard boundary (``autopilot.commands.Offboard``,
as a MAVLink setpoint stream would) and advances one snapshot period, which is the control period: the
scenario's ``snapshot_hz`` is set to ``control_hz``. No pacing: as fast as the machine goes. The other nodes
fly what the scenario gives them (missions, onboard algorithms).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imflysim.autopilot.commands import Arm, Offboard, SetMode
from imflysim.autopilot.interface import FLIGHT_MODES, MODE_CODES, FlightMode, OffboardSetpoint
from imflysim.envs.actions import to_setpoint
from imflysim.envs.config import DEFAULT_SCENARIO, ActionKind, EnvConfig
from imflysim.envs.observations import OBSERVATION_LIMIT, SENSOR_COLUMNS, estimated_ned
from imflysim.envs.tasks import assign_roles, draw_targets, references
from imflysim.envs.view_kernel import look_waypoints, project, score_and_observe
from imflysim.errors import SimStateError
from imflysim.frames import LocalFrame
from imflysim.schema.px4 import AutopilotKind
from imflysim.schema.scenario import Physics, Scenario
from imflysim.sim.node import NodeInfo, NodeStatus
from imflysim.sim.scenarios import load_scenario, validate_scenario
from imflysim.sim.simulation import Simulation, build_node_specs
from imflysim.sim.snapshot import FIELD_INDEX, Snapshot

_OFFBOARD = MODE_CODES[FlightMode.OFFBOARD]
_ACTIVE = int(NodeStatus.ACTIVE)
"""The status code as a plain int: numpy compares an array with an ``IntEnum`` member ≈ 4× slower (≈ 5 µs)."""
_VEL = [FIELD_INDEX["vel_n_mps"], FIELD_INDEX["vel_e_mps"], FIELD_INDEX["vel_d_mps"]]
_LAT, _LON, _ALT = FIELD_INDEX["lat_deg"], FIELD_INDEX["lon_deg"], FIELD_INDEX["alt_amsl_m"]
SCENARIO_SEED_LIMIT = 2**31 - 1
"""Scenario seeds are drawn below this (the scenario schema's bound)."""
_ASK_EVERY = 25
_NONE = (np.zeros(0), np.zeros(0), np.zeros(0))
"""No estimate columns (a snapshot without an estimate table)."""
"""Warm-up: periods between two requests for Offboard to a node not in it yet."""


def scenario_for(config: EnvConfig) -> Scenario:
    """The config's scenario with its snapshot rate set to the control rate (and the physics rate to a multiple)."""
    source = config.scenario
    if source is None:
        scenario = validate_scenario(DEFAULT_SCENARIO, "<envs default scenario>")
    elif isinstance(source, Scenario):
        scenario = source
    elif isinstance(source, str | Path):
        scenario = load_scenario(source)
    else:
        raise ValueError(f"EnvConfig.scenario: a Scenario, a scenario file or None, not {type(source).__name__}")
    rate = config.physics_hz
    if rate is None:
        rate = config.control_hz * max(math.ceil(scenario.physics.rate_hz / config.control_hz - 1e-9), 1)
        while rate < 30.0:
            rate += config.control_hz
    try:
        physics = Physics(rate_hz=rate, snapshot_hz=config.control_hz)
    except ValueError as exc:
        raise ValueError(f"EnvConfig: physics {rate} Hz with control {config.control_hz} Hz: {exc}") from None
    groups = scenario.groups
    if config.estimator is not None:
        groups = [g.model_copy(update={"estimator": config.estimator}) for g in groups]
    return scenario.model_copy(update={"physics": physics, "groups": groups})


def airborne(scenario: Scenario, groups: set[str], altitude_m: float) -> Scenario:
    """``scenario`` with ``groups`` starting at ``altitude_m`` above ground, trimmed (hovering, or in level flight);
    ``altitude_m`` is checked by :class:`EnvConfig` (the schema's bound)."""
    changed = [
        g.model_copy(update={"altitude_m": altitude_m, "trim": True}) if g.name in groups else g
        for g in scenario.groups
    ]
    return scenario.model_copy(update={"groups": changed})


def agent_nodes(
    scenario: Scenario, nodes: tuple[NodeInfo, ...], wanted: Sequence[str] | None, where: str
) -> np.ndarray:
    """The node indices of the agents: ``wanted`` (node ids) or every node with the built-in autopilot.

    An unknown id, a repeated one or a node without the built-in autopilot is a ``ValueError`` naming it."""
    builtin = {g.name for g in scenario.groups if g.autopilot is AutopilotKind.BUILTIN}
    by_id = {n.node_id: n for n in nodes}
    if wanted is None:
        chosen = [n.index for n in nodes if n.group in builtin]
    else:
        chosen = []
        for node_id in wanted:
            if node_id not in by_id:
                raise ValueError(f"{where}: no node {node_id!r} in scenario {scenario.name!r} (nodes: {sorted(by_id)})")
            info = by_id[node_id]
            if info.group not in builtin:
                raise ValueError(f"{where}: node {node_id!r} has no built-in autopilot to fly Offboard")
            if info.index in chosen:
                raise ValueError(f"{where}: node {node_id!r} named twice")
            chosen.append(info.index)
    if not chosen:
        raise ValueError(f"{where}: scenario {scenario.name!r} has no node with the built-in autopilot")
    return np.array(chosen, np.intp)


class Flight:
    """The simulation under the agents (see module docstring)."""

    def __init__(self, config: EnvConfig, wanted: Sequence[str] | None, where: str, single: bool = False):
        """``wanted``: the agents' node ids (``None``: every node with the built-in autopilot; ``single``: the
        first of them); ``where`` names the environment in errors."""
        self.config = config
        scenario = scenario_for(config)
        self.dt_s = 1.0 / config.control_hz
        specs = build_node_specs(scenario)
        self.nodes: tuple[NodeInfo, ...] = tuple(s.info for s in specs)
        indices = agent_nodes(scenario, self.nodes, wanted, where)
        self.indices = indices[:1] if single else indices
        if config.start_altitude_m is not None:
            scenario = airborne(scenario, {self.nodes[int(i)].group for i in self.indices}, config.start_altitude_m)
            specs = build_node_specs(scenario)
        self.scenario = scenario
        """The agents' node indices, in the agents' order."""
        o = scenario.origin
        self.frame = LocalFrame(o.lat_deg, o.lon_deg, o.alt_m)
        """The scenario frame: every position the environments compare is in it."""
        lat = np.array([s.initial.lat_deg for s in specs])
        lon = np.array([s.initial.lon_deg for s in specs])
        alt = np.array([s.environment.terrain_elevation_m + s.initial.alt_agl_m for s in specs])
        n, e, d = self.frame.ned(lat, lon, alt)
        self.start_ned_m = np.stack([np.asarray(n), np.asarray(e), np.asarray(d)], axis=1).reshape(-1, 3)
        """Every node's start (the scenario's layout), scenario frame."""
        self._every_node = np.arange(len(self.nodes))
        self._ecef0, self._rot = np.array(self.frame.ecef_origin_m), np.array(self.frame.ecef_to_ned_rows)
        """The scenario frame's origin in ECEF and its ECEF → NED rotation (``envs/view_kernel.py`` takes them)."""
        self._no_sensors = np.zeros((len(self.indices), 0))
        self.roles = assign_roles(config, self.nodes, self.indices, self.start_ned_m, where)
        """The agents' roles in the task (``envs/tasks.py``)."""
        self.targets_ned_m = np.zeros((len(self.indices), 3))
        """The waypoints drawn at the last reset (scenario frame)."""
        self._still = np.zeros((len(self.indices), 3))
        """A waypoint's velocity (zero), as the look's kernel reads it when no reference is another node."""
        self._crash_penalty = float(config.crash_penalty)
        self.simulation: Simulation | None = None
        self.snapshot: Snapshot | None = None
        self.node_frames: tuple[LocalFrame, ...] = ()
        """The agents' local frames (their autopilots' local origins), set by the warm-up."""
        self.steps = 0
        """Control periods since the warm-up ended."""
        self.warmup_steps = 0

    def reset(self, rng: np.random.Generator) -> Snapshot:
        """Draw the scenario seed and the waypoints from ``rng``, rebuild the simulation and warm up."""
        self.close()
        seed = int(rng.integers(0, SCENARIO_SEED_LIMIT))
        self.targets_ned_m = draw_targets(self.config, self.start_ned_m[self.indices], rng)
        config = self.config
        self.simulation = Simulation(
            self.scenario.model_copy(update={"seed": seed}), workers=config.workers, host_kind=config.host_kind
        )
        self.snapshot = self._warm_up(self.simulation)
        table = self.snapshot.autopilot
        assert table is not None
        frames = []
        for i in self.indices:
            origin = table.local_origin_of(int(i))
            frames.append(self.frame if origin is None else origin.frame)
        self.node_frames = tuple(frames)
        self.steps = 0
        return self.snapshot

    def _warm_up(self, sim: Simulation) -> Snapshot:
        snapshot = sim.latest
        hold = []
        for i in self.indices:
            n, e, d = (float(v) for v in snapshot.states[i, _VEL])
            hold.append(OffboardSetpoint(velocity_ned_mps=(n, e, d)))
        replies: dict[int, object] = {}
        limit = max(2, math.ceil(self.config.warmup_limit_s * self.config.control_hz))
        for k in range(limit):
            for i, setpoint in zip(self.indices, hold):
                sim.submit(int(i), Offboard(setpoint))
            snapshot = sim.step()
            crashed = snapshot.status[self.indices] != _ACTIVE
            if crashed.any():
                bad = self.indices[crashed][0]
                raise SimStateError(
                    f"warm-up: node {self.nodes[bad].node_id!r} is {NodeStatus(int(snapshot.status[bad])).name.lower()}"
                    f" at t={snapshot.time_s:.2f} s ({snapshot.crash_reasons.get(int(bad), '')})"
                )
            table = snapshot.autopilot
            assert table is not None
            offboard = table.mode[self.indices] == _OFFBOARD
            ready = offboard & table.estimate_valid[self.indices]
            if ready.all():
                self.warmup_steps = k + 1
                return snapshot
            if k >= 1 and (k - 1) % _ASK_EVERY == 0:
                for i in self.indices[~offboard]:
                    node = int(i)
                    if not table.armed[node]:
                        sim.submit(node, Arm())
                    sim.submit(node, SetMode(FlightMode.OFFBOARD), lambda r, node=node: replies.__setitem__(node, r))
        table = snapshot.autopilot
        assert table is not None
        late = [
            f"{self.nodes[i].node_id} (mode {FLIGHT_MODES[int(table.mode[i])].value}, estimate "
            f"{'converged' if table.estimate_valid[i] else 'not converged'}, last answer {replies.get(int(i))})"
            for i in self.indices
            if not (table.mode[i] == _OFFBOARD and table.estimate_valid[i])
        ]
        raise SimStateError(
            f"warm-up: after {self.config.warmup_limit_s} s these agents do not fly Offboard on a converged estimate: "
            + "; ".join(late)
        )

    def step(self, actions: Sequence[np.ndarray], agents: Sequence[int] | None = None) -> Snapshot:
        """Send agents ``agents`` (positions in the agents' order; default: all) the setpoints of their checked
        ``actions`` (``envs/actions.py``) and advance one control period."""
        sim = self.simulation
        if sim is None or self.snapshot is None:
            raise SimStateError("step() before reset(): the environment has no simulation yet")
        chosen = range(len(self.indices)) if agents is None else agents
        est_local = None
        if self.config.action is ActionKind.POSITION:
            est_local = {
                j: estimated_ned(self.snapshot, self.indices[j : j + 1], self.node_frames[j])[0] for j in chosen
            }
        submit = sim.submit
        for j, action in zip(chosen, actions):
            setpoint = to_setpoint(action, self.config, None if est_local is None else est_local[j])
            submit(int(self.indices[j]), Offboard(setpoint))
        self.snapshot = sim.step()
        self.steps += 1
        return self.snapshot

    def look(self, snapshot: Snapshot) -> View:
        """What the agents see and earn at ``snapshot`` (one projection of the truth and the estimates, then the
        distances, rewards and observations: ``envs/view_kernel.py``)."""
        indices = self.indices
        e = snapshot.estimates
        lat, lon, alt = (e.lat_deg, e.lon_deg, e.alt_amsl_m) if e is not None else _NONE
        sensor_rows = snapshot.sensor_rows[np.ix_(indices, SENSOR_COLUMNS)] if self.config.sensors else self._no_sensors
        vel, euler = (e.vel_ned_mps, e.euler_rad) if e is not None else (self._still, self._still)
        if not self.roles.needs_others:  # every agent flies to its waypoint: the whole look in one call
            distance, reward, obs, crashed, agents = look_waypoints(
                snapshot.states, indices, _LAT, _LON, _ALT, lat, lon, alt, self._ecef0, self._rot, self.targets_ned_m,
                self._still, self.roles.signs, snapshot.status, _ACTIVE, self._crash_penalty, self.dt_s, vel, euler,
                sensor_rows, OBSERVATION_LIMIT,
            )  # fmt: skip
            return View(obs, reward, distance, crashed, agents)
        truth_rows = self._every_node
        ned = project(snapshot.states, truth_rows, _LAT, _LON, _ALT, lat, lon, alt, indices, self._ecef0, self._rot)
        m = len(truth_rows)
        truth = ned[:m]
        est = ned[m:] if e is not None else np.full((len(indices), 3), np.nan)
        agents = truth[indices]
        ref, ref_vel = references(snapshot, self.roles, agents, self.targets_ned_m, truth)
        crashed = snapshot.status[indices] != _ACTIVE
        if e is None:
            vel = euler = est
        distance, reward, obs = score_and_observe(
            agents, ref, ref_vel, self.roles.signs, crashed, self._crash_penalty, self.dt_s, e is not None,
            est, vel, euler, indices, sensor_rows, OBSERVATION_LIMIT,
        )  # fmt: skip
        return View(obs, reward, distance, crashed, agents)

    def close(self) -> None:
        if self.simulation is not None:
            self.simulation.close()
            self.simulation = None
            self.snapshot = None


@dataclass(frozen=True)
class View:
    """The agents at one snapshot, one row each (agents' order)."""

    observations: np.ndarray
    """(k, len(observation_fields)) float32."""
    rewards: np.ndarray
    """(k,) this control period's rewards, the crash penalty taken off (``envs/tasks.py``)."""
    distance_m: np.ndarray
    """(k,) from each agent's true position to its reference."""
    crashed: np.ndarray
    """(k,) the agent is no longer active (crashed, lost, out)."""
    truth_ned_m: np.ndarray
    """(k, 3) the agents' true positions, scenario frame."""
