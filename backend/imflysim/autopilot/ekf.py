"""The navigation EKF: position, velocity, attitude, IMU biases (and wind) from the node's sensors.

An error-state extended Kalman filter, vectorised over a group's vehicles (every array
has a leading vehicle axis), in the group's local NED frame (:class:`~imflysim.frames.LocalFrame`).

- **Nominal state** per vehicle: position ``p`` and velocity ``v`` (NED), attitude
  quaternion ``q`` (body FRD → NED, wxyz), accelerometer bias ``b_a`` and gyro bias
  ``b_g`` (body), and for fixed wings the horizontal wind ``w`` (NED).
- **Error state** (15, or 17 with wind): ``δp δv δθ δb_a δb_g [δw]``; the attitude
  error is a small rotation in the NED frame (``R_true = (I + [δθ]×) R``).
- **Prediction** on the IMU's delta angles and delta velocities accumulated over the
  filter period (PX4's EKF2 predicts on downsampled delta angles/velocities too): the
  gyro's inertial rate less the Earth's rotation, sculling-compensated velocity
  increment, gravity; covariance ``F P Fᵀ + Q`` with process noise from the
  parameters below.
- **GPS** position (north, east) and velocity (NED) are fused on a *delayed horizon*:
  the filter keeps a ring buffer of its past position and velocity and forms each
  innovation against the state at the fix's measurement time (delivery time − the
  receiver's latency, PX4's ``EKF2_GPS_DELAY``), then corrects the current state and
  the buffer (a delayed-state scheme: no latency error, no re-propagation).
- **Barometer** height is the height reference (``EKF2_HGT_REF`` baro): its offset is
  taken at alignment against the GPS altitude.
- **Magnetometer**: heading (tilt-compensated, the field's declination from the same
  IGRF-14 model the sensor uses, as PX4 uses its WMM tables).
- **Airspeed** (fixed wing): true airspeed against ``|v − w|``, which estimates the wind.

Alignment needs a 3D fix, IMU data and a magnetometer sample: tilt from the mean
specific force, heading from the magnetometer, position and velocity from the fix.
:attr:`NavigationEkf.converged` gates arming (PX4's preflight estimator checks): the
filter has run :data:`CONVERGE_S`, its position, tilt and heading deviations are
below :data:`MAX_POS_STD_M`, :data:`MAX_TILT_STD_RAD`, :data:`MAX_YAW_STD_RAD`, and GPS
was fused within :data:`NOAID_TIMEOUT_S` (PX4's ``EKF2_NOAID_TOUT``); past that
timeout without GPS the horizontal position is invalid (``pos_valid``) and the
autopilot's position-loss failsafe takes over.

Rate and cost are in docs/autopilot.md ("The estimator"): one prediction per outer
step (the snapshot period, 30 Hz) on the IMU deltas integrated at the physics rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imflysim.frames import LocalFrame
from imflysim.schema.sensors import EKF_MAX_GPS_LATENCY_S

G_MPS2 = 9.80665
EARTH_RATE_RADPS = 7.2921159e-5
EARTH_RADIUS_M = 6_371_000.0

CONVERGE_S = 1.0
"""Alignment to "converged" at the earliest (the covariance settles in well under this)."""
MAX_POS_STD_M = 5.0
MAX_TILT_STD_RAD = math.radians(3.0)
MAX_YAW_STD_RAD = math.radians(8.0)
NOAID_TIMEOUT_S = 5.0
"""PX4 ``EKF2_NOAID_TOUT``: without GPS this long, the horizontal position is invalid."""
ALIGN_FILTER_S = 0.5
"""Tilt alignment reads the specific force low-passed with this time constant, once it has run
this long and its magnitude is within :data:`ALIGN_G_TOLERANCE` of g (the vehicle is not being
accelerated: settling on its gear, a hover, steady flight), as PX4 aligns on filtered accelerations."""
ALIGN_G_TOLERANCE = 0.05
BUFFER_S = EKF_MAX_GPS_LATENCY_S
"""How far back the delayed-state buffer reaches (the longest GPS latency it compensates)."""

P, V, TH, BA, BG, W = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15), slice(15, 17)


@dataclass(frozen=True)
class EkfTuning:
    """Process and measurement noise (PX4 EKF2's defaults where they exist, as densities)."""

    accel_noise_mps2_per_sqrt_hz: float = 0.035
    """EKF2_ACC_NOISE 0.35 m/s² at EKF2's 100 Hz (covers vibration, not just the sensor's white noise)."""
    gyro_noise_radps_per_sqrt_hz: float = 0.0015
    """EKF2_GYR_NOISE 0.015 rad/s at 100 Hz."""
    accel_bias_walk_mps3_per_sqrt_hz: float = 0.01
    gyro_bias_walk_radps2_per_sqrt_hz: float = 1e-4
    wind_walk_mps_per_sqrt_s: float = 0.1
    """EKF2_WIND_NSD 0.05 m/s²/√Hz order."""
    gps_pos_min_m: float = 0.5
    """EKF2_GPS_P_NOISE: the floor under the receiver's eph."""
    gps_vel_noise_mps: float = 0.3
    """EKF2_GPS_V_NOISE."""
    baro_noise_m: float = 2.0
    heading_noise_rad: float = 0.1
    airspeed_noise_mps: float = 1.4
    """EKF2_EAS_NOISE."""
    airspeed_min_mps: float = 5.0
    """EKF2_ARSP_THR: airspeed below this is not fused."""


@dataclass(frozen=True)
class ImuDelta:
    """IMU input of one filter step: integrated over the step, body FRD, one row per vehicle."""

    dtheta_rad: np.ndarray
    dvel_mps: np.ndarray
    gyro_radps: np.ndarray
    """The latest gyro sample (rates the controllers see)."""
    valid: np.ndarray


@dataclass(frozen=True)
class AidingInputs:
    """The aiding measurements of one filter step (fresh rows only are fused)."""

    gps_fresh: np.ndarray
    gps_time_s: np.ndarray
    gps_ned_m: np.ndarray
    """The fix in the filter's frame (NaN without a fix)."""
    gps_vel_ned_mps: np.ndarray
    gps_eph_m: np.ndarray
    gps_3d: np.ndarray
    baro_fresh: np.ndarray
    baro_alt_m: np.ndarray
    air_density_kgpm3: np.ndarray
    """From the barometer's pressure and temperature."""
    mag_fresh: np.ndarray
    mag_body_gauss: np.ndarray
    declination_rad: np.ndarray
    airspeed_fresh: np.ndarray
    indicated_airspeed_mps: np.ndarray


def _skew(v: np.ndarray) -> np.ndarray:
    n = len(v)
    s = np.zeros((n, 3, 3))
    s[:, 0, 1], s[:, 0, 2] = -v[:, 2], v[:, 1]
    s[:, 1, 0], s[:, 1, 2] = v[:, 2], -v[:, 0]
    s[:, 2, 0], s[:, 2, 1] = -v[:, 1], v[:, 0]
    return s


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bw, bx, by, bz = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    angle = np.sqrt((v * v).sum(axis=1))
    half = 0.5 * angle
    scale = np.where(angle > 1e-9, np.sin(half) / np.maximum(angle, 1e-12), 0.5)
    return np.concatenate([np.cos(half)[:, None], v * scale[:, None]], axis=1)


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """(n, 3, 3) body → NED rotation of unit quaternions ``q`` (wxyz)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((len(q), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def euler_from_matrix(r: np.ndarray) -> np.ndarray:
    """(n, 3) roll, pitch, yaw (3-2-1) of rotation matrices ``r``."""
    return np.stack(
        [
            np.arctan2(r[:, 2, 1], r[:, 2, 2]),
            -np.arcsin(np.clip(r[:, 2, 0], -1.0, 1.0)),
            np.arctan2(r[:, 1, 0], r[:, 0, 0]),
        ],
        axis=1,
    )


def quat_from_euler(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )


def mag_heading_rad(mag_body: np.ndarray, roll: np.ndarray, pitch: np.ndarray, declination: np.ndarray) -> np.ndarray:
    """True heading from a body-frame field, levelled with ``roll``/``pitch``, plus the declination."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    bx, by, bz = mag_body[:, 0], mag_body[:, 1], mag_body[:, 2]
    lx = cp * bx + sp * sr * by + sp * cr * bz
    ly = cr * by - sr * bz
    return declination - np.arctan2(ly, lx)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class NavigationEkf:
    """The filter of ``count`` vehicles in ``frame``; ``gps_delay_s`` per vehicle; wind states if ``wind``."""

    def __init__(
        self,
        frame: LocalFrame,
        count: int,
        gps_delay_s: np.ndarray,
        period_s: float,
        wind: bool = False,
        tuning: EkfTuning = EkfTuning(),
    ):
        self.frame = frame
        self.count = n = count
        self.wind = wind
        self.dim = 17 if wind else 15
        self.tuning = tuning
        self.period_s = period_s
        self.gps_delay_s = np.asarray(gps_delay_s, dtype=float)
        if np.any(self.gps_delay_s > BUFFER_S):
            raise ValueError(f"GPS latency above {BUFFER_S} s cannot be compensated by the delayed-state buffer")
        self.p = np.zeros((n, 3))
        self.v = np.zeros((n, 3))
        self.q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.ba = np.zeros((n, 3))
        self.bg = np.zeros((n, 3))
        self.w = np.zeros((n, 2))
        self.cov = np.tile(np.eye(self.dim), (n, 1, 1))
        self.baro_offset_m = np.zeros(n)
        self.aligned = np.zeros(n, dtype=bool)
        self.aligned_s = np.full(n, math.inf)
        self.last_gps_s = np.full(n, -math.inf)
        self.rates = np.zeros((n, 3))
        self.force_lp = np.zeros((n, 3))
        """Low-passed specific force (body, m/s²) for the tilt alignment."""
        self.force_lp_s = np.zeros(n)
        self.time_s = 0.0
        self._eye = np.eye(self.dim)
        self._diag = np.arange(self.dim)
        self._f = np.tile(self._eye, (n, 1, 1))
        """The state transition's buffer: the identity, and the blocks :meth:`_predict` writes every step
        (the rest never changes; a fresh identity stack a step cost more than the product it feeds)."""
        depth = int(math.ceil(BUFFER_S / period_s)) + 2
        self._buf_p = np.zeros((depth, n, 3))
        self._buf_v = np.zeros((depth, n, 3))
        self._buf_t = np.full(depth, -math.inf)
        self._head = 0
        lat0 = math.radians(frame.lat_deg)
        self._earth_rate_ned = np.array([math.cos(lat0), 0.0, -math.sin(lat0)]) * EARTH_RATE_RADPS
        t = tuning
        q = np.zeros(self.dim)
        q[V] = t.accel_noise_mps2_per_sqrt_hz**2
        q[TH] = t.gyro_noise_radps_per_sqrt_hz**2
        q[BA] = t.accel_bias_walk_mps3_per_sqrt_hz**2
        q[BG] = t.gyro_bias_walk_radps2_per_sqrt_hz**2
        if wind:
            q[W] = t.wind_walk_mps_per_sqrt_s**2
        q[P] = 1e-6
        self._q_density = q

    # -- what the autopilot reads
    @property
    def converged(self) -> np.ndarray:
        d = np.diagonal(self.cov, axis1=1, axis2=2)
        return (
            self.aligned
            & (self.time_s - self.aligned_s >= CONVERGE_S)
            & self.pos_valid
            & (np.sqrt(d[:, 0] + d[:, 1]) < MAX_POS_STD_M)
            & (np.sqrt(d[:, 6] + d[:, 7]) < MAX_TILT_STD_RAD)
            & (np.sqrt(d[:, 8]) < MAX_YAW_STD_RAD)
        )

    @property
    def pos_valid(self) -> np.ndarray:
        return self.aligned & (self.time_s - self.last_gps_s <= NOAID_TIMEOUT_S)

    def euler(self) -> np.ndarray:
        return euler_from_matrix(rotation_matrix(self.q))

    def altitude_amsl_m(self) -> np.ndarray:
        p = self.p
        return self.frame.alt_m - p[:, 2] + (p[:, 0] ** 2 + p[:, 1] ** 2) / (2 * EARTH_RADIUS_M)

    def _down_of_altitude(self, alt_m: np.ndarray) -> np.ndarray:
        p = self.p
        return self.frame.alt_m - alt_m + (p[:, 0] ** 2 + p[:, 1] ** 2) / (2 * EARTH_RADIUS_M)

    # -- one filter step
    def step(self, time_s: float, dt_s: float, imu: ImuDelta, aid: AidingInputs) -> None:
        self.time_s = time_s
        if dt_s > 0:
            self._predict(dt_s, imu)
            f = imu.dvel_mps / dt_s
            alpha = min(1.0, dt_s / ALIGN_FILTER_S)
            first = (self.force_lp_s == 0)[:, None]
            lp = np.where(first, f, self.force_lp + alpha * (f - self.force_lp))
            self.force_lp = np.where(imu.valid[:, None], lp, self.force_lp)
            self.force_lp_s = np.where(imu.valid, self.force_lp_s + dt_s, 0.0)
        self._align(imu, aid, dt_s)
        self._push_buffer(time_s)
        if self.aligned.any():
            self._fuse(aid)

    def _predict(self, dt: float, imu: ImuDelta) -> None:
        r = rotation_matrix(self.q)
        earth_body = np.einsum("nji,j->ni", r, self._earth_rate_ned)
        dth = imu.dtheta_rad - (self.bg + earth_body) * dt
        dv = imu.dvel_mps - self.ba * dt
        dv = dv + 0.5 * np.cross(dth, dv)
        dv_ned = np.einsum("nij,nj->ni", r, dv)
        ok = (imu.valid & self.aligned)[:, None]
        v_new = self.v + dv_ned
        v_new[:, 2] += G_MPS2 * dt
        self.p = np.where(ok, self.p + 0.5 * (self.v + v_new) * dt, self.p)
        self.v = np.where(ok, v_new, self.v)
        q = quat_multiply(self.q, quat_from_rotvec(dth))
        q /= np.sqrt((q * q).sum(axis=1))[:, None]
        self.q = np.where(ok, q, self.q)
        self.rates = np.where(imu.valid[:, None], imu.gyro_radps - self.bg, self.rates)
        f = self._f
        f[:, 0, 3] = f[:, 1, 4] = f[:, 2, 5] = dt
        f[:, V, TH] = -_skew(dv_ned)
        f[:, V, BA] = f[:, TH, BG] = -r * dt
        cov = f @ self.cov @ f.transpose(0, 2, 1)
        idx = self._diag
        cov[:, idx, idx] += self._q_density * dt
        cov = 0.5 * (cov + cov.transpose(0, 2, 1))
        self.cov = cov if self.aligned.all() else np.where(self.aligned[:, None, None], cov, self.cov)

    def _align(self, imu: ImuDelta, aid: AidingInputs, dt: float) -> None:
        g_err = np.abs(np.sqrt((self.force_lp * self.force_lp).sum(axis=1)) / G_MPS2 - 1.0)
        ready = (
            ~self.aligned
            & aid.gps_fresh
            & aid.gps_3d
            & imu.valid
            & aid.mag_fresh
            & aid.baro_fresh
            & np.isfinite(aid.gps_ned_m).all(axis=1)
            & (self.force_lp_s >= ALIGN_FILTER_S)
            & (g_err < ALIGN_G_TOLERANCE)
        )
        if dt <= 0 or not ready.any():
            return
        rows = np.nonzero(ready)[0]
        f = self.force_lp[rows]
        roll = np.arctan2(-f[:, 1], -f[:, 2])
        pitch = np.arctan2(f[:, 0], np.hypot(f[:, 1], f[:, 2]))
        yaw = mag_heading_rad(aid.mag_body_gauss[rows], roll, pitch, aid.declination_rad[rows])
        self.q[rows] = quat_from_euler(roll, pitch, yaw)
        age = self.time_s - (aid.gps_time_s[rows] - self.gps_delay_s[rows])
        self.v[rows] = aid.gps_vel_ned_mps[rows]
        self.p[rows] = aid.gps_ned_m[rows] + aid.gps_vel_ned_mps[rows] * age[:, None]
        self.ba[rows] = 0.0
        self.bg[rows] = 0.0
        self.w[rows] = 0.0
        alt = self.altitude_amsl_m()[rows]
        self.baro_offset_m[rows] = aid.baro_alt_m[rows] - alt
        eph = np.maximum(aid.gps_eph_m[rows], self.tuning.gps_pos_min_m)
        self._aligned(rows, eph, self.time_s)

    def _aligned(self, rows: np.ndarray, eph_m: np.ndarray, aligned_s: float) -> None:
        """Mark ``rows`` aligned at ``aligned_s`` with the alignment's covariance (``eph_m``: horizontal std)."""
        p0 = np.zeros(self.dim)
        p0[V] = 0.5**2
        p0[TH] = (math.radians(2.0) ** 2, math.radians(2.0) ** 2, math.radians(10.0) ** 2)
        p0[BA] = 0.2**2
        p0[BG] = math.radians(0.5) ** 2
        if self.wind:
            p0[W] = 3.0**2
        cov = np.zeros((len(rows), self.dim, self.dim))
        diag = np.tile(p0, (len(rows), 1))
        diag[:, 0] = diag[:, 1] = eph_m**2
        diag[:, 2] = 1.0
        cov[:, np.arange(self.dim), np.arange(self.dim)] = diag
        self.cov[rows] = cov
        self.aligned[rows] = True
        self.aligned_s[rows] = aligned_s
        self.last_gps_s[rows] = self.time_s
        self._buf_p[:, rows] = self.p[rows]
        self._buf_v[:, rows] = self.v[rows]

    def align_at(
        self,
        rows: np.ndarray,
        pos_ned_m: np.ndarray,
        vel_ned_mps: np.ndarray,
        euler_rad: np.ndarray,
        baro_offset_m: np.ndarray,
        wind_ne_mps: np.ndarray,
        time_s: float,
    ) -> None:
        """Align ``rows`` on a given state at ``time_s``, converged at once: a restarted shard's nodes take up
        their flight where the last snapshot had them (``sim/restore.py``). Biases start at zero (they are not
        in the snapshot); the covariance is the alignment's."""
        rows = np.asarray(rows, dtype=np.intp)
        self.time_s = time_s
        self.p[rows] = pos_ned_m
        self.v[rows] = vel_ned_mps
        e = np.asarray(euler_rad, dtype=float).reshape(-1, 3)
        self.q[rows] = quat_from_euler(e[:, 0], e[:, 1], e[:, 2])
        self.ba[rows] = self.bg[rows] = 0.0
        self.w[rows] = wind_ne_mps if self.wind else 0.0
        self.rates[rows] = 0.0
        self.baro_offset_m[rows] = baro_offset_m
        self.force_lp_s[rows] = 0.0
        self._aligned(rows, np.full(len(rows), self.tuning.gps_pos_min_m), time_s - CONVERGE_S)

    def _push_buffer(self, time_s: float) -> None:
        self._head = (self._head + 1) % len(self._buf_t)
        self._buf_p[self._head] = self.p
        self._buf_v[self._head] = self.v
        self._buf_t[self._head] = time_s

    def _delayed(self, measured_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Buffered position and velocity at each row's measurement time (the nearest step)."""
        steps = np.clip(np.rint((self.time_s - measured_s) / self.period_s), 0, len(self._buf_t) - 1)
        idx = (self._head - np.nan_to_num(steps).astype(np.intp)) % len(self._buf_t)
        rows = np.arange(self.count)
        return self._buf_p[idx, rows], self._buf_v[idx, rows]

    def _fuse(self, aid: AidingInputs) -> None:
        t = self.tuning
        n, dim = self.count, self.dim
        dx = np.zeros((n, dim))
        cov = self.cov  # updated in place, as the alignment does (the filter's own array: nobody else holds it)
        gps = aid.gps_fresh & aid.gps_3d & self.aligned
        if gps.any():
            gps &= np.isfinite(aid.gps_ned_m).all(axis=1)
        if gps.any():
            p_then, v_then = self._delayed(aid.gps_time_s - self.gps_delay_s)
            r_pos = np.maximum(np.nan_to_num(aid.gps_eph_m, nan=1e3), t.gps_pos_min_m) ** 2
            for axis in range(3):
                y = np.where(gps, aid.gps_vel_ned_mps[:, axis] - v_then[:, axis], 0.0)
                cov = self._fuse_state(cov, dx, 3 + axis, y, t.gps_vel_noise_mps**2, gps)
            for axis in range(2):
                y = np.where(gps, aid.gps_ned_m[:, axis] - p_then[:, axis], 0.0)
                cov = self._fuse_state(cov, dx, axis, y, r_pos, gps)
            self.last_gps_s = np.where(gps, self.time_s, self.last_gps_s)
        baro = aid.baro_fresh & self.aligned & np.isfinite(aid.baro_alt_m)
        if baro.any():
            z = self._down_of_altitude(aid.baro_alt_m - self.baro_offset_m)
            cov = self._fuse_state(cov, dx, 2, np.where(baro, z - self.p[:, 2], 0.0), t.baro_noise_m**2, baro)
        mag = aid.mag_fresh & self.aligned & np.isfinite(aid.mag_body_gauss).all(axis=1)
        if mag.any():
            r = rotation_matrix(self.q)
            e = euler_from_matrix(r)
            psi_m = mag_heading_rad(aid.mag_body_gauss, e[:, 0], e[:, 1], aid.declination_rad)
            d = np.maximum(r[:, 0, 0] ** 2 + r[:, 1, 0] ** 2, 1e-6)
            h = np.empty((n, 3))
            h[:, 0] = -r[:, 2, 0] * r[:, 0, 0] / d
            h[:, 1] = -r[:, 2, 0] * r[:, 1, 0] / d
            h[:, 2] = 1.0
            cov = self._fuse_row(
                cov, dx, TH, h, np.where(mag, _wrap(psi_m - e[:, 2]), 0.0), t.heading_noise_rad**2, mag
            )
        if self.wind:
            tas = aid.indicated_airspeed_mps * np.sqrt(1.225 / np.maximum(aid.air_density_kgpm3, 0.1))
            air = aid.airspeed_fresh & self.aligned & np.isfinite(tas) & (tas > t.airspeed_min_mps)
            if air.any():
                rel = self.v.copy()
                rel[:, :2] -= self.w
                speed = np.maximum(np.sqrt((rel * rel).sum(axis=1)), 1.0)
                h = np.zeros((n, dim))
                h[:, V] = rel / speed[:, None]
                h[:, W] = -rel[:, :2] / speed[:, None]
                cov = self._fuse_row(
                    cov, dx, slice(0, dim), h, np.where(air, tas - speed, 0.0), t.airspeed_noise_mps**2, air
                )
        self.cov = cov
        self._inject(dx)

    @staticmethod
    def _fuse_state(cov, dx, i: int, y, r, mask):
        """Sequential scalar update of a direct state measurement (H = e_i); ``dx`` accumulates, ``cov`` is
        updated in place (and returned)."""
        ph = cov[:, :, i]
        s = ph[:, i] + r
        k = ph / s[:, None]
        k[~mask] = 0.0
        resid = y - dx[:, i]
        dx += k * resid[:, None]
        cov -= k[:, :, None] * ph[:, None, :]
        return cov

    @staticmethod
    def _fuse_row(cov, dx, cols: slice, h, y, r, mask):
        """Sequential scalar update with ``H`` nonzero on the states ``cols`` only (``h``: those entries);
        ``cov`` is updated in place (and returned)."""
        ph = (cov[:, :, cols] @ h[:, :, None])[:, :, 0]
        s = (h * ph[:, cols]).sum(axis=1) + r
        k = ph / s[:, None]
        k[~mask] = 0.0
        resid = y - (h * dx[:, cols]).sum(axis=1)
        dx += k * resid[:, None]
        cov -= k[:, :, None] * ph[:, None, :]
        return cov

    def _inject(self, dx: np.ndarray) -> None:
        self.p = self.p + dx[:, P]
        self.v = self.v + dx[:, V]
        q = quat_multiply(quat_from_rotvec(dx[:, TH]), self.q)
        self.q = q / np.sqrt((q * q).sum(axis=1))[:, None]
        self.ba = np.clip(self.ba + dx[:, BA], -1.0, 1.0)
        self.bg = np.clip(self.bg + dx[:, BG], -0.1, 0.1)
        if self.wind:
            self.w = self.w + dx[:, W]
        # the buffered past moves with the correction (the next delayed innovation must not count it again)
        self._buf_p += dx[None, :, P]
        self._buf_v += dx[None, :, V]
