"""The messages of PX4's simulator interface, built from our sensor samples and truth.

One vehicle's row of the sensor models (``sensors/``) becomes, in PX4's units:

- HIL_SENSOR (every physics frame; id 0, whose ``time_usec`` sets PX4's lockstep clock):
  m/s², rad/s, gauss, hPa, m, °C, and ``fields_updated`` with a group of bits only when
  that sensor has a new sample (PX4 takes a sensor's fields only when *all* its bits are
  set: :class:`SensorSource`);
- HIL_GPS (when the GPS model delivers a fix, after its latency; lost fixes are not sent).
  PX4 copies ``time_usec`` into ``time_utc_usec``, so it is the UTC time of the fix;
- HIL_STATE_QUATERNION (truth, PX4's ``*_groundtruth`` topics) at the interval PX4 asks;
- SYSTEM_TIME (UTC and boot time);
- DISTANCE_SENSOR (when the group fits a rangefinder, ``sensors.rangefinder.enabled``, at its rate): PX4's
  ``simulator_mavlink`` publishes it as ``distance_sensor`` (cm, covariance cm², MAV_SENSOR_ROTATION_PITCH_270 =
  downward), which EKF2 fuses for its terrain estimate (``dist_bottom``) and a fixed wing's mission landing needs
  (``FW_LND_USETER``, ``FW_LND_ABORT``: without one PX4 aborts the landing, "terrain measurement not found");
- RC_CHANNELS (when the group has an RC transmitter, ``px4.rc``): PX4's ``simulator_mavlink`` reads RC from
  this message (``handle_message_rc_channels`` → ``input_rc``), not from HIL_RC_INPUTS_RAW.

Messages are pymavlink's MAVLink 2 classes of the common dialect.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from pymavlink.dialects.v20 import common as mav

from imflysim.frames import STANDARD_GRAVITY_MPS2
from imflysim.schema.sensors import RangefinderSpec
from imflysim.sensors.suite import SensorFrame
from imflysim.sensors.truth import GroundTruth


class SensorSource(enum.IntFlag):
    """HIL_SENSOR ``fields_updated`` bits (MAVLink HIL_SENSOR_UPDATED_FLAGS), grouped as PX4 reads them
    (SimulatorMavlink.hpp ``SensorSource``: a sensor counts as updated when all its bits are set)."""

    ACCEL = 0b111
    GYRO = 0b111 << 3
    MAG = 0b111 << 6
    BARO = (1 << 9) | (1 << 11) | (1 << 12)
    """abs_pressure, pressure_alt and temperature (PX4 takes the temperature with the baro only)."""
    DIFF_PRESS = 1 << 10
    RESET = 1 << 31
    """HIL_SENSOR_UPDATED_RESET: the simulation (re)started. Set in the first HIL_SENSOR of a connection;
    PX4's simulator_mavlink does not read it (it masks with the groups above)."""


_U16_UNKNOWN = 65535


def _u16(value: float) -> int:
    return _U16_UNKNOWN if not math.isfinite(value) else int(min(max(round(value), 0), _U16_UNKNOWN - 1))


def _i16(value: float) -> int:
    return 0 if not math.isfinite(value) else int(min(max(round(value), -32768), 32767))


def hil_sensor(time_usec: int, frame: SensorFrame, row: int, first: bool) -> mav.MAVLink_hil_sensor_message:
    """HIL_SENSOR for vehicle ``row`` of a group's :class:`SensorFrame`; stale sensors' bits are clear."""
    bits = SensorSource(0)
    acc = gyro = mag = (0.0, 0.0, 0.0)
    abs_pressure_hpa = pressure_alt_m = temperature_c = diff_pressure_hpa = 0.0
    imu = frame.imu
    if imu is not None:
        if imu.accel_fresh[row]:
            acc = tuple(float(v) for v in imu.accel_body_mps2[row])
            bits |= SensorSource.ACCEL
        if imu.gyro_fresh[row]:
            gyro = tuple(float(v) for v in imu.gyro_body_radps[row])
            bits |= SensorSource.GYRO
    if frame.mag is not None and frame.mag.fresh[row]:
        mag = tuple(float(v) for v in frame.mag.field_body_gauss[row])
        bits |= SensorSource.MAG
    baro = frame.baro
    if baro is not None and baro.fresh[row]:
        abs_pressure_hpa = float(baro.pressure_pa[row]) / 100.0
        pressure_alt_m = float(baro.alt_m[row])
        temperature_c = float(baro.temperature_c[row])
        bits |= SensorSource.BARO
    airspeed = frame.airspeed
    if airspeed is not None and airspeed.fresh[row]:
        diff_pressure_hpa = float(airspeed.diff_pressure_pa[row]) / 100.0
        bits |= SensorSource.DIFF_PRESS
    if first:
        bits |= SensorSource.RESET
    return mav.MAVLink_hil_sensor_message(
        time_usec, *acc, *gyro, *mag, abs_pressure_hpa, diff_pressure_hpa, pressure_alt_m, temperature_c, int(bits), 0
    )


def hil_gps(utc_usec: int, frame: SensorFrame, row: int) -> mav.MAVLink_hil_gps_message | None:
    """HIL_GPS for a fix delivered now (``None`` when the GPS has nothing new for this vehicle)."""
    gps = frame.gps
    if gps is None or not gps.fresh[row]:
        return None
    fix = int(gps.fix_type[row])
    vel = gps.vel_ned_mps[row]
    has_fix = math.isfinite(float(gps.lat_deg[row]))
    lat = int(round(float(gps.lat_deg[row]) * 1e7)) if has_fix else 0
    lon = int(round(float(gps.lon_deg[row]) * 1e7)) if has_fix else 0
    alt_mm = int(round(float(gps.alt_amsl_m[row]) * 1000.0)) if has_fix else 0
    ground_mps = math.hypot(float(vel[0]), float(vel[1])) if np.isfinite(vel).all() else math.nan
    cog_cdeg = (
        (math.degrees(math.atan2(float(vel[1]), float(vel[0]))) % 360.0) * 100.0
        if math.isfinite(ground_mps) and ground_mps > 0.1
        else math.nan
    )
    return mav.MAVLink_hil_gps_message(
        utc_usec,
        fix,
        lat,
        lon,
        alt_mm,
        _u16(float(gps.eph_m[row]) * 100.0),
        _u16(float(gps.epv_m[row]) * 100.0),
        _u16(ground_mps * 100.0),
        _i16(float(vel[0]) * 100.0),
        _i16(float(vel[1]) * 100.0),
        _i16(float(vel[2]) * 100.0),
        _u16(cog_cdeg),
        int(gps.satellites[row]),
        0,
        0,
    )


def hil_state_quaternion(
    time_usec: int, truth: GroundTruth, row: int, indicated_airspeed_mps: float
) -> mav.MAVLink_hil_state_quaternion_message:
    """Ground truth of vehicle ``row``: attitude, inertial body rates, position, velocity, specific force."""
    q = [float(v) for v in truth.quat_wxyz[row]]
    rates = truth.rates_body_radps[row]
    vel = truth.vel_ned_mps[row]
    acc_mg = truth.specific_force_body_mps2[row] / STANDARD_GRAVITY_MPS2 * 1000.0
    return mav.MAVLink_hil_state_quaternion_message(
        time_usec,
        q,
        float(rates[0]),
        float(rates[1]),
        float(rates[2]),
        int(round(float(truth.lat_deg[row]) * 1e7)),
        int(round(float(truth.lon_deg[row]) * 1e7)),
        int(round(float(truth.alt_amsl_m[row]) * 1000.0)),
        _i16(float(vel[0]) * 100.0),
        _i16(float(vel[1]) * 100.0),
        _i16(float(vel[2]) * 100.0),
        _u16(indicated_airspeed_mps * 100.0),
        _u16(float(truth.true_airspeed_mps[row]) * 100.0),
        _i16(float(acc_mg[0])),
        _i16(float(acc_mg[1])),
        _i16(float(acc_mg[2])),
    )


DISTANCE_SIGNAL_UNKNOWN = 0
"""DISTANCE_SENSOR ``signal_quality`` 0: not known (PX4: -1, taken as usable); our model has no quality figure."""
DISTANCE_SIGNAL_INVALID = 1
"""``signal_quality`` 1: invalid signal (PX4: 0 %, not fused)."""
_COVARIANCE_UNKNOWN = 255


def distance_sensor(
    boot_ms: int, frame: SensorFrame, row: int, spec: RangefinderSpec
) -> mav.MAVLink_distance_sensor_message | None:
    """DISTANCE_SENSOR for a new rangefinder sample of vehicle ``row`` (``None`` when there is none).

    No reading (out of range, beam above the horizon, a failed sensor) goes as ``current_distance`` just past
    ``max_distance`` with signal quality "invalid", so PX4 neither fuses nor holds it."""
    sample = frame.rangefinder
    if sample is None or not sample.fresh[row]:
        return None
    min_cm = _u16(spec.min_range_m * 100.0)
    max_cm = _u16(spec.max_range_m * 100.0)
    distance_m = float(sample.distance_m[row])
    if bool(sample.valid[row]) and math.isfinite(distance_m):
        current_cm = int(min(max(round(distance_m * 100.0), min_cm), max_cm))
        quality = DISTANCE_SIGNAL_UNKNOWN
    else:
        current_cm = min(max_cm + 1, _U16_UNKNOWN - 1)
        quality = DISTANCE_SIGNAL_INVALID
    variance_cm2 = (spec.noise_m * 100.0) ** 2
    covariance = int(min(round(variance_cm2), _COVARIANCE_UNKNOWN - 1))
    return mav.MAVLink_distance_sensor_message(
        boot_ms & 0xFFFFFFFF,
        min_cm,
        max_cm,
        current_cm,
        mav.MAV_DISTANCE_SENSOR_LASER,
        0,
        mav.MAV_SENSOR_ROTATION_PITCH_270,
        covariance,
        signal_quality=quality,
    )


def system_time(utc_usec: int, boot_ms: int) -> mav.MAVLink_system_time_message:
    return mav.MAVLink_system_time_message(utc_usec, boot_ms & 0xFFFFFFFF)


def rc_channels(boot_ms: int, channels: tuple[int, ...], rssi: int) -> mav.MAVLink_rc_channels_message:
    """RC_CHANNELS with ``channels`` (µs, channel 1 first); the channels not given are UINT16_MAX (unused)."""
    raw = list(channels) + [_U16_UNKNOWN] * (18 - len(channels))
    return mav.MAVLink_rc_channels_message(boot_ms & 0xFFFFFFFF, len(channels), *raw, rssi)
