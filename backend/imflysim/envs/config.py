"""What an environment flies and how: the action kind, the task (its reward), rates and limits.

:class:`EnvConfig` is plain, frozen data (it pickles to a vector env's worker process). Every
number is checked when it is made: a bad one raises ``ValueError`` naming the field, the value
and what it must be, and nothing is built.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields
from pathlib import Path

from imflysim.schema.camera import CameraKind
from imflysim.schema.scenario import Scenario


class ActionKind(enum.StrEnum):
    """What an action commands: an Offboard setpoint of one kind (docs/learning.md, "Actions")."""

    VELOCITY = "velocity"
    """NED velocity (north, east, down), each in −1..1 × its limit."""
    POSITION = "position"
    """A position offset from the estimated position (north, east, down), −1..1 × ``max_offset_m``."""
    ATTITUDE_THRUST = "attitude_thrust"
    """Roll, pitch (−1..1 × ``max_tilt_rad``), yaw (−1..1 × π) and collective thrust (−1..1 → 0..1)."""


ACTION_WIDTH: dict[ActionKind, int] = {ActionKind.VELOCITY: 3, ActionKind.POSITION: 3, ActionKind.ATTITUDE_THRUST: 4}
"""The length of an action vector of each kind."""


class TaskKind(enum.StrEnum):
    """What the reward asks for (``envs/tasks.py``)."""

    WAYPOINT = "waypoint"
    """Reach and hold a target point drawn at each reset."""
    FORMATION = "formation"
    """Hold the slot beside the group's leader that the scenario's layout gives (a leader flies to a waypoint)."""
    PURSUIT = "pursuit"
    """Close on the nearest node of another camp (in a swarm, that camp's agents evade)."""


DEFAULT_SCENARIO = {
    "name": "env-single-quadrotor",
    "description": "One imfly_quad quadrotor at 20 m (the default learning environment)",
    "seed": 0,
    "origin": {"lat_deg": 32.5680, "lon_deg": 116.7850, "alt_m": 25.0},
    "camps": [{"name": "blue", "color": "#2f6fdf"}],
    "groups": [{"name": "quad", "count": 1, "model": "imfly_quad", "camp": "blue", "altitude_m": 20, "heading_deg": 0}],
}
"""The scenario of an environment given none: one quadrotor hovering at 20 m."""


MAX_START_ALTITUDE_M = 10_000.0
"""The highest start the scenario schema takes (``groups[].altitude_m``)."""


@dataclass(frozen=True)
class EnvConfig:
    """One environment's settings (the defaults: one quadrotor, velocity actions, waypoint task, 50 Hz)."""

    scenario: Scenario | str | Path | None = None
    """A validated scenario, a scenario file, or ``None``: :data:`DEFAULT_SCENARIO`."""
    node_id: str | None = None
    """:class:`NodeEnv`: the node the agent flies (default: the first node with the built-in autopilot)."""
    agents: tuple[str, ...] | None = None
    """:class:`SwarmEnv`: the nodes that are agents (default: every node with the built-in autopilot)."""
    action: ActionKind = ActionKind.VELOCITY
    task: TaskKind = TaskKind.WAYPOINT
    control_hz: float = 50.0
    """One ``step()`` is one control period: the simulation's snapshot period is set to it."""
    physics_hz: float | None = None
    """JSBSim's rate; ``None``: the scenario's, raised to the next multiple of ``control_hz`` (120 → 150)."""
    episode_s: float = 10.0
    """Simulated seconds after the warm-up until the episode is truncated."""
    sensors: bool = False
    """Append the latest IMU (gyro, accelerometer) and barometer samples to the observation."""
    camera: CameraKind | None = None
    """Add each agent's ``eo`` or ``ir`` camera frame (:class:`NodeEnv` and :class:`SwarmEnv`); an agent's observation
    is then a Dict of ``state`` (the vector) and ``camera`` (a uint8 image; ``envs/camera_feed.py``)."""
    start_altitude_m: float | None = None
    """Start the agents' groups airborne at this height above ground, hovering (a multicopter) or trimmed in level
    flight (a fixed wing), whatever their ``altitude_m`` says: a scenario that starts on the ground then costs no
    take-off per episode. ``None``: the scenario's altitudes (a group at 0 m starts on the ground)."""
    estimator: str | None = None
    """Override every group's estimator (``ekf`` or ``truth``); ``None``: the scenario's (default EKF)."""
    max_speed_mps: float = 5.0
    """Velocity actions: the horizontal limit (per axis)."""
    max_vertical_mps: float = 2.0
    """Velocity actions: the vertical limit."""
    max_offset_m: float = 10.0
    """Position actions: the largest offset per axis."""
    max_tilt_rad: float = 0.5
    """Attitude actions: the largest roll and pitch."""
    target_radius_m: float = 20.0
    """Waypoint targets: at most this far from the node's start, horizontally."""
    target_height_m: float = 5.0
    """Waypoint targets: within ± this of the node's start altitude."""
    crash_penalty: float = 100.0
    """Subtracted from the reward of the step an agent crashes in (the episode then terminates for it)."""
    pursuer_camp: str | None = None
    """Pursuit in a swarm: the camp that pursues (default: the first camp); the other camps evade."""
    warmup_limit_s: float = 30.0
    """How long a reset may wait for the estimators to converge and Offboard to engage."""
    workers: int = 1
    """Shards of the simulation (``Simulation(workers=...)``): more than 1 flies them in worker processes, or
    wherever ``host_kind`` puts them (``ray``: Ray actors, docs/cluster.md). For a large swarm."""
    host_kind: str | None = None
    """The shards' host kind with ``workers`` > 1 (default ``worker``: a process per shard)."""

    def __post_init__(self):
        object.__setattr__(self, "action", _enum(ActionKind, self.action, "action"))
        object.__setattr__(self, "task", _enum(TaskKind, self.task, "task"))
        if self.camera is not None:
            object.__setattr__(self, "camera", _enum(CameraKind, self.camera, "camera"))
        if self.agents is not None:
            if isinstance(self.agents, str) or not all(isinstance(a, str) for a in self.agents):
                raise ValueError(f"EnvConfig.agents: a sequence of node ids, not {self.agents!r}")
            object.__setattr__(self, "agents", tuple(self.agents))
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f"EnvConfig.workers: a whole number of shards, 1 or more, not {self.workers!r}")
        if self.estimator not in (None, "ekf", "truth"):
            raise ValueError(f"EnvConfig.estimator: 'ekf', 'truth' or None, not {self.estimator!r}")
        positive = [f.name for f in fields(self) if f.name.endswith(("_hz", "_s", "_mps", "_m", "_rad"))]
        for name in positive:
            value = getattr(self, name)
            if name in ("physics_hz", "start_altitude_m") and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"EnvConfig.{name}: must be a positive finite number, not {value!r}")
        if not 1.0 <= self.control_hz <= 120.0:
            raise ValueError(f"EnvConfig.control_hz: must be within 1..120 Hz (a snapshot rate), not {self.control_hz}")
        if self.physics_hz is not None:
            ratio = self.physics_hz / self.control_hz
            if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise ValueError(
                    f"EnvConfig.physics_hz: must be a whole multiple of control_hz ({self.control_hz}), "
                    f"not {self.physics_hz}"
                )
        if self.start_altitude_m is not None and self.start_altitude_m > MAX_START_ALTITUDE_M:
            raise ValueError(
                f"EnvConfig.start_altitude_m: at most {MAX_START_ALTITUDE_M:g} m (a group's altitude_m), "
                f"not {self.start_altitude_m}"
            )
        if self.max_tilt_rad >= math.pi / 2:
            raise ValueError(f"EnvConfig.max_tilt_rad: must be below π/2, not {self.max_tilt_rad}")
        if not isinstance(self.crash_penalty, int | float) or not math.isfinite(self.crash_penalty):
            raise ValueError(f"EnvConfig.crash_penalty: must be a finite number, not {self.crash_penalty!r}")

    @property
    def episode_steps(self) -> int:
        """Control periods per episode."""
        return max(1, round(self.episode_s * self.control_hz))


def _enum(kind, value, name: str):
    try:
        return kind(value)
    except ValueError:
        raise ValueError(f"EnvConfig.{name}: one of {[k.value for k in kind]}, not {value!r}") from None
