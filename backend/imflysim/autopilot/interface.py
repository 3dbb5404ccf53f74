"""The autopilot as everything outside its shard sees it: the data of its commands, status and events.

Nothing outside a shard holds an autopilot (ARCHITECTURE.md, "The shard boundary"):
callers send it commands (``commands.py``), answered with a :class:`CommandResult`
whose ``result`` names the MAV_RESULT the endpoint will send; its status reaches them
as an :class:`AutopilotStatus` built from the snapshot's status table (``status.py``)
and its :class:`Event` s travel with the snapshot. Everything here is plain, frozen,
picklable data.

Mission items are MAVLink-shaped (``MISSION_ITEM_INT`` semantics) because PX4 stores
them that way; positions are in degrees and metres. Local positions (offboard setpoints,
what LOCAL_POSITION_NED reports) are NED in the node's local frame,
:attr:`AutopilotStatus.local_origin` (docs/conventions.md).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from imflysim.frames import LocalFrame


class FlightMode(str, enum.Enum):
    """PX4 flight modes (the MAVLink layer maps them to PX4 custom main/sub modes)."""

    MANUAL = "manual"
    STABILIZED = "stabilized"
    ALTCTL = "altctl"
    POSCTL = "posctl"
    HOLD = "hold"  # AUTO.LOITER
    TAKEOFF = "takeoff"  # AUTO.TAKEOFF
    MISSION = "mission"  # AUTO.MISSION
    RTL = "rtl"  # AUTO.RTL
    LAND = "land"  # AUTO.LAND
    OFFBOARD = "offboard"
    DESCEND = "descend"  # PX4's failsafe without a position estimate (NAVIGATION_STATE_DESCEND); MAVLink: AUTO.LAND


FLIGHT_MODES = tuple(FlightMode)
MODE_CODES = {m: i for i, m in enumerate(FLIGHT_MODES)}
"""Each mode's code in the status table (``AutopilotTable.mode``; −1 there: no autopilot)."""


class Result(str, enum.Enum):
    """Outcome of a command (maps 1:1 to MAV_RESULT)."""

    ACCEPTED = "accepted"
    TEMPORARILY_REJECTED = "temporarily_rejected"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    FAILED = "failed"


@dataclass(frozen=True)
class CommandResult:
    result: Result
    reason: str = ""
    """Why it was refused."""
    warning: str = ""
    """Accepted, but with this said (e.g. a stored mission that PX4's feasibility checks will not fly)."""

    @property
    def ok(self) -> bool:
        return self.result is Result.ACCEPTED


class MissionState(str, enum.Enum):
    """Where the stored mission stands (MAVLink MISSION_STATE; the machine is ``mission_state.py``)."""

    NO_MISSION = "no_mission"
    NOT_STARTED = "not_started"  # uploaded (or restarted), no item reached yet
    ACTIVE = "active"  # started, executing in mission mode
    PAUSED = "paused"  # started, suspended in another mode
    COMPLETE = "complete"  # every item done


class LandedState(str, enum.Enum):
    ON_GROUND = "on_ground"
    IN_AIR = "in_air"
    TAKEOFF = "takeoff"
    LANDING = "landing"


@dataclass(frozen=True)
class Battery:
    voltage_v: float
    current_a: float
    remaining_pct: float
    consumed_mah: float


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass(frozen=True)
class LocalOrigin:
    """The origin of a node's local NED frame (PX4's EKF origin; GPS_GLOBAL_ORIGIN)."""

    frame: LocalFrame
    time_s: float
    """Simulated time it was set."""


@dataclass(frozen=True)
class AutopilotStatus:
    vehicle_type: str  # "fixed_wing" | "multicopter"
    mode: FlightMode
    armed: bool
    landed: LandedState
    system_status: str  # "standby" | "active" | "critical" | "emergency" (MAV_STATE)
    ready_to_arm: bool
    not_ready_reason: str
    battery: Battery
    home: Home | None
    mission_count: int
    mission_current: int
    time_boot_ms: int
    """Simulated time since the node started, ms (the MAVLink clock)."""
    local_origin: LocalOrigin | None = None
    """The frame of local positions (LOCAL_POSITION_NED, offboard local setpoints); ``None``
    while the autopilot has none (then no local position is reported)."""
    mission_state: MissionState = MissionState.NO_MISSION


@dataclass(frozen=True)
class MissionItem:
    """One mission item, ``MISSION_ITEM_INT``-shaped (lat/lon in degrees, alt in metres)."""

    seq: int
    command: int  # MAV_CMD
    frame: int = 3  # MAV_FRAME_GLOBAL_RELATIVE_ALT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    autocontinue: bool = True
    current: bool = False


@dataclass(frozen=True)
class ParamInfo:
    name: str  # PX4 name, ≤ 16 characters
    type: str  # "int32" | "float"
    value: float
    default: float
    min: float | None
    max: float | None
    description: str
    index: int


@dataclass(frozen=True)
class FixedWingGuidance:
    """A fixed wing's outer-loop targets: airspeed, course over ground and altitude.

    ``down_m`` is about the scenario origin (the swarm's common frame, which is the autopilots'
    group frame). IMFlySim's own, with no MAVLink counterpart (PX4's fixed-wing offboard takes
    positions, velocities and attitudes only): the onboard slot's ``GuidanceSetpoint`` reaches the
    controller this way (docs/swarm.md)."""

    airspeed_mps: float
    course_rad: float
    down_m: float


@dataclass(frozen=True)
class OffboardSetpoint:
    """An offboard setpoint; unset fields are ``None`` (MAVLink type_mask semantics).

    Local positions are NED in the node's local frame (:attr:`AutopilotStatus.local_origin`),
    velocities NED; global positions carry lat/lon/alt_amsl. ``guidance`` (fixed wing only) comes from the
    onboard slot, never from MAVLink.
    """

    position_ned_m: tuple[float, float, float] | None = None
    velocity_ned_mps: tuple[float, float, float] | None = None
    yaw_rad: float | None = None
    yaw_rate_radps: float | None = None
    global_position: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_amsl_m
    attitude_wxyz: tuple[float, float, float, float] | None = None
    body_rates_radps: tuple[float, float, float] | None = None
    thrust: float | None = None  # 0..1
    guidance: FixedWingGuidance | None = None


@dataclass(frozen=True)
class Event:
    """Something the endpoint reports: ``kind`` is "mission_item_reached" (``seq``),
    "mission_current" (``seq``) or "statustext" (``severity`` 0..7, ``text``)."""

    kind: str
    seq: int = -1
    severity: int = 6
    text: str = ""
    time_s: float = 0.0
