"""Telemetry: what a node's MAVLink stream last said about the vehicle.

Updated by the link from HEARTBEAT (mode, armed, state), GLOBAL_POSITION_INT,
VFR_HUD, SYS_STATUS / BATTERY_STATUS, GPS_RAW_INT, EXTENDED_SYS_STATE,
MISSION_CURRENT, HOME_POSITION and STATUSTEXT. Units are SI with the unit in the
name; PX4 modes are decoded with :mod:`imflysim.mavlink.px4`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, fields

from pymavlink.dialects.v20 import common as mav

from imflysim.mavlink import px4

_STATES = {v: k for k, v in px4.MAV_STATES.items()}
_LANDED = {v: k for k, v in px4.LANDED_STATES.items()}
_VEHICLE = {
    mav.MAV_TYPE_QUADROTOR: "multicopter",
    mav.MAV_TYPE_HEXAROTOR: "multicopter",
    mav.MAV_TYPE_OCTOROTOR: "multicopter",
    mav.MAV_TYPE_FIXED_WING: "fixed_wing",
}
MESSAGES_KEPT = 8


def mode_name(custom_mode: int) -> str:
    """``hold``, ``mission``, … for a PX4 ``custom_mode``; ``px4:MAIN.SUB`` for modes we don't name."""
    mode = px4.mode_from_custom(custom_mode)
    if mode is not None:
        return mode.value
    main, sub = px4.split_custom_mode(custom_mode)
    return f"px4:{main}.{sub}"


@dataclass
class TelemetryState:
    """Latest values (``None`` until heard)."""

    mode: str | None = None
    armed: bool | None = None
    system_status: str | None = None
    landed: str | None = None
    vehicle_type: str | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_amsl_m: float | None = None
    alt_rel_m: float | None = None
    heading_deg: float | None = None
    groundspeed_mps: float | None = None
    airspeed_mps: float | None = None
    climb_mps: float | None = None
    battery_pct: float | None = None
    battery_v: float | None = None
    gps_fix_type: int | None = None
    satellites: int | None = None
    mission_current: int | None = None
    mission_count: int | None = None
    home_lat_deg: float | None = None
    home_lon_deg: float | None = None
    home_alt_amsl_m: float | None = None
    messages: deque[str] = field(default_factory=lambda: deque(maxlen=MESSAGES_KEPT))

    def as_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "messages"}
        out["messages"] = list(self.messages)
        return out

    def update(self, msg, mtype: str) -> None:
        handler = _HANDLERS.get(mtype)
        if handler is not None:
            handler(self, msg)


def _heartbeat(t: TelemetryState, m) -> None:
    t.mode = mode_name(m.custom_mode) if m.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else None
    t.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
    t.system_status = _STATES.get(m.system_status, str(m.system_status))
    t.vehicle_type = _VEHICLE.get(m.type, t.vehicle_type)


def _global_position(t: TelemetryState, m) -> None:
    t.lat_deg = m.lat * 1e-7
    t.lon_deg = m.lon * 1e-7
    t.alt_amsl_m = m.alt * 1e-3
    t.alt_rel_m = m.relative_alt * 1e-3
    if m.hdg != 65535:
        t.heading_deg = m.hdg * 0.01


def _vfr_hud(t: TelemetryState, m) -> None:
    t.groundspeed_mps = float(m.groundspeed)
    t.airspeed_mps = float(m.airspeed)
    t.climb_mps = float(m.climb)
    t.heading_deg = float(m.heading)


def _sys_status(t: TelemetryState, m) -> None:
    if m.battery_remaining >= 0:
        t.battery_pct = float(m.battery_remaining)
    if m.voltage_battery != 65535:
        t.battery_v = m.voltage_battery * 1e-3


def _battery_status(t: TelemetryState, m) -> None:
    if m.battery_remaining >= 0:
        t.battery_pct = float(m.battery_remaining)


def _gps(t: TelemetryState, m) -> None:
    t.gps_fix_type = int(m.fix_type)
    t.satellites = None if m.satellites_visible == 255 else int(m.satellites_visible)


def _ext_state(t: TelemetryState, m) -> None:
    t.landed = _LANDED.get(m.landed_state, "undefined")


NO_MISSION_TOTAL = 65535
"""MISSION_CURRENT ``total`` when the vehicle holds no mission (UINT16_MAX, as PX4 sends it)."""


def _mission_current(t: TelemetryState, m) -> None:
    t.mission_current = int(m.seq)
    total = getattr(m, "total", None)  # a MAVLink 2 extension: 0 from senders that predate it
    if total is not None:
        t.mission_count = 0 if total == NO_MISSION_TOTAL else int(total)


def _home(t: TelemetryState, m) -> None:
    t.home_lat_deg = m.latitude * 1e-7
    t.home_lon_deg = m.longitude * 1e-7
    t.home_alt_amsl_m = m.altitude * 1e-3


def _statustext(t: TelemetryState, m) -> None:
    text = m.text if isinstance(m.text, str) else m.text.decode("utf-8", "replace")
    t.messages.append(text.split("\x00", 1)[0])


_HANDLERS = {
    "HEARTBEAT": _heartbeat,
    "GLOBAL_POSITION_INT": _global_position,
    "VFR_HUD": _vfr_hud,
    "SYS_STATUS": _sys_status,
    "BATTERY_STATUS": _battery_status,
    "GPS_RAW_INT": _gps,
    "EXTENDED_SYS_STATE": _ext_state,
    "MISSION_CURRENT": _mission_current,
    "HOME_POSITION": _home,
    "STATUSTEXT": _statustext,
}
READS = frozenset(_HANDLERS)
"""The message types the console reads (a node's console link streams these, ``px4.CONSOLE_RATES_HZ``)."""
