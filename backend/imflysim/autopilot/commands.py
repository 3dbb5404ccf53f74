"""The commands an autopilot takes, as plain data: what crosses the shard boundary inward.

Nothing outside a shard holds an autopilot. The MAVLink endpoint, REST, the referee,
a scenario's missions and scripts change or ask a node's autopilot only with these:
frozen dataclasses, one per kind, made of plain values (numbers, strings, enums,
tuples of frozen dataclasses), so they pickle unchanged to a worker process or a Ray
actor. A shard applies them at a snapshot boundary (``sim/boundary.py``) through one
``match`` (``autopilot/dispatch.py``) and answers each with its result:

============================  ==========================================================
command                       result
============================  ==========================================================
:class:`Arm`, :class:`ArmWhenReady` … :class:`MissionSetCurrent`, :class:`SetBattery`
                              :class:`~imflysim.autopilot.interface.CommandResult`
:class:`ParamSet`             :class:`ParamSetResult`
:class:`Offboard`             ``None`` (a setpoint stream is not acknowledged)
:class:`ParamList`            ``tuple[ParamInfo, ...]``
:class:`ParamGet`             ``ParamInfo | None`` (``None``: no such parameter)
:class:`MissionItems`         ``tuple[MissionItem, ...]`` (as uploaded)
============================  ==========================================================

The last three are queries: they change nothing. A node without an autopilot answers
every command with :data:`NO_AUTOPILOT` (queries: empty, ``None``).
"""

from __future__ import annotations

from dataclasses import dataclass

from imflysim.autopilot.interface import (
    CommandResult,
    FlightMode,
    MissionItem,
    OffboardSetpoint,
    ParamInfo,
    Result,
)


@dataclass(frozen=True)
class Arm:
    force: bool = False
    """Skip the preflight checks (PX4's 21196)."""


@dataclass(frozen=True)
class ArmWhenReady:
    """Arm as soon as the preflight checks pass (the estimate has converged): a scenario's autostart.
    Answered ACCEPTED at once (armed now, or pending)."""


@dataclass(frozen=True)
class Disarm:
    force: bool = False
    """Disarm in the air too."""


@dataclass(frozen=True)
class SetMode:
    mode: FlightMode


@dataclass(frozen=True)
class Takeoff:
    alt_m: float | None = None
    """Above home; ``None``: MIS_TAKEOFF_ALT."""


@dataclass(frozen=True)
class Land:
    pass


@dataclass(frozen=True)
class ReturnToLaunch:
    pass


@dataclass(frozen=True)
class Hold:
    pass


@dataclass(frozen=True)
class MissionStart:
    first: int = 0


@dataclass(frozen=True)
class Reposition:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float | None = None
    """``None``: the current altitude."""
    speed_mps: float | None = None


@dataclass(frozen=True)
class ChangeSpeed:
    speed_mps: float
    """0 or less: back to the default cruise speed."""


@dataclass(frozen=True)
class MissionUpload:
    items: tuple[MissionItem, ...]


@dataclass(frozen=True)
class MissionClear:
    pass


@dataclass(frozen=True)
class MissionSetCurrent:
    seq: int
    """−1: keep the current item (with ``reset``)."""
    reset: bool = False


@dataclass(frozen=True)
class ParamSet:
    name: str
    value: float


@dataclass(frozen=True)
class Offboard:
    setpoint: OffboardSetpoint


@dataclass(frozen=True)
class SetBattery:
    """Fault injection (no MAVLink counterpart): pin the remaining charge, or release it (``None``)."""

    remaining_pct: float | None


@dataclass(frozen=True)
class GcsHeartbeat:
    """A ground station's HEARTBEAT (``MAV_TYPE_GCS``) reached the node (sent by its MAVLink endpoint):
    the data-link-loss failsafe (``NAV_DLL_ACT`` after ``COM_DL_LOSS_T``) counts from the latest one."""


@dataclass(frozen=True)
class ParamList:
    pass


@dataclass(frozen=True)
class ParamGet:
    key: str | int
    """A PX4 name or the parameter's index."""


@dataclass(frozen=True)
class MissionItems:
    pass


AutopilotCommand = (
    Arm
    | ArmWhenReady
    | Disarm
    | SetMode
    | Takeoff
    | Land
    | ReturnToLaunch
    | Hold
    | MissionStart
    | Reposition
    | ChangeSpeed
    | MissionUpload
    | MissionClear
    | MissionSetCurrent
    | ParamSet
    | Offboard
    | SetBattery
    | GcsHeartbeat
    | ParamList
    | ParamGet
    | MissionItems
)
AUTOPILOT_COMMANDS = (
    Arm,
    ArmWhenReady,
    Disarm,
    SetMode,
    Takeoff,
    Land,
    ReturnToLaunch,
    Hold,
    MissionStart,
    Reposition,
    ChangeSpeed,
    MissionUpload,
    MissionClear,
    MissionSetCurrent,
    ParamSet,
    Offboard,
    SetBattery,
    GcsHeartbeat,
    ParamList,
    ParamGet,
    MissionItems,
)
QUERIES = (ParamList, ParamGet, MissionItems)
UNACKNOWLEDGED = (Offboard, GcsHeartbeat)
"""Commands nobody waits an answer for (a setpoint stream, the ground station's heartbeats)."""


@dataclass(frozen=True)
class ParamSetResult:
    accepted: bool
    info: ParamInfo | None
    """The parameter after the set (its old value when refused); ``None``: no such parameter."""
    reason: str = ""
    """Why it was refused."""


NO_AUTOPILOT = CommandResult(Result.UNSUPPORTED, "the node has no autopilot")


def no_autopilot_answer(command: AutopilotCommand):
    """What a node without an autopilot answers ``command``."""
    match command:
        case ParamList() | MissionItems():
            return ()
        case ParamGet():
            return None
        case ParamSet():
            return ParamSetResult(False, None, "the node has no autopilot")
        case Offboard() | GcsHeartbeat():
            return None
        case _:
            return NO_AUTOPILOT
