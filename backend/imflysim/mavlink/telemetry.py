"""Telemetry: the streamed messages, built from the latest snapshot and the autopilot status.

Each builder takes a :class:`View` of one node at one instant and returns a pymavlink
message (or ``None`` when there is nothing to say, e.g. no home yet). Positions and
attitudes come from the snapshot row (``physics.fdm.STATE_FIELDS``), mode, battery,
home and mission progress from ``AutopilotHandle.status()``, fetched at most once per
view. Timestamps are simulated time: ``time_boot_ms`` and ``time_usec`` count from
the start of the simulation; stream *rates* are wall-clock (see docs/mavlink.md).
Local positions (LOCAL_POSITION_NED, ALTITUDE's local altitude, HOME_POSITION's x/y/z)
are in the node's local frame, whose origin GPS_GLOBAL_ORIGIN announces
(:data:`SEND_ON_CHANGE`: a link gets it when it starts streaming and again when the
origin moves, as PX4's stream does; MAV_CMD_REQUEST_MESSAGE always gets it).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.interface import AutopilotStatus, FlightMode
from imflysim.mavlink import px4
from imflysim.physics.fdm import FIELD_INDEX

_I = FIELD_INDEX
LAT, LON, ALT, AGL = _I["lat_deg"], _I["lon_deg"], _I["alt_amsl_m"], _I["alt_agl_m"]
VN, VE, VD = _I["vel_n_mps"], _I["vel_e_mps"], _I["vel_d_mps"]
ROLL, PITCH, YAW = _I["roll_rad"], _I["pitch_rad"], _I["yaw_rad"]
P, Q, R = _I["p_radps"], _I["q_radps"], _I["r_radps"]
CAS, GS = _I["airspeed_mps"], _I["groundspeed_mps"]
CTRL0 = _I["ctrl0"]

SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav.MAV_SYS_STATUS_AHRS | mav.MAV_SYS_STATUS_SENSOR_BATTERY
)
PREARM = mav.MAV_SYS_STATUS_PREARM_CHECK
U16_MAX, I16_MAX = 65535, 32767
_HOME_Q = [1.0, 0.0, 0.0, 0.0]
_ZERO4 = [0.0, 0.0, 0.0, 0.0]


def _clamp_i(v: float, lo: int, hi: int) -> int:
    if not math.isfinite(v):
        return 0
    return max(lo, min(hi, int(round(v))))


class View:
    """One node at one instant: the snapshot row, the sim time; the local position,
    the quaternion and the autopilot status on demand (most messages need none)."""

    __slots__ = ("ep", "row", "time_s", "_snap", "_status")

    def __init__(self, ep, row, time_s: float, snap):
        self.ep = ep
        self.row = row
        self.time_s = time_s
        self._snap = snap
        self._status: AutopilotStatus | None = None

    @property
    def ned(self):
        """NED about the snapshot's origin (the scenario frame)."""
        return self._snap.ned_m[self.ep.index]

    @property
    def snapshot_origin(self) -> tuple[float, float, float]:
        return self._snap.origin

    @property
    def quat(self) -> list[float]:
        return self._snap.quat_wxyz[self.ep.index].tolist()

    @property
    def status(self) -> AutopilotStatus:
        if self._status is None:
            self._status = self.ep.status()
        return self._status

    @property
    def time_boot_ms(self) -> int:
        return int(self.time_s * 1000.0) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        return int(self.time_s * 1e6)

    def home_alt(self) -> float:
        home = self.status.home
        return home.alt_amsl_m if home is not None else self.ep.origin_alt_m


def heartbeat(v: View):
    s = v.status
    return mav.MAVLink_heartbeat_message(
        px4.mav_type(s.vehicle_type), px4.AUTOPILOT,
        px4.base_mode(s.mode, s.armed, s.vehicle_type != "fixed_wing"),
        px4.custom_mode(s.mode), px4.mav_state(s.system_status), 3)


def sys_status(v: View):
    s = v.status
    b = s.battery
    health = SENSORS | (PREARM if s.ready_to_arm else 0)
    return mav.MAVLink_sys_status_message(
        SENSORS | PREARM, SENSORS | PREARM, health, 100,
        _clamp_i(b.voltage_v * 1000, 0, 65534), _clamp_i(b.current_a * 100, -1, 32767),
        _clamp_i(b.remaining_pct, -1, 100), 0, 0, 0, 0, 0, 0, 0, 0, 0)


def extended_sys_state(v: View):
    return mav.MAVLink_extended_sys_state_message(px4.VTOL_STATE, px4.landed_state(v.status))


def global_position_int(v: View):
    r = v.row
    return mav.MAVLink_global_position_int_message(
        v.time_boot_ms, int(r[LAT] * 1e7), int(r[LON] * 1e7), int(r[ALT] * 1000),
        int((r[ALT] - v.home_alt()) * 1000),
        _clamp_i(r[VN] * 100, -32768, 32767), _clamp_i(r[VE] * 100, -32768, 32767),
        _clamp_i(r[VD] * 100, -32768, 32767), int(math.degrees(r[YAW]) % 360.0 * 100) % 36000)


def local_position_ned(v: View):
    local = v.ep.local_ned(v)
    if local is None:
        return None
    r = v.row
    x, y, z = local
    return mav.MAVLink_local_position_ned_message(v.time_boot_ms, x, y, z, r[VN], r[VE], r[VD])


def gps_global_origin(v: View):
    origin = v.status.local_origin
    if origin is None:
        return None
    f = origin.frame
    return mav.MAVLink_gps_global_origin_message(int(round(f.lat_deg * 1e7)), int(round(f.lon_deg * 1e7)),
                                                 int(round(f.alt_m * 1000)), int(round(origin.time_s * 1e6)))


def attitude(v: View):
    r = v.row
    return mav.MAVLink_attitude_message(v.time_boot_ms, r[ROLL], r[PITCH], r[YAW], r[P], r[Q], r[R])


def attitude_quaternion(v: View):
    r = v.row
    w, x, y, z = v.quat
    return mav.MAVLink_attitude_quaternion_message(v.time_boot_ms, w, x, y, z, r[P], r[Q], r[R], _ZERO4)


def vfr_hud(v: View):
    r = v.row
    return mav.MAVLink_vfr_hud_message(r[CAS], r[GS], int(math.degrees(r[YAW]) % 360.0) % 360,
                                       _clamp_i(v.ep.throttle(r) * 100, 0, 100), r[ALT], -r[VD])


def gps_raw_int(v: View):
    r = v.row
    cog = math.degrees(math.atan2(r[VE], r[VN])) % 360.0 if r[GS] > 0.2 else 0.0
    return mav.MAVLink_gps_raw_int_message(
        v.time_usec, mav.GPS_FIX_TYPE_3D_FIX, int(r[LAT] * 1e7), int(r[LON] * 1e7), int(r[ALT] * 1000),
        80, 120, _clamp_i(r[GS] * 100, 0, 65534), int(cog * 100) % 36000, 14,
        int(r[ALT] * 1000), 500, 800, 100, 0, 0)


def battery_status(v: View):
    b = v.status.battery
    cells = [U16_MAX] * 10
    cells[0] = _clamp_i(b.voltage_v * 1000, 0, 65534)
    return mav.MAVLink_battery_status_message(
        0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, I16_MAX, cells,
        _clamp_i(b.current_a * 100, -1, 32767), _clamp_i(b.consumed_mah, -1, 2**31 - 1), -1,
        _clamp_i(b.remaining_pct, -1, 100), 0, mav.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)


def altitude(v: View):
    r = v.row
    local = v.ep.local_ned(v)
    return mav.MAVLink_altitude_message(v.time_usec, r[ALT], r[ALT], -local[2] if local else math.nan,
                                        r[ALT] - v.home_alt(), r[ALT] - r[AGL], r[AGL])


def home_position(v: View):
    home = v.status.home
    if home is None:
        return None
    x, y, z = v.ep.home_local_ned(home)
    return mav.MAVLink_home_position_message(
        int(home.lat_deg * 1e7), int(home.lon_deg * 1e7), int(home.alt_amsl_m * 1000), x, y, z,
        _HOME_Q, 0.0, 0.0, 0.0, v.time_usec)


def mission_current(v: View):
    """PX4's MISSION_CURRENT: the current item, the item count (UINT16_MAX without a mission), the
    autopilot's mission state and whether it is in mission mode (1) or suspended (2)."""
    s = v.status
    total = s.mission_count if s.mission_count > 0 else U16_MAX
    return mav.MAVLink_mission_current_message(max(0, min(65535, s.mission_current)), total,
                                               px4.MISSION_STATES[s.mission_state],
                                               1 if s.mode is FlightMode.MISSION else 2)


def system_time(v: View):
    return mav.MAVLink_system_time_message(int(v.ep.start_unix_s * 1e6) + v.time_usec, v.time_boot_ms)


BUILDERS = {
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": sys_status,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "GLOBAL_POSITION_INT": global_position_int,
    "LOCAL_POSITION_NED": local_position_ned,
    "GPS_GLOBAL_ORIGIN": gps_global_origin,
    "ATTITUDE": attitude,
    "ATTITUDE_QUATERNION": attitude_quaternion,
    "VFR_HUD": vfr_hud,
    "GPS_RAW_INT": gps_raw_int,
    "BATTERY_STATUS": battery_status,
    "ALTITUDE": altitude,
    "HOME_POSITION": home_position,
    "MISSION_CURRENT": mission_current,
    "SYSTEM_TIME": system_time,
}
"""Streamable messages by name."""

SEND_ON_CHANGE = {
    "GPS_GLOBAL_ORIGIN": lambda m: (m.latitude, m.longitude, m.altitude, m.time_usec),
}
"""Streams a link sends only when this content differs from what the link last got
(PX4 ``streams/GPS_GLOBAL_ORIGIN.hpp``: checked at the stream's rate, sent on change)."""

MSG_IDS = {name: getattr(mav, f"MAVLINK_MSG_ID_{name}") for name in BUILDERS}
NAMES_BY_ID = {v: k for k, v in MSG_IDS.items()}
