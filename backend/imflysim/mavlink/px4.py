"""PX4's MAVLink dialect quirks, in one tested place.

What a ground station or MAVSDK needs to see to treat a node as a PX4 vehicle:

- **Modes.** PX4 puts its flight mode in HEARTBEAT/SET_MODE ``custom_mode`` as a main
  mode in bits 16..23 and an AUTO sub mode in bits 24..31 (``px4_custom_mode.h``):
  main MANUAL=1, ALTCTL=2, POSCTL=3, AUTO=4 (sub READY=1, TAKEOFF=2, LOITER=3,
  MISSION=4, RTL=5, LAND=6), ACRO=5, OFFBOARD=6, STABILIZED=7.
- **base_mode** always carries CUSTOM_MODE_ENABLED, SAFETY_ARMED while armed, and the
  manual/stabilize/guided/auto flags PX4 derives from the mode.
- **Parameters** travel as floats; PX4 encodes integer parameters *bytewise* (the
  int32's four bytes reinterpreted as the float), announced by the
  PARAM_ENCODE_BYTEWISE capability.
- **AUTOPILOT_VERSION**: the capability bits PX4 reports for what we implement, and a
  PX4-style ``flight_sw_version``.
- **Stream rates**: PX4's default rates for its "normal" (GCS link) and "onboard"
  (offboard/API link) MAVLink modes, for the messages we stream.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.interface import AutopilotStatus, FlightMode, MissionState

# -- modes ---------------------------------------------------------------------------
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

MODE_TO_PX4: dict[FlightMode, tuple[int, int]] = {
    FlightMode.MANUAL: (MAIN_MANUAL, 0),
    FlightMode.STABILIZED: (MAIN_STABILIZED, 0),
    FlightMode.ALTCTL: (MAIN_ALTCTL, 0),
    FlightMode.POSCTL: (MAIN_POSCTL, 0),
    FlightMode.HOLD: (MAIN_AUTO, SUB_LOITER),
    FlightMode.TAKEOFF: (MAIN_AUTO, SUB_TAKEOFF),
    FlightMode.MISSION: (MAIN_AUTO, SUB_MISSION),
    FlightMode.RTL: (MAIN_AUTO, SUB_RTL),
    FlightMode.LAND: (MAIN_AUTO, SUB_LAND),
    FlightMode.OFFBOARD: (MAIN_OFFBOARD, 0),
    FlightMode.DESCEND: (MAIN_AUTO, SUB_LAND),  # PX4 reports its Descend failsafe as AUTO.LAND
}
_PX4_TO_MODE = {v: k for k, v in MODE_TO_PX4.items() if k is not FlightMode.DESCEND}
"""A ground station asking for AUTO.LAND gets Land (Descend is entered by the failsafe only)."""


def custom_mode(mode: FlightMode) -> int:
    """HEARTBEAT ``custom_mode`` for ``mode``: ``(main << 16) | (sub << 24)``."""
    main, sub = MODE_TO_PX4[mode]
    return (main << 16) | (sub << 24)


def split_custom_mode(value: int) -> tuple[int, int]:
    """(main, sub) of a PX4 ``custom_mode``."""
    value = int(value) & 0xFFFFFFFF
    return (value >> 16) & 0xFF, (value >> 24) & 0xFF


def mode_from_px4(main: int, sub: int = 0) -> FlightMode | None:
    """The :class:`FlightMode` for PX4 main/sub modes, or ``None`` if we don't fly it.

    Non-AUTO main modes ignore the sub mode (PX4 does too); AUTO without a sub mode
    or with READY means hold.
    """
    main, sub = int(main), int(sub)
    if main != MAIN_AUTO:
        return _PX4_TO_MODE.get((main, 0))
    if sub in (0, SUB_READY):
        return FlightMode.HOLD
    return _PX4_TO_MODE.get((main, sub))


def mode_from_custom(value: int) -> FlightMode | None:
    return mode_from_px4(*split_custom_mode(value))


_MANUAL = mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_STAB = mav.MAV_MODE_FLAG_STABILIZE_ENABLED
_GUIDED = mav.MAV_MODE_FLAG_GUIDED_ENABLED
_AUTO = mav.MAV_MODE_FLAG_AUTO_ENABLED
_MODE_FLAGS = {
    FlightMode.MANUAL: _MANUAL,
    FlightMode.STABILIZED: _MANUAL | _STAB,
    FlightMode.ALTCTL: _MANUAL | _STAB,
    FlightMode.POSCTL: _MANUAL | _STAB | _GUIDED,
    FlightMode.HOLD: _AUTO | _STAB | _GUIDED,
    FlightMode.TAKEOFF: _AUTO | _STAB | _GUIDED,
    FlightMode.MISSION: _AUTO | _STAB | _GUIDED,
    FlightMode.RTL: _AUTO | _STAB | _GUIDED,
    FlightMode.LAND: _AUTO | _STAB | _GUIDED,
    FlightMode.OFFBOARD: _AUTO | _STAB | _GUIDED,
    FlightMode.DESCEND: _AUTO | _STAB | _GUIDED,
}


def base_mode(mode: FlightMode, armed: bool, multicopter: bool = True) -> int:
    """HEARTBEAT ``base_mode`` the way PX4 fills it."""
    flags = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _MODE_FLAGS[mode]
    if mode is FlightMode.MANUAL and multicopter:
        flags |= _STAB
    if armed:
        flags |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


# -- vehicle identity ----------------------------------------------------------------
AUTOPILOT = mav.MAV_AUTOPILOT_PX4
COMPONENT_ID = mav.MAV_COMP_ID_AUTOPILOT1
MAV_TYPES = {"multicopter": mav.MAV_TYPE_QUADROTOR, "fixed_wing": mav.MAV_TYPE_FIXED_WING}


def mav_type(vehicle_type: str) -> int:
    return MAV_TYPES.get(vehicle_type, mav.MAV_TYPE_GENERIC)


MAV_STATES = {
    "uninit": mav.MAV_STATE_UNINIT,
    "boot": mav.MAV_STATE_BOOT,
    "calibrating": mav.MAV_STATE_CALIBRATING,
    "standby": mav.MAV_STATE_STANDBY,
    "active": mav.MAV_STATE_ACTIVE,
    "critical": mav.MAV_STATE_CRITICAL,
    "emergency": mav.MAV_STATE_EMERGENCY,
    "poweroff": mav.MAV_STATE_POWEROFF,
}


def mav_state(system_status: str) -> int:
    return MAV_STATES.get(system_status, mav.MAV_STATE_STANDBY)


LANDED_STATES = {
    "on_ground": mav.MAV_LANDED_STATE_ON_GROUND,
    "in_air": mav.MAV_LANDED_STATE_IN_AIR,
    "takeoff": mav.MAV_LANDED_STATE_TAKEOFF,
    "landing": mav.MAV_LANDED_STATE_LANDING,
}


def landed_state(status: AutopilotStatus) -> int:
    return LANDED_STATES.get(getattr(status.landed, "value", status.landed), mav.MAV_LANDED_STATE_UNDEFINED)


MISSION_STATES = {
    MissionState.NO_MISSION: mav.MISSION_STATE_NO_MISSION,
    MissionState.NOT_STARTED: mav.MISSION_STATE_NOT_STARTED,
    MissionState.ACTIVE: mav.MISSION_STATE_ACTIVE,
    MissionState.PAUSED: mav.MISSION_STATE_PAUSED,
    MissionState.COMPLETE: mav.MISSION_STATE_COMPLETE,
}
"""MISSION_CURRENT ``mission_state``. PX4 itself sends UNKNOWN where there is no mission; the
MAVLink spec's NO_MISSION says the same thing and tells a client that states are reported."""


VTOL_STATE = mav.MAV_VTOL_STATE_UNDEFINED
"""PX4 reports UNDEFINED for vehicles that are not VTOLs (all of ours)."""


# -- parameters -----------------------------------------------------------------------
PARAM_TYPES = {"int32": mav.MAV_PARAM_TYPE_INT32, "float": mav.MAV_PARAM_TYPE_REAL32}
_INT, _FLOAT = struct.Struct("<i"), struct.Struct("<f")


def param_type(type_name: str) -> int:
    return PARAM_TYPES.get(type_name, mav.MAV_PARAM_TYPE_REAL32)


def encode_param(value: float, type_name: str) -> float:
    """The float that carries ``value`` on the wire (bytewise for int32, PX4 style)."""
    if type_name == "int32":
        return _FLOAT.unpack(_INT.pack(int(round(value))))[0]
    return float(value)


def decode_param(wire: float, mav_param_type: int) -> float:
    """The value a PARAM_SET carries: int32 types are bytewise, others plain floats."""
    if mav_param_type in (
        mav.MAV_PARAM_TYPE_INT32,
        mav.MAV_PARAM_TYPE_UINT32,
        mav.MAV_PARAM_TYPE_INT16,
        mav.MAV_PARAM_TYPE_UINT16,
        mav.MAV_PARAM_TYPE_INT8,
        mav.MAV_PARAM_TYPE_UINT8,
    ):
        return float(_INT.unpack(_FLOAT.pack(wire))[0])
    return float(wire)


def param_id(name: str) -> bytes:
    return name.encode("ascii", "replace")[:16]


def param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


# -- AUTOPILOT_VERSION ---------------------------------------------------------------
CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT  # PX4 still answers MISSION_REQUEST
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
"""What we implement. Not MISSION_FENCE / MISSION_RALLY: those uploads are answered
MAV_MISSION_UNSUPPORTED. Not FTP, terrain, flight termination, compass calibration."""

PX4_VERSION = (1, 15, 0)
FIRMWARE_TYPE_OFFICIAL = 255


def flight_sw_version(version: tuple[int, int, int] = PX4_VERSION) -> int:
    major, minor, patch = version
    return (major << 24) | (minor << 16) | (patch << 8) | FIRMWARE_TYPE_OFFICIAL


# -- default stream rates (Hz), PX4 mavlink_main.cpp configure_streams ------------------
NORMAL_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "GLOBAL_POSITION_INT": 5.0,
    "LOCAL_POSITION_NED": 1.0,
    "GPS_GLOBAL_ORIGIN": 1.0,  # checked at 1 Hz, sent on change (telemetry.SEND_ON_CHANGE)
    "ATTITUDE": 15.0,
    "VFR_HUD": 4.0,
    "GPS_RAW_INT": 1.0,
    "SCALED_PRESSURE": 1.0,
    "ESTIMATOR_STATUS": 0.5,
    "BATTERY_STATUS": 0.5,
    "ALTITUDE": 1.0,
    "HOME_POSITION": 0.5,
    "MISSION_CURRENT": 1.0,  # PX4 sends it on change and with the mission feedback (≈1 Hz)
}
"""The GCS link (PX4 "normal" mode). ATTITUDE_QUATERNION is off there, as in PX4."""

CONSOLE_RATES_HZ: dict[str, float] = {
    name: hz
    for name, hz in NORMAL_RATES_HZ.items()
    if name
    not in ("ATTITUDE", "LOCAL_POSITION_NED", "ALTITUDE", "GPS_GLOBAL_ORIGIN", "SCALED_PRESSURE", "ESTIMATOR_STATUS")
}
"""The built-in console's link (ours; no PX4 mode): the GCS set at its rates, less what the
console does not read (``console/telemetry.py``; a test holds the two together): 18 messages
a second per node instead of 35, about half the datagrams."""

ONBOARD_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0,
    "GLOBAL_POSITION_INT": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "GPS_GLOBAL_ORIGIN": 1.0,
    "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 50.0,
    "VFR_HUD": 10.0,
    "GPS_RAW_INT": 5.0,  # PX4: "unlimited" (every GPS fix, ≈5–10 Hz)
    "HIGHRES_IMU": 50.0,
    "SCALED_PRESSURE": 1.0,
    "ESTIMATOR_STATUS": 1.0,
    "BATTERY_STATUS": 0.5,
    "ALTITUDE": 10.0,
    "HOME_POSITION": 0.5,
    "MISSION_CURRENT": 1.0,
    "SYSTEM_TIME": 1.0,
}
"""The offboard/API link (PX4 "onboard" mode)."""
