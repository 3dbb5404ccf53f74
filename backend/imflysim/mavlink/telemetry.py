"""Telemetry: the streamed messages, built from the latest snapshot and the autopilot status.

Each builder takes a :class:`View` of one node at one instant and returns the message as its
field values (a ``wire.Outgoing``; ``.message()`` is the pymavlink message), or ``None`` when
there is nothing to say, e.g. no home yet. Positions and
attitudes come from the snapshot row (``physics.fdm.STATE_FIELDS``), mode, battery,
home and mission progress from the node's autopilot status (the snapshot's status table),
fetched at most once per view. Timestamps are simulated time: ``time_boot_ms`` and ``time_usec`` count from
the start of the simulation; stream *rates* are wall-clock (see docs/mavlink.md).
**What PX4 reports.** The position, velocity and attitude messages (GLOBAL_POSITION_INT,
LOCAL_POSITION_NED, ATTITUDE, ATTITUDE_QUATERNION, VFR_HUD, ALTITUDE) carry the autopilot's
*estimate* (the EKF, or truth for ``estimator: truth``; nodes without an autopilot: the
simulated state); GPS_RAW_INT, HIGHRES_IMU, SCALED_IMU and SCALED_PRESSURE the sensor
models' latest samples; ESTIMATOR_STATUS the estimator's solution flags and accuracy;
SYS_STATUS the fitted sensors and their health. They read ``Snapshot.sensor_rows``
(``snapshot.SENSOR_FIELDS``), which reaches the streamer with the state rows.
Local positions (LOCAL_POSITION_NED, ALTITUDE's local altitude, HOME_POSITION's x/y/z)
are in the node's local frame, whose origin GPS_GLOBAL_ORIGIN announces
(:data:`SEND_ON_CHANGE`: a link gets it when it starts streaming and again when the
origin moves, as PX4's stream does; MAV_CMD_REQUEST_MESSAGE always gets it).
"""

from __future__ import annotations

import math
import operator

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.interface import AutopilotStatus, FlightMode
from imflysim.frames import euler_to_quat
from imflysim.mavlink import px4, wire
from imflysim.physics.fdm import FIELD_INDEX
from imflysim.sim.snapshot import SENSOR_INDEX as _S

_I = FIELD_INDEX
_isfinite = math.isfinite
LAT, LON, ALT, AGL = _I["lat_deg"], _I["lon_deg"], _I["alt_amsl_m"], _I["alt_agl_m"]
VN, VE, VD = _I["vel_n_mps"], _I["vel_e_mps"], _I["vel_d_mps"]
ROLL, PITCH, YAW = _I["roll_rad"], _I["pitch_rad"], _I["yaw_rad"]
P, Q, R = _I["p_radps"], _I["q_radps"], _I["r_radps"]
CAS, GS = _I["airspeed_mps"], _I["groundspeed_mps"]
CTRL0 = _I["ctrl0"]

SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav.MAV_SYS_STATUS_AHRS
    | mav.MAV_SYS_STATUS_SENSOR_BATTERY
)
PREARM = mav.MAV_SYS_STATUS_PREARM_CHECK
_SENSOR_BITS = {  # SYS_STATUS bit: the sensor_rows column that says the sensor is fitted
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO: "imu_time_s",
    mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL: "imu_time_s",
    mav.MAV_SYS_STATUS_SENSOR_3D_MAG: "mag_time_s",
    mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE: "baro_time_s",
    mav.MAV_SYS_STATUS_SENSOR_GPS: "gps_time_s",
    mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE: "airspeed_time_s",
    mav.MAV_SYS_STATUS_SENSOR_LASER_POSITION: "rangefinder_distance_m",
}
SENSOR_STALE_S = 0.5
"""A fitted sensor whose latest sample is older than this is reported unhealthy (stopped, or lost)."""
GPS_FIX_TYPES = {0: mav.GPS_FIX_TYPE_NO_FIX, 2: mav.GPS_FIX_TYPE_2D_FIX, 3: mav.GPS_FIX_TYPE_3D_FIX}
"""The receiver's fix type (u-blox / PX4 numbering) as GPS_RAW_INT's; a node without a receiver sends NO_GPS."""
HIGHRES_BITS = {
    "imu_time_s": 0b111111,
    "mag_time_s": 0b111000000,
    "baro_time_s": 0b1101000000000,
    "airspeed_time_s": 0b10000000000,
}
"""HIGHRES_IMU ``fields_updated`` bits per sensor: accel+gyro, mag, abs pressure + pressure alt + temperature,
diff pressure."""
U16_MAX, I16_MAX = 65535, 32767
_ALTITUDE = wire.layout(mav.MAVLink_altitude_message)
_ATTITUDE = wire.layout(mav.MAVLink_attitude_message)
_ATTITUDE_QUATERNION = wire.layout(mav.MAVLink_attitude_quaternion_message)
_BATTERY_STATUS = wire.layout(mav.MAVLink_battery_status_message)
_ESTIMATOR_STATUS = wire.layout(mav.MAVLink_estimator_status_message)
_EXTENDED_SYS_STATE = wire.layout(mav.MAVLink_extended_sys_state_message)
_GLOBAL_POSITION_INT = wire.layout(mav.MAVLink_global_position_int_message)
_GPS_GLOBAL_ORIGIN = wire.layout(mav.MAVLink_gps_global_origin_message)
_GPS_RAW_INT = wire.layout(mav.MAVLink_gps_raw_int_message)
_HEARTBEAT = wire.layout(mav.MAVLink_heartbeat_message)
_HIGHRES_IMU = wire.layout(mav.MAVLink_highres_imu_message)
_HOME_POSITION = wire.layout(mav.MAVLink_home_position_message)
_LOCAL_POSITION_NED = wire.layout(mav.MAVLink_local_position_ned_message)
_MISSION_CURRENT = wire.layout(mav.MAVLink_mission_current_message)
_SCALED_IMU = wire.layout(mav.MAVLink_scaled_imu_message)
_SCALED_PRESSURE = wire.layout(mav.MAVLink_scaled_pressure_message)
_SYS_STATUS = wire.layout(mav.MAVLink_sys_status_message)
_SYSTEM_TIME = wire.layout(mav.MAVLink_system_time_message)
_VFR_HUD = wire.layout(mav.MAVLink_vfr_hud_message)
"""The streamed messages' wire layouts: a builder returns ``_ATTITUDE(...)`` (a ``wire.Outgoing``, framed without a
pymavlink message object; ``.message()`` gives that object)."""
_HOME_Q = [1.0, 0.0, 0.0, 0.0]
_ZERO4 = [0.0, 0.0, 0.0, 0.0]


def _clamp_i(v: float, lo: int, hi: int) -> int:
    """``v`` rounded to the nearest integer in ``lo..hi`` (0 for NaN and infinities)."""
    if not _isfinite(v):
        return 0
    r = int(round(v))
    return lo if r < lo else hi if r > hi else r


_NAV_ESTIMATE = operator.itemgetter(
    *(
        _S[k]
        for k in (
            "est_lat_deg",
            "est_lon_deg",
            "est_alt_amsl_m",
            "est_vel_n_mps",
            "est_vel_e_mps",
            "est_vel_d_mps",
            "est_roll_rad",
            "est_pitch_rad",
            "est_yaw_rad",
        )
    )
)
"""The estimate's lat, lon, alt AMSL, vn, ve, vd, roll, pitch, yaw from a ``sensor_rows`` row (one C call)."""
_NAV_STATE = operator.itemgetter(LAT, LON, ALT, VN, VE, VD, ROLL, PITCH, YAW)
"""The same from a state row."""
_GYRO = operator.itemgetter(_S["imu_gyro_x_radps"], _S["imu_gyro_y_radps"], _S["imu_gyro_z_radps"])
_RATES = operator.itemgetter(P, Q, R)
_EST_SOURCE, _EST_LAT, _GYRO_X = _S["est_source"], _S["est_lat_deg"], _S["imu_gyro_x_radps"]


class View:
    """One node at one instant: the snapshot row, the sim time; the local position,
    the quaternion and the autopilot status on demand (most messages need none). What
    several messages of one view read (the sensor row, whether there is an estimate, the
    navigation tuple) is worked out once per view."""

    __slots__ = ("ep", "row", "time_s", "_snap", "_status", "_sensor", "_estimated", "_nav", "_local")

    def __init__(self, ep, row, time_s: float, snap):
        self.ep = ep
        self.row = row
        self.time_s = time_s
        self._snap = snap
        self._status: AutopilotStatus | None = None
        self._sensor: list[float] | None = None
        self._estimated: bool | None = None
        self._nav: tuple[float, ...] | None = None
        self._local: tuple[tuple[float, float, float] | None] | None = None
        """``(local_ned,)`` once worked out (LOCAL_POSITION_NED and ALTITUDE of one view read it both)."""

    @property
    def sensor(self) -> list[float]:
        """The node's ``sensor_rows`` row (estimate and sensor samples; NaN: none)."""
        if self._sensor is None:
            self._sensor = self._snap.sensor_rows[self.ep.index].tolist()
        return self._sensor

    def has(self, column: str) -> bool:
        return math.isfinite(self.sensor[_S[column]])

    @property
    def estimated(self) -> bool:
        """The autopilot reports an estimate (aligned); else messages fall back to the simulated state."""
        if self._estimated is None:
            s = self.sensor
            self._estimated = s[_EST_SOURCE] >= 1 and math.isfinite(s[_EST_LAT])
        return self._estimated

    def nav(self) -> tuple[float, ...]:
        """lat, lon, alt AMSL, vn, ve, vd, roll, pitch, yaw: the estimate, or the state without one."""
        if self._nav is None:
            self._nav = _NAV_ESTIMATE(self.sensor) if self.estimated else _NAV_STATE(self.row)
        return self._nav

    def local_ned(self) -> tuple[float, float, float] | None:
        """The node's position in its local frame (``NodeEndpoint.local_ned``; ``None``: no local frame yet)."""
        if self._local is None:
            self._local = (self.ep.local_ned(self),)
        return self._local[0]

    def body_rates(self) -> tuple[float, float, float]:
        """The gyro's latest sample (what PX4's ATTITUDE carries, bias aside), else the state's rates."""
        s = self.sensor
        if math.isfinite(s[_GYRO_X]):
            return _GYRO(s)
        return _RATES(self.row)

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
    return _HEARTBEAT(
        px4.mav_type(s.vehicle_type),
        px4.AUTOPILOT,
        px4.base_mode(s.mode, s.armed, s.vehicle_type != "fixed_wing"),
        px4.custom_mode(s.mode),
        px4.mav_state(s.system_status),
        3,
    )


def sensor_bits(v: View) -> tuple[int, int]:
    """(present, healthy) SYS_STATUS sensor bits: the fitted sensors, fresh ones healthy (a GPS with a 3D fix),
    the AHRS healthy once the estimate has converged."""
    sens = v.sensor
    if not any(math.isfinite(sens[_S[c]]) for c in _SENSOR_BITS.values()):
        return SENSORS, SENSORS  # no sensor models (a node without them): reported as PX4 SITL reports its own
    present = SENSORS & ~(
        mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
        | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
        | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | mav.MAV_SYS_STATUS_SENSOR_GPS
    )
    healthy = present & ~mav.MAV_SYS_STATUS_AHRS
    for bit, column in _SENSOR_BITS.items():
        t = sens[_S[column]]
        if column == "rangefinder_distance_m":
            if math.isfinite(t):
                present |= bit
                healthy |= bit
            continue
        if not math.isfinite(t):
            continue
        present |= bit
        fresh = v.time_s - t <= SENSOR_STALE_S
        if bit == mav.MAV_SYS_STATUS_SENSOR_GPS:
            fresh = fresh and sens[_S["gps_fix_type"]] >= 3
        if fresh:
            healthy |= bit
    if sens[_S["est_converged"]] == 1.0:
        healthy |= mav.MAV_SYS_STATUS_AHRS
    return present, healthy


def sys_status(v: View):
    s = v.status
    b = s.battery
    present, healthy = sensor_bits(v)
    health = healthy | (PREARM if s.ready_to_arm else 0)
    return _SYS_STATUS(
        present | PREARM,
        present | PREARM,
        health,
        100,
        _clamp_i(b.voltage_v * 1000, 0, 65534),
        _clamp_i(b.current_a * 100, -1, 32767),
        _clamp_i(b.remaining_pct, -1, 100),
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )


def extended_sys_state(v: View):
    return _EXTENDED_SYS_STATE(px4.VTOL_STATE, px4.landed_state(v.status))


def global_position_int(v: View):
    lat, lon, alt, vn, ve, vd, _, _, yaw = v.nav()
    return _GLOBAL_POSITION_INT(
        v.time_boot_ms,
        int(lat * 1e7),
        int(lon * 1e7),
        int(alt * 1000),
        int((alt - v.home_alt()) * 1000),
        _clamp_i(vn * 100, -32768, 32767),
        _clamp_i(ve * 100, -32768, 32767),
        _clamp_i(vd * 100, -32768, 32767),
        int(math.degrees(yaw) % 360.0 * 100) % 36000,
    )


def local_position_ned(v: View):
    local = v.local_ned()
    if local is None:
        return None
    _, _, _, vn, ve, vd, _, _, _ = v.nav()
    x, y, z = local
    return _LOCAL_POSITION_NED(v.time_boot_ms, x, y, z, vn, ve, vd)


def gps_global_origin(v: View):
    origin = v.status.local_origin
    if origin is None:
        return None
    f = origin.frame
    return _GPS_GLOBAL_ORIGIN(
        int(round(f.lat_deg * 1e7)),
        int(round(f.lon_deg * 1e7)),
        int(round(f.alt_m * 1000)),
        int(round(origin.time_s * 1e6)),
    )


def attitude(v: View):
    _, _, _, _, _, _, roll, pitch, yaw = v.nav()
    p, q, r = v.body_rates()
    return _ATTITUDE(v.time_boot_ms, roll, pitch, yaw, p, q, r)


def attitude_quaternion(v: View):
    if v.estimated:
        _, _, _, _, _, _, roll, pitch, yaw = v.nav()
        w, x, y, z = (float(c) for c in euler_to_quat(roll, pitch, yaw))
    else:
        w, x, y, z = v.quat
    p, q, r = v.body_rates()
    return _ATTITUDE_QUATERNION(v.time_boot_ms, w, x, y, z, p, q, r, _ZERO4)


def vfr_hud(v: View):
    r = v.row
    _, _, alt, vn, ve, vd, _, _, yaw = v.nav()
    airspeed = v.sensor[_S["airspeed_indicated_mps"]] if v.has("airspeed_indicated_mps") else r[CAS]
    groundspeed = math.hypot(vn, ve) if v.estimated else r[GS]
    return _VFR_HUD(
        airspeed, groundspeed, int(math.degrees(yaw) % 360.0) % 360, _clamp_i(v.ep.throttle(r) * 100, 0, 100), alt, -vd
    )


def gps_raw_int(v: View):
    """The GPS model's latest delivered fix (delayed, noisy; PX4's ``sensor_gps``): eph/epv as DOP × 100,
    h_acc/v_acc the receiver's accuracy in mm. A node without a receiver: NO_GPS."""
    s = v.sensor
    if not v.has("gps_time_s"):
        return _GPS_RAW_INT(v.time_usec, mav.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, U16_MAX, U16_MAX, U16_MAX, U16_MAX, 0)
    fix = GPS_FIX_TYPES.get(int(s[_S["gps_fix_type"]]), mav.GPS_FIX_TYPE_NO_FIX)
    time_usec = int(s[_S["gps_time_s"]] * 1e6)
    if fix < mav.GPS_FIX_TYPE_2D_FIX:
        return _GPS_RAW_INT(time_usec, fix, 0, 0, 0, U16_MAX, U16_MAX, U16_MAX, U16_MAX, 0)
    vn, ve = s[_S["gps_vel_n_mps"]], s[_S["gps_vel_e_mps"]]
    speed = math.hypot(vn, ve)
    cog = math.degrees(math.atan2(ve, vn)) % 360.0 if speed > 0.2 else 0.0
    alt_mm = int(s[_S["gps_alt_amsl_m"]] * 1000)
    return _GPS_RAW_INT(
        time_usec,
        fix,
        int(s[_S["gps_lat_deg"]] * 1e7),
        int(s[_S["gps_lon_deg"]] * 1e7),
        alt_mm,
        _clamp_i(s[_S["gps_hdop"]] * 100, 0, 65534),
        _clamp_i(s[_S["gps_vdop"]] * 100, 0, 65534),
        _clamp_i(speed * 100, 0, 65534),
        int(cog * 100) % 36000,
        int(s[_S["gps_satellites"]]),
        alt_mm,
        _clamp_i(s[_S["gps_eph_m"]] * 1000, 0, 2**31 - 1),
        _clamp_i(s[_S["gps_epv_m"]] * 1000, 0, 2**31 - 1),
        100,
        0,
        0,
    )


def _value(v: View, column: str, scale: float = 1.0, default: float = 0.0) -> float:
    x = v.sensor[_S[column]]
    return x * scale if math.isfinite(x) else default


def highres_imu(v: View):
    """Accelerometer (m/s²), gyroscope (rad/s), magnetometer (gauss), pressures (hPa), pressure altitude and
    temperature from the sensor models; ``fields_updated`` marks what has a new sample since the last
    HIGHRES_IMU of this node (PX4 sets the bits of what was updated)."""
    last = v.ep.highres_times
    updated = 0
    for column, bits in HIGHRES_BITS.items():
        t = v.sensor[_S[column]]
        if math.isfinite(t) and t != last.get(column):
            updated |= bits
            last[column] = t
    return _HIGHRES_IMU(
        v.time_usec,
        _value(v, "imu_accel_x_mps2"),
        _value(v, "imu_accel_y_mps2"),
        _value(v, "imu_accel_z_mps2"),
        _value(v, "imu_gyro_x_radps"),
        _value(v, "imu_gyro_y_radps"),
        _value(v, "imu_gyro_z_radps"),
        _value(v, "mag_x_gauss"),
        _value(v, "mag_y_gauss"),
        _value(v, "mag_z_gauss"),
        _value(v, "baro_pressure_pa", 0.01),
        _value(v, "airspeed_diff_pressure_pa", 0.01),
        _value(v, "baro_alt_m"),
        _value(v, "baro_temperature_c"),
        updated,
        0,
    )


def scaled_imu(v: View):
    """The same samples in MAVLink's integer units: mG, mrad/s, mgauss, c°C."""
    g = 1000.0 / 9.80665
    lim = (-32768, 32767)
    return _SCALED_IMU(
        v.time_boot_ms,
        *(_clamp_i(_value(v, c, g), *lim) for c in ("imu_accel_x_mps2", "imu_accel_y_mps2", "imu_accel_z_mps2")),
        *(_clamp_i(_value(v, c, 1000.0), *lim) for c in ("imu_gyro_x_radps", "imu_gyro_y_radps", "imu_gyro_z_radps")),
        *(_clamp_i(_value(v, c, 1000.0), *lim) for c in ("mag_x_gauss", "mag_y_gauss", "mag_z_gauss")),
        _clamp_i(_value(v, "baro_temperature_c", 100.0), *lim),
    )


def scaled_pressure(v: View):
    """Static pressure (hPa) and temperature (c°C) of the barometer, differential pressure of the pitot."""
    if not v.has("baro_time_s"):
        return None
    return _SCALED_PRESSURE(
        v.time_boot_ms,
        _value(v, "baro_pressure_pa", 0.01),
        _value(v, "airspeed_diff_pressure_pa", 0.01),
        _clamp_i(_value(v, "baro_temperature_c", 100.0), -32768, 32767),
        0,
    )


ESTIMATOR_SOLUTION = (
    mav.ESTIMATOR_ATTITUDE
    | mav.ESTIMATOR_VELOCITY_HORIZ
    | mav.ESTIMATOR_VELOCITY_VERT
    | mav.ESTIMATOR_POS_HORIZ_REL
    | mav.ESTIMATOR_POS_HORIZ_ABS
    | mav.ESTIMATOR_POS_VERT_ABS
    | mav.ESTIMATOR_PRED_POS_HORIZ_REL
    | mav.ESTIMATOR_PRED_POS_HORIZ_ABS
)
"""ESTIMATOR_STATUS flags of a converged GPS-aided solution (PX4 sets these from its EKF's status)."""
DEAD_RECKONING = mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_VELOCITY_VERT | mav.ESTIMATOR_POS_VERT_ABS
"""What is left once the horizontal position is invalid (GPS lost past EKF2_NOAID_TOUT)."""


def estimator_status(v: View):
    """The estimator's solution flags (EKF_STATUS_REPORT-style) and its 1σ position accuracy."""
    if not v.estimated:
        return None
    s = v.sensor
    if s[_S["est_converged"]] == 1.0:
        flags = ESTIMATOR_SOLUTION
    elif s[_S["est_position_valid"]] == 1.0:
        flags = ESTIMATOR_SOLUTION & ~(mav.ESTIMATOR_POS_HORIZ_ABS | mav.ESTIMATOR_PRED_POS_HORIZ_ABS)
    else:
        flags = DEAD_RECKONING
    if v.has("gps_time_s") and s[_S["gps_fix_type"]] < 3:
        flags |= mav.ESTIMATOR_GPS_GLITCH
    return _ESTIMATOR_STATUS(
        v.time_usec, flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, _value(v, "est_pos_h_std_m"), _value(v, "est_pos_v_std_m")
    )


def battery_status(v: View):
    b = v.status.battery
    cells = [U16_MAX] * 10
    cells[0] = _clamp_i(b.voltage_v * 1000, 0, 65534)
    return _BATTERY_STATUS(
        0,
        mav.MAV_BATTERY_FUNCTION_ALL,
        mav.MAV_BATTERY_TYPE_LIPO,
        I16_MAX,
        cells,
        _clamp_i(b.current_a * 100, -1, 32767),
        _clamp_i(b.consumed_mah, -1, 2**31 - 1),
        -1,
        _clamp_i(b.remaining_pct, -1, 100),
        0,
        mav.MAV_BATTERY_CHARGE_STATE_OK,
        [0, 0, 0, 0],
        0,
        0,
    )


def altitude(v: View):
    r = v.row
    local = v.local_ned()
    alt = v.nav()[2]
    terrain = r[ALT] - r[AGL]
    return _ALTITUDE(
        v.time_usec, alt, alt, -local[2] if local else math.nan, alt - v.home_alt(), terrain, alt - terrain
    )


def home_position(v: View):
    home = v.status.home
    if home is None:
        return None
    x, y, z = v.ep.home_local_ned(home)
    return _HOME_POSITION(
        int(home.lat_deg * 1e7),
        int(home.lon_deg * 1e7),
        int(home.alt_amsl_m * 1000),
        x,
        y,
        z,
        _HOME_Q,
        0.0,
        0.0,
        0.0,
        v.time_usec,
    )


def mission_current(v: View):
    """PX4's MISSION_CURRENT: the current item, the item count (UINT16_MAX without a mission), the
    autopilot's mission state and whether it is in mission mode (1) or suspended (2)."""
    s = v.status
    total = s.mission_count if s.mission_count > 0 else U16_MAX
    return _MISSION_CURRENT(
        max(0, min(65535, s.mission_current)),
        total,
        px4.MISSION_STATES[s.mission_state],
        1 if s.mode is FlightMode.MISSION else 2,
    )


def system_time(v: View):
    return _SYSTEM_TIME(int(v.ep.start_unix_s * 1e6) + v.time_usec, v.time_boot_ms)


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
    "HIGHRES_IMU": highres_imu,
    "SCALED_IMU": scaled_imu,
    "SCALED_PRESSURE": scaled_pressure,
    "ESTIMATOR_STATUS": estimator_status,
    "BATTERY_STATUS": battery_status,
    "ALTITUDE": altitude,
    "HOME_POSITION": home_position,
    "MISSION_CURRENT": mission_current,
    "SYSTEM_TIME": system_time,
}
"""Streamable messages by name."""

SEND_ON_CHANGE = {
    "GPS_GLOBAL_ORIGIN": lambda m: m.values,  # latitude, longitude, altitude, time_usec
}
"""Streams a link sends only when this content differs from what the link last got
(PX4 ``streams/GPS_GLOBAL_ORIGIN.hpp``: checked at the stream's rate, sent on change)."""

MSG_IDS = {name: getattr(mav, f"MAVLINK_MSG_ID_{name}") for name in BUILDERS}
NAMES_BY_ID = {v: k for k, v in MSG_IDS.items()}
