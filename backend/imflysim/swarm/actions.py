"""What an onboard algorithm returns from a step: :class:`Actions`.

At most one setpoint (the latest wins, as an offboard stream does), any mode or mission
commands, and data-link messages to send. Frozen, plain data: the shard turns them into
autopilot commands (phase B: an offboard setpoint, ``SetMode``, ``MissionStart``…) and
the messages into ``datalink.messages.OutgoingMessage`` with the node as sender and the
step's time. Positions are in the swarm's common frame (north-east-down about the
scenario origin); the shard carries them into the node's local frame, as MAVLink's
offboard path does (docs/conventions.md).

=============================  ============================================================
setpoint                       flies
=============================  ============================================================
:class:`PositionSetpoint`      a position (with optional velocity feed-forward and yaw) —
                               a multirotor holds it, a fixed wing orbits it
:class:`VelocitySetpoint`      a velocity over ground (with optional yaw or yaw rate)
:class:`AttitudeSetpoint`      an attitude and a collective thrust (0…1)
:class:`GuidanceSetpoint`      a fixed wing's airspeed, course over ground and altitude
=============================  ============================================================
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from imflysim.autopilot.interface import FlightMode
from imflysim.datalink.messages import MessageKind


def _finite(name: str, values) -> None:
    if any(not math.isfinite(v) for v in values):
        raise ValueError(f"{name} must be finite, not {tuple(values)}")


@dataclass(frozen=True)
class PositionSetpoint:
    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float] | None = None
    """Feed-forward (PX4 takes a position and a velocity together)."""
    yaw_rad: float | None = None

    def __post_init__(self):
        _finite("position_ned_m", self.position_ned_m)
        if self.velocity_ned_mps is not None:
            _finite("velocity_ned_mps", self.velocity_ned_mps)
        if self.yaw_rad is not None:
            _finite("yaw_rad", (self.yaw_rad,))


@dataclass(frozen=True)
class VelocitySetpoint:
    velocity_ned_mps: tuple[float, float, float]
    yaw_rad: float | None = None
    yaw_rate_radps: float | None = None

    def __post_init__(self):
        _finite("velocity_ned_mps", self.velocity_ned_mps)
        for name in ("yaw_rad", "yaw_rate_radps"):
            v = getattr(self, name)
            if v is not None:
                _finite(name, (v,))


@dataclass(frozen=True)
class AttitudeSetpoint:
    quat_wxyz: tuple[float, float, float, float]
    thrust: float
    """Collective thrust, 0…1."""

    def __post_init__(self):
        _finite("quat_wxyz", self.quat_wxyz)
        norm = math.sqrt(sum(q * q for q in self.quat_wxyz))
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"quat_wxyz must be a unit quaternion (norm {norm:.4f})")
        if not 0.0 <= self.thrust <= 1.0:
            raise ValueError(f"thrust {self.thrust} outside 0…1")


@dataclass(frozen=True)
class GuidanceSetpoint:
    """A fixed wing's outer-loop targets (its autopilot's TECS and lateral guidance fly them)."""

    airspeed_mps: float
    course_rad: float
    """Over ground, from north."""
    down_m: float
    """Altitude target as the common frame's down coordinate (``−down`` is the height above the origin)."""

    def __post_init__(self):
        _finite("guidance", (self.airspeed_mps, self.course_rad, self.down_m))
        if self.airspeed_mps <= 0:
            raise ValueError(f"airspeed_mps must be positive, not {self.airspeed_mps}")


Setpoint = PositionSetpoint | VelocitySetpoint | AttitudeSetpoint | GuidanceSetpoint
SETPOINTS = (PositionSetpoint, VelocitySetpoint, AttitudeSetpoint, GuidanceSetpoint)


@dataclass(frozen=True)
class SetMode:
    """Switch the autopilot's mode (offboard needs the setpoint stream first, as on PX4)."""

    mode: FlightMode


@dataclass(frozen=True)
class MissionStart:
    """Start (or resume) the mission at item ``first`` (as ``autopilot.commands.MissionStart``)."""

    first: int = 0


Command = SetMode | MissionStart
COMMANDS = (SetMode, MissionStart)


@dataclass(frozen=True)
class Send:
    """A data-link message to send (``kind`` and ``destination`` as ``datalink.messages.OutgoingMessage``)."""

    payload: bytes
    kind: MessageKind = MessageKind.BROADCAST
    destination: str | None = None

    def __post_init__(self):
        if not isinstance(self.payload, bytes):
            raise ValueError(f"payload must be bytes, not {type(self.payload).__name__}")
        if (self.kind is MessageKind.BROADCAST) != (self.destination is None):
            need = "takes no" if self.kind is MessageKind.BROADCAST else "needs a"
            raise ValueError(f"a {self.kind.name.lower()} message {need} destination")


class NoticeLevel(enum.IntEnum):
    """As MAVLink's MAV_SEVERITY (what a STATUSTEXT would carry)."""

    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6


@dataclass(frozen=True)
class Notice:
    """Something the algorithm reports (phase B: to the referee, REST and the logs)."""

    text: str
    level: NoticeLevel = NoticeLevel.INFO


@dataclass(frozen=True)
class Actions:
    setpoint: Setpoint | None = None
    commands: tuple[Command, ...] = ()
    messages: tuple[Send, ...] = ()
    notices: tuple[Notice, ...] = ()


NO_ACTIONS = Actions()
