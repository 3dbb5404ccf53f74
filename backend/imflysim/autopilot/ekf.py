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
- **On the ground without GPS** (none fused for :data:`GPS_AIDING_TIMEOUT_S`, the land detector's ground
  contact given with each step) the filter has no horizontal aiding and its velocity would walk off on the
  accelerometer's residual bias; as PX4's EKF2 does there, it fuses every :data:`GROUND_CONSTRAINT_PERIOD_S`
  a *fake position* at the estimate it had when the aiding stopped (``controlFakePosFusion``: 0.01 m at rest,
  0.5 m while it moves on the ground) and, at rest (on the ground with its rates under
  :data:`AT_REST_RATE_RADPS` for :data:`AT_REST_S`), *zero velocity* (``controlZeroVelocityUpdate``, 0.2 m/s).
  In the air nothing of this is fused (PX4's in-air fake position at ``EKF2_NOAID_NOISE`` is not modelled:
  the position-loss failsafe flies on the dead-reckoned estimate). The horizontal position stays invalid.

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
This class holds the filter's state and its constants; the step itself is one compiled
kernel over all rows, :func:`~imflysim.autopilot.ekf_kernel.ekf_step` (the only
implementation of the equations above).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from imflysim.autopilot import ekf_kernel
from imflysim.autopilot.ekf_kernel import EARTH_RADIUS_M, ekf_status, ekf_step
from imflysim.frames import LocalFrame, euler_to_quat
from imflysim.schema.sensors import EKF_MAX_GPS_LATENCY_S

if TYPE_CHECKING:
    from imflysim.autopilot.estimator import SensorInputs

EARTH_RATE_RADPS = 7.2921159e-5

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
GPS_AIDING_TIMEOUT_S = 1.0
"""Without a GPS fusion this long the filter has no horizontal aiding (PX4 stops GNSS fusion when no sample
came for 2 × GNSS_MAX_INTERVAL, 2 × 0.5 s) and, on the ground, fuses the fake position and zero velocity."""
AT_REST_RATE_RADPS = 0.05
"""On the ground and turning slower than this (the step's mean gyro rate) is at rest (PX4's vehicle_at_rest
test: 0.05 rad/s × EKF2_MOVE_TEST 1)."""
AT_REST_S = 1.0
"""At rest once that has held this long (PX4: no motion detected for 1 s)."""
GROUND_CONSTRAINT_PERIOD_S = 0.2
"""PX4 fuses the fake position and zero velocity at most every 200 ms."""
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
    fake_pos_at_rest_m: float = 0.01
    """PX4's fake-position noise on the ground at rest."""
    fake_pos_on_ground_m: float = 0.5
    """PX4's fake-position noise on the ground while moving."""
    zero_velocity_noise_mps: float = 0.2
    """PX4's zero-velocity update noise (once tilt-aligned)."""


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


def tuning_vector(tuning: EkfTuning) -> np.ndarray:
    """The measurement noise of ``tuning`` in :mod:`~imflysim.autopilot.ekf_kernel`'s ``T_*`` slot order."""
    out = np.empty(ekf_kernel.TUNING_SLOTS)
    out[ekf_kernel.T_GPS_POS_MIN] = tuning.gps_pos_min_m
    out[ekf_kernel.T_GPS_VEL_NOISE] = tuning.gps_vel_noise_mps
    out[ekf_kernel.T_BARO_NOISE] = tuning.baro_noise_m
    out[ekf_kernel.T_HEADING_NOISE] = tuning.heading_noise_rad
    out[ekf_kernel.T_AIRSPEED_NOISE] = tuning.airspeed_noise_mps
    out[ekf_kernel.T_AIRSPEED_MIN] = tuning.airspeed_min_mps
    out[ekf_kernel.T_FAKE_POS_AT_REST] = tuning.fake_pos_at_rest_m
    out[ekf_kernel.T_FAKE_POS_ON_GROUND] = tuning.fake_pos_on_ground_m
    out[ekf_kernel.T_ZERO_VEL_NOISE] = tuning.zero_velocity_noise_mps
    return out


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
        self.euler = np.zeros((n, 3))
        """(n, 3) roll, pitch, yaw (rad, 3-2-1) of the attitude estimate."""
        self.converged = np.zeros(n, dtype=bool)
        """The estimate may be flown on (gates arming: PX4's preflight estimator checks)."""
        self.pos_valid = np.zeros(n, dtype=bool)
        """The horizontal position is usable (GPS fused within :data:`NOAID_TIMEOUT_S`)."""
        self.rest_s = np.zeros(n)
        """How long each vehicle has been at rest (on the ground, not turning)."""
        self.fake_active = np.zeros(n, dtype=bool)
        """The fake position (on the ground without GPS) is being fused."""
        self.fake_anchor_ne = np.zeros((n, 2))
        """Where: the horizontal estimate when the ground constraint began."""
        self.last_fake_s = np.full(n, -math.inf)
        self._in_the_air = np.zeros(n, dtype=bool)
        """The ground contact of a step given none: every row in the air (the kernel only reads it; writable, as the
        land detector's contact is: one compiled specialisation)."""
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
        self._tuning = tuning_vector(tuning)
        self._limits = np.array(
            [ALIGN_FILTER_S, ALIGN_G_TOLERANCE, CONVERGE_S, MAX_POS_STD_M, MAX_TILT_STD_RAD, MAX_YAW_STD_RAD,
             NOAID_TIMEOUT_S, GPS_AIDING_TIMEOUT_S, AT_REST_RATE_RADPS, AT_REST_S, GROUND_CONSTRAINT_PERIOD_S]
        )  # fmt: skip
        """The alignment and convergence constants in :mod:`~imflysim.autopilot.ekf_kernel`'s ``L_*`` order."""
        self.refresh(0.0)

    # -- what the autopilot reads (written by the kernel at every step, or by :meth:`refresh`)
    def refresh(self, time_s: float) -> None:
        """Move the filter's clock to ``time_s`` without a step (no sensor data): its status at that time."""
        self.time_s = time_s
        ekf_status(
            time_s, self.q, self.cov, self.aligned, self.aligned_s, self.last_gps_s, self._limits,
            self.euler, self.converged, self.pos_valid,
        )  # fmt: skip

    def altitude_amsl_m(self) -> np.ndarray:
        p = self.p
        return self.frame.alt_m - p[:, 2] + (p[:, 0] ** 2 + p[:, 1] ** 2) / (2 * EARTH_RADIUS_M)

    # -- one filter step
    def step(
        self, time_s: float, dt_s: float, imu: ImuDelta, aid: AidingInputs, on_ground: np.ndarray | None = None
    ) -> None:
        """Predict on ``imu`` over ``dt_s``, align the rows that can, fuse ``aid`` (the compiled kernel).
        ``on_ground``: the land detector's ground contact per row (``None``: every row in the air). The arrays may be
        of any layout and of types numpy converts (copied where they are not as the kernel takes them)."""
        f, b = _f64, _bool
        self._run(
            time_s, dt_s, f(imu.dtheta_rad), f(imu.dvel_mps), f(imu.gyro_radps), b(imu.valid),
            b(aid.gps_fresh), f(aid.gps_time_s), f(aid.gps_ned_m), f(aid.gps_vel_ned_mps), f(aid.gps_eph_m),
            b(aid.gps_3d), b(aid.baro_fresh), f(aid.baro_alt_m), f(aid.air_density_kgpm3), b(aid.mag_fresh),
            f(aid.mag_body_gauss), f(aid.declination_rad), b(aid.airspeed_fresh), f(aid.indicated_airspeed_mps),
            None if on_ground is None else b(on_ground),
        )  # fmt: skip

    def step_sensors(
        self, time_s: float, inputs: SensorInputs, gps_ned_m: np.ndarray, on_ground: np.ndarray | None = None
    ) -> None:
        """:meth:`step` on a group's :class:`~imflysim.autopilot.estimator.SensorInputs` as they come (its IMU
        over ``inputs.imu_dt_s``), the fixes already in the filter's frame (``gps_ned_m``): the same kernel call
        without the two input objects built per step (the estimator's path: docs/benchmarks.md §17). The arrays are
        passed as they are: C-contiguous, writable float64 and bool, as ``sim/sensing.py`` makes them (no conversion
        per step; another type or layout is a ``TypeError`` naming the input)."""
        self._run(
            time_s, inputs.imu_dt_s, inputs.imu_dtheta_rad, inputs.imu_dvel_mps, inputs.imu_gyro_radps,
            inputs.imu_valid, inputs.gps_fresh, inputs.gps_time_s, gps_ned_m, inputs.gps_vel_ned_mps,
            inputs.gps_eph_m, inputs.gps_3d, inputs.baro_fresh, inputs.baro_alt_m, inputs.air_density_kgpm3,
            inputs.mag_fresh, inputs.mag_body_gauss, inputs.declination_rad, inputs.airspeed_fresh,
            inputs.indicated_airspeed_mps, on_ground,
        )  # fmt: skip

    def _run(
        self, time_s: float, dt_s: float, dtheta: np.ndarray, dvel: np.ndarray, gyro: np.ndarray, imu_valid: np.ndarray,
        gps_fresh: np.ndarray, gps_time_s: np.ndarray, gps_ned: np.ndarray, gps_vel: np.ndarray, gps_eph: np.ndarray,
        gps_3d: np.ndarray, baro_fresh: np.ndarray, baro_alt: np.ndarray, air_density: np.ndarray,
        mag_fresh: np.ndarray, mag_body: np.ndarray, declination: np.ndarray, airspeed_fresh: np.ndarray,
        ias: np.ndarray, on_ground: np.ndarray | None,
    ) -> None:  # fmt: skip
        """The kernel call (:data:`~imflysim.autopilot.ekf_kernel.EKF_STEP_SIGNATURE`: the inputs C-contiguous and
        writable, float64 and bool)."""
        contact = self._in_the_air if on_ground is None else on_ground
        inputs = (
            dtheta, dvel, gyro, imu_valid, gps_fresh, gps_time_s, gps_ned, gps_vel, gps_eph, gps_3d, baro_fresh,
            baro_alt, air_density, mag_fresh, mag_body, declination, airspeed_fresh, ias, contact,
        )  # fmt: skip
        try:
            head = ekf_step(
                time_s, dt_s, self.period_s, self.frame.alt_m, self._earth_rate_ned, self._q_density, self._tuning,
                self._limits, self.gps_delay_s,
                self.p, self.v, self.q, self.ba, self.bg, self.w, self.cov, self.baro_offset_m, self.aligned,
                self.aligned_s, self.last_gps_s, self.rates, self.force_lp, self.force_lp_s,
                self._buf_p, self._buf_v, self._buf_t, self._head,
                self.rest_s, self.fake_active, self.fake_anchor_ne, self.last_fake_s,
                *inputs, self.euler, self.converged, self.pos_valid,
            )  # fmt: skip
        except TypeError:
            raise TypeError(f"NavigationEkf.step: {_not_as_taken(inputs)}") from None
        self.time_s = time_s
        self._head = head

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
        in the snapshot); the covariance is the kernel's alignment covariance at the smallest GPS deviation."""
        rows = np.asarray(rows, dtype=np.intp)
        self.p[rows] = pos_ned_m
        self.v[rows] = vel_ned_mps
        e = np.asarray(euler_rad, dtype=float).reshape(-1, 3)
        self.q[rows] = np.stack(euler_to_quat(e[:, 0], e[:, 1], e[:, 2]), axis=1)
        self.ba[rows] = 0.0
        self.bg[rows] = 0.0
        self.w[rows] = wind_ne_mps if self.wind else 0.0
        self.rates[rows] = 0.0
        self.baro_offset_m[rows] = baro_offset_m
        self.force_lp_s[rows] = 0.0
        self.rest_s[rows] = 0.0
        self.fake_active[rows] = False
        self.last_fake_s[rows] = -math.inf
        for k in rows:
            ekf_kernel.alignment_covariance(self.cov[k], self.tuning.gps_pos_min_m, self.wind)
        self.aligned[rows] = True
        self.aligned_s[rows] = time_s - CONVERGE_S
        self.last_gps_s[rows] = time_s
        self._buf_p[:, rows] = self.p[rows]
        self._buf_v[:, rows] = self.v[rows]
        self.refresh(time_s)


def _f64(a: np.ndarray) -> np.ndarray:
    """``a`` as the kernel takes it: C-contiguous, writable float64 (no copy when it already is)."""
    return np.require(a, np.float64, ("C", "W"))


def _bool(a: np.ndarray) -> np.ndarray:
    return np.require(a, np.bool_, ("C", "W"))


_INPUT_NAMES = (
    "imu_dtheta_rad", "imu_dvel_mps", "imu_gyro_radps", "imu_valid", "gps_fresh", "gps_time_s", "gps_ned_m",
    "gps_vel_ned_mps", "gps_eph_m", "gps_3d", "baro_fresh", "baro_alt_m", "air_density_kgpm3", "mag_fresh",
    "mag_body_gauss", "declination_rad", "airspeed_fresh", "indicated_airspeed_mps", "on_ground",
)  # fmt: skip
_INPUT_KINDS: tuple[type, ...] = (
    (np.float64,) * 3 + (np.bool_, np.bool_) + (np.float64,) * 4 + (np.bool_, np.bool_) + (np.float64,) * 2
    + (np.bool_, np.float64, np.float64, np.bool_, np.float64, np.bool_)
)  # fmt: skip


def _not_as_taken(inputs: tuple) -> str:
    """Which of the kernel's inputs (:data:`_INPUT_NAMES`' order) is not a C-contiguous writable array of its type."""
    for name, kind, a in zip(_INPUT_NAMES, _INPUT_KINDS, inputs):
        if not isinstance(a, np.ndarray) or a.dtype != kind or not a.flags.c_contiguous or not a.flags.writeable:
            what = type(a).__name__ if not isinstance(a, np.ndarray) else f"{a.dtype} {a.shape} {a.flags}"
            return f"input {name} must be a C-contiguous writable {np.dtype(kind)} array, not {what}".replace("\n", " ")
    return "an input's shape does not match the filter's rows"
