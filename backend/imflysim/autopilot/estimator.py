"""The state estimate the autopilot flies on, behind one interface.

:class:`Estimate` is columnar (one row per vehicle of a group) in the autopilot's
local NED frame: :class:`imflysim.frames.LocalFrame` about the group's reference.
:class:`EkfEstimator` (the default, scenario ``estimator: ekf``) fuses the node's
sensors (:class:`SensorInputs`, assembled by the shard from its sensor models) in
:class:`~imflysim.autopilot.ekf.NavigationEkf`; :class:`TruthEstimator` (``estimator:
truth``) derives it from the sampled simulation state (ground truth). Both read the
terrain height under the vehicle, its ground contact and its actuator positions from
the state rows (the autopilot knows its terrain map, its land detector's contact and
its own outputs).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, fields
from typing import Protocol

import numpy as np

from imflysim.autopilot.ekf import NavigationEkf
from imflysim.autopilot.estimate_kernel import ELLIPSOID_CONSTANTS, ekf_estimate, fixes_ned, truth_estimate
from imflysim.frames import LocalFrame
from imflysim.physics.fdm import FIELD_INDEX

_F = FIELD_INDEX
_ALT, _AGL = _F["alt_amsl_m"], _F["alt_agl_m"]


@dataclass
class Estimate:
    time_s: float
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    pos: np.ndarray
    """(n, 3) NED metres in the group's frame (``LocalFrame`` about the reference)."""
    vel: np.ndarray
    """(n, 3) NED m/s."""
    euler: np.ndarray
    """(n, 3) roll, pitch, yaw rad."""
    rates: np.ndarray
    """(n, 3) body rates p, q, r rad/s."""
    airspeed: np.ndarray
    agl: np.ndarray
    on_ground: np.ndarray
    controls: np.ndarray
    """(n, 4) actuator positions as the snapshot reports them (for the battery model)."""
    valid: np.ndarray
    """(n,) bool: the estimate has converged (the arming check: PX4's preflight estimator checks)."""
    pos_valid: np.ndarray
    """(n,) bool: the horizontal position is usable (false after EKF2_NOAID_TOUT without GPS)."""
    initialised: np.ndarray
    """(n,) bool: the estimator has aligned (there is a position at all: the vehicle can set home)."""
    pos_h_std_m: np.ndarray
    """(n,) 1σ horizontal position uncertainty (the EKF's covariance after this step; 0 for ground truth)."""
    pos_v_std_m: np.ndarray
    """(n,) 1σ vertical position uncertainty (likewise)."""


class EstimatorKind(enum.StrEnum):
    """What a node group's autopilot flies on (scenario ``groups[i].estimator``)."""

    EKF = "ekf"
    TRUTH = "truth"


@dataclass(frozen=True)
class SensorInputs:
    """One outer step's sensor data for the estimator, one row per vehicle (SI, body FRD / NED).

    The IMU part is integrated over the step (``imu_dt_s``); the rest is each sensor's latest
    sample, ``*_fresh`` where it is new this step. Rows without a sensor are never fresh."""

    imu_dtheta_rad: np.ndarray
    imu_dvel_mps: np.ndarray
    imu_gyro_radps: np.ndarray
    imu_valid: np.ndarray
    imu_dt_s: float
    gps_fresh: np.ndarray
    gps_time_s: np.ndarray
    gps_lla: np.ndarray
    """(n, 3) latitude, longitude (deg), altitude AMSL (m) of the fix (NaN: none)."""
    gps_vel_ned_mps: np.ndarray
    gps_eph_m: np.ndarray
    gps_3d: np.ndarray
    baro_fresh: np.ndarray
    baro_alt_m: np.ndarray
    air_density_kgpm3: np.ndarray
    mag_fresh: np.ndarray
    mag_body_gauss: np.ndarray
    declination_rad: np.ndarray
    airspeed_fresh: np.ndarray
    indicated_airspeed_mps: np.ndarray

    def take(self, rows: np.ndarray) -> SensorInputs:
        """These inputs for ``rows`` only (a group of the shard)."""
        return SensorInputs(
            **{
                f.name: (getattr(self, f.name) if f.name == "imu_dt_s" else getattr(self, f.name)[rows])
                for f in fields(self)
            }
        )


class Estimator(Protocol):
    def estimate(self, states: np.ndarray, time_s: float, inputs: SensorInputs | None = None) -> Estimate:
        """``states`` are SI state rows (``STATE_FIELDS`` columns) of the group's vehicles; ``inputs``
        their sensors' data for this step (``None``: no sensors)."""
        ...


class TruthEstimator:
    """Ground truth from the simulated state, projected into the local frame (one compiled call:
    ``estimate_kernel.truth_estimate``)."""

    def __init__(self, frame: LocalFrame):
        self.frame = frame
        self._ecef0 = np.array(frame.ecef_origin_m)
        self._rows = np.array(frame.ecef_to_ned_rows)

    def estimate(self, states: np.ndarray, time_s: float, inputs: SensorInputs | None = None) -> Estimate:
        """``states``: the group's own rows (C-contiguous float64, as ``Group.gather`` copies them)."""
        scalars, vectors, flags = truth_estimate(
            states, _F["lat_deg"], _F["lon_deg"], _F["alt_amsl_m"], _F["vel_n_mps"], _F["roll_rad"], _F["p_radps"],
            _F["airspeed_mps"], _F["alt_agl_m"], self._ecef0, self._rows,
        )  # fmt: skip
        return _estimate(time_s, scalars, vectors, flags, states, states[:, _F["on_ground"]] > 0.5)


def _estimate(time_s: float, scalars, vectors, flags, states: np.ndarray, on_ground: np.ndarray) -> Estimate:
    """The :class:`Estimate` whose columns are the rows of an estimate kernel's blocks (``estimate_kernel.SCALARS``,
    ``VECTORS``, ``FLAGS``); the actuators from the state rows."""
    return Estimate(
        time_s,
        scalars[0],
        scalars[1],
        scalars[2],
        vectors[0],
        vectors[1],
        vectors[2],
        vectors[3],
        scalars[3],
        scalars[4],
        on_ground,
        states[:, _F["ctrl0"] : _F["ctrl3"] + 1],
        flags[0],
        flags[1],
        flags[2],
        scalars[5],
        scalars[6],
    )  # (the order of Estimate's fields)


class EkfEstimator:
    """The EKF on the group's sensors; rows flagged ``use_truth`` (``estimator: truth``) get ground truth.

    ``gps_delay_s`` per vehicle is the receiver latency the filter compensates (PX4's EKF2_GPS_DELAY,
    set to the group's GPS ``latency_s``); ``wind`` adds wind states (fixed wings, with airspeed)."""

    def __init__(self, frame: LocalFrame, gps_delay_s, period_s: float, use_truth, wind: bool = False):
        self.frame = frame
        self.use_truth = np.asarray(use_truth, dtype=bool)
        self.truth = TruthEstimator(frame)
        self.ekf = NavigationEkf(frame, len(self.use_truth), np.asarray(gps_delay_s, dtype=float), period_s, wind=wind)
        self.airspeed_mps = np.zeros(len(self.use_truth))
        self.terrain_datum_m = np.zeros(len(self.use_truth))
        """How far the estimate's altitude datum sits above the terrain map's: taken when a vehicle aligns on
        its gear (its estimated ground is its own height less the gear's, as PX4 initialises its terrain
        estimate on the ground), so AGL, home and landing agree with the estimated altitude."""
        self._ecef0 = np.array(frame.ecef_origin_m)
        self._rows = np.array(frame.ecef_to_ned_rows)
        """The frame's origin in ECEF and its ECEF → NED rotation, as the estimate's kernel takes them."""
        self._no_air = np.zeros(len(self.use_truth), dtype=bool)
        self.some_truth, self.all_truth = bool(self.use_truth.any()), bool(self.use_truth.all())
        """Whether some (every) row flies on truth (fixed for the group's life)."""

    def estimate(self, states: np.ndarray, time_s: float, inputs: SensorInputs | None = None) -> Estimate:
        """The EKF's estimate after its step on ``inputs`` (``states``: the group's own rows, C-contiguous float64,
        as ``Group.gather`` copies them; the inputs' arrays as ``sim/sensing.py`` makes them)."""
        truth = self.truth.estimate(states, time_s) if self.some_truth else None
        if truth is not None and self.all_truth:
            return truth
        ekf = self.ekf
        # what the autopilot reads from the state rows whatever it flies on (the projection of the true
        # position is made only when some row flies on truth)
        on_ground = states[:, _F["on_ground"]] > 0.5
        if inputs is not None:
            # the fix in the filter's frame (projected only when there is a new one)
            gps_ned = fixes_ned(inputs.gps_lla, inputs.gps_fresh, self._ecef0, self._rows)
            ekf.step_sensors(time_s, inputs, gps_ned, on_ground)
            airspeed_fresh, ias = inputs.airspeed_fresh, inputs.indicated_airspeed_mps
        else:
            ekf.refresh(time_s)
            airspeed_fresh, ias = self._no_air, self.airspeed_mps
        scalars, vectors, flags = ekf_estimate(
            time_s, self.frame.alt_m, self._ecef0, self._rows, ELLIPSOID_CONSTANTS, states, _ALT, _AGL, on_ground,
            inputs is not None, airspeed_fresh, ias, ekf.p, ekf.v, ekf.euler, ekf.rates, ekf.aligned, ekf.aligned_s,
            ekf.converged, ekf.pos_valid, ekf.cov, self.use_truth, self.airspeed_mps, self.terrain_datum_m,
        )  # fmt: skip
        est = _estimate(time_s, scalars, vectors, flags, states, on_ground)
        if truth is not None:
            m = self.use_truth
            for name in ("lat_deg", "lon_deg", "alt_amsl_m", "airspeed", "agl", "valid", "pos_valid", "initialised"):
                getattr(est, name)[m] = getattr(truth, name)[m]
            for name in ("pos", "vel", "euler", "rates"):
                getattr(est, name)[m] = getattr(truth, name)[m]
        return est
