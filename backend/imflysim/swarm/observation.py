"""What an onboard algorithm is given at each of its steps: an :class:`Observation`.

All of it frozen, plain data built by the node's shard in simulated time: the node's own
estimate (:class:`OwnState`, in the swarm's common frame — north-east-down about the
scenario origin, docs/conventions.md — and as latitude, longitude and altitude), its
latest sensor samples (``sensors.suite.SensorFrame`` of its group, with the node's row),
the data-link messages delivered to it since its previous step (``datalink.messages.
Delivery``, each with its send and arrival times; in the simulation a ``ReceivedMessages``,
a read-only sequence of them backed by columns, with :meth:`Observation.messages_from` and
``messages.columns`` as its cheap forms), what its camera detects
(:class:`Detection`), and commands from the ground to the onboard computer
(:class:`SetFormation`, :class:`Resume`). Nothing in it is a live object of the
simulation: an algorithm can keep any of it.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass

from imflysim.autopilot.interface import FlightMode
from imflysim.datalink.messages import Delivery, ReceivedMessages
from imflysim.sensors.suite import SensorFrame


@dataclass(frozen=True)
class OwnState:
    """The node's own estimate (its autopilot's estimator; truth until the estimator is wired)."""

    time_s: float
    position_ned_m: tuple[float, float, float]
    """About the scenario origin (the frame beacons use)."""
    velocity_ned_mps: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    """Body (FRD) → NED."""
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_amsl_m: float = math.nan
    airspeed_mps: float = math.nan
    """Calibrated airspeed (NaN without an airspeed sensor)."""
    mode: FlightMode | None = None
    """The autopilot's mode (``None``: no autopilot)."""
    armed: bool = False
    in_air: bool = True

    @property
    def yaw_rad(self) -> float:
        w, x, y, z = self.quat_wxyz
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    @property
    def groundspeed_mps(self) -> float:
        return math.hypot(self.velocity_ned_mps[0], self.velocity_ned_mps[1])

    @property
    def course_rad(self) -> float:
        """Direction of travel over ground (the yaw when hardly moving)."""
        vn, ve, _ = self.velocity_ned_mps
        return math.atan2(ve, vn) if math.hypot(vn, ve) > 0.5 else self.yaw_rad


@dataclass(frozen=True)
class Detection:
    """Another vehicle inside the node's camera field of view and range (``detections.py``), with noise."""

    target_id: str
    """The detected vehicle (a ground-truth label, as the camera's labels are)."""
    target_camp: str
    bearing_rad: float
    """From north, clockwise."""
    elevation_rad: float
    """Above the local horizontal."""
    range_m: float

    def offset_ned_m(self) -> tuple[float, float, float]:
        """Where the measurement puts the target, relative to the node."""
        h = self.range_m * math.cos(self.elevation_rad)
        return (
            h * math.cos(self.bearing_rad),
            h * math.sin(self.bearing_rad),
            -self.range_m * math.sin(self.elevation_rad),
        )


@dataclass(frozen=True)
class SetFormation:
    """Ground command: fly in this formation from now on (``POST /api/swarm/formation`` in phase B).

    ``None`` fields keep the current value. A shape change reassigns slots (``assignment.py``)."""

    shape: str | None = None
    spacing_m: float | None = None
    vertical_separation_m: float | None = None
    slots_frd_m: tuple[tuple[float, float, float], ...] | None = None
    """For shape ``user``."""


@dataclass(frozen=True)
class Resume:
    """Ground command: rejoin (leave a hold the algorithm went to on its own, e.g. after losing its leader)."""


OnboardCommand = SetFormation | Resume
ONBOARD_COMMANDS = (SetFormation, Resume)


@dataclass(frozen=True)
class Observation:
    time_s: float
    """Simulated time of this step."""
    node_id: str
    own: OwnState
    messages: Sequence[Delivery] = ()
    """Delivered since the previous step, in arrival order: a tuple, or (from the simulation's shards) a
    :class:`~imflysim.datalink.messages.ReceivedMessages`, which reads the same (``len``, indexing,
    iteration, ``==`` with a tuple) and makes each ``Delivery`` only when it is read."""
    detections: tuple[Detection, ...] = ()
    sensors: SensorFrame | None = None
    """The node's group's latest samples; the node's row is :attr:`sensor_row`."""
    sensor_row: int = 0
    commands: tuple[OnboardCommand, ...] = ()
    """Ground commands to the onboard computer since the previous step."""

    def messages_from(self, senders: Collection[str]) -> tuple[Delivery, ...]:
        """The :attr:`messages` from ``senders`` (node ids), in arrival order — ``tuple(d for d in
        obs.messages if d.sender in senders)``, without making the others' objects when the messages
        are columnar (a follower that listens to its leader among a hundred members)."""
        if isinstance(self.messages, ReceivedMessages):
            return self.messages.from_senders(senders)
        return tuple(d for d in self.messages if d.sender in senders)

    def sensor_readings(self) -> dict:
        """This node's latest sample of each fitted sensor as plain data (``{}`` without sensors)."""
        return {} if self.sensors is None else self.sensors.row(self.sensor_row)
