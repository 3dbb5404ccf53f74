"""The GPS receiver model (u-blox M8/M9 class), for a group of vehicles.

At each measurement epoch (``rate_hz``) the receiver takes the true position and
velocity and adds its errors: horizontal (north, east) and vertical first-order
Gauss–Markov position errors (``sigma``, time constant: low-pass filtered white noise)
and white velocity noise. The fix then waits ``latency_s`` in a delay line before it
is delivered, so what comes out at ``t`` is the state at ``t − latency``. Messages are
lost in bursts through a Gilbert–Elliott channel per vehicle; inside an outage zone
(``zones.py``) the receiver has no fix (fix type 0, no position, no satellites).
``eph_m``/``epv_m`` are the 1σ errors of the model (per horizontal axis, as PX4's EKF2
reads ``eph``) and HDOP/VDOP are those over the user equivalent range error.

Failures: ``stop`` delivers nothing, ``freeze`` repeats the last delivered fix,
``bias_step`` shifts the position (north/east/down metres), ``noise_burst`` multiplies
the position and velocity errors and the reported accuracy.

Cost (bench/sensor_models.py, 100 vehicles, this machine): see docs/sensors.md.
"""

from __future__ import annotations

import collections
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.frames import WGS84_A_M, WGS84_E2
from imflysim.schema.sensors import GpsOutageZone, GpsSpec, SensorName
from imflysim.sensors.base import PeriodicSensor, nan_rows, read_only, row_value
from imflysim.sensors.kernels import gps_measurement
from imflysim.sensors.truth import GroundTruth
from imflysim.sensors.zones import OutageZones

_EPS_S = 1e-9
_DEG_PER_RAD = 180.0 / math.pi
"""``np.degrees``' factor (numpy multiplies by ``180 / π`` in double precision)."""
_NONE, _NONE_3 = np.zeros(0), np.zeros((0, 3))
"""No failure channel's factor and bias (:func:`~imflysim.sensors.kernels.gps_measurement`)."""


class GpsFixType(enum.IntEnum):
    """Fix types as u-blox and PX4's ``sensor_gps`` number them."""

    NO_FIX = 0
    FIX_2D = 2
    FIX_3D = 3


@dataclass(frozen=True)
class GpsSample:
    """The latest delivered fix of each vehicle (NaN position and accuracy without a fix)."""

    time_s: np.ndarray
    """When each row's fix was delivered (NaN: none yet)."""
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    vel_ned_mps: np.ndarray
    fix_type: np.ndarray
    satellites: np.ndarray
    eph_m: np.ndarray
    epv_m: np.ndarray
    hdop: np.ndarray
    vdop: np.ndarray
    fresh: np.ndarray
    """Rows delivered when this sample was made (a step with nothing new returns the same object)."""

    def row(self, i: int) -> dict:
        return {
            k: row_value(getattr(self, k)[i])
            for k in (
                "time_s",
                "lat_deg",
                "lon_deg",
                "alt_amsl_m",
                "vel_ned_mps",
                "fix_type",
                "satellites",
                "eph_m",
                "epv_m",
                "hdop",
                "vdop",
            )
        }


FIX_3D_CODE = int(GpsFixType.FIX_3D)
"""The 3D fix's code as a plain int (numpy converts an enum member through Python's number protocol: ≈ 6× slower)."""


@dataclass(frozen=True)
class _Fix:
    """A measured fix waiting in the delay line."""

    deliver_s: float
    values: dict[str, np.ndarray]
    delivered: np.ndarray
    """Rows whose message the channel does not lose."""


_FIELDS = (
    "lat_deg",
    "lon_deg",
    "alt_amsl_m",
    "vel_ned_mps",
    "fix_type",
    "satellites",
    "eph_m",
    "epv_m",
    "hdop",
    "vdop",
)


class GpsModel(PeriodicSensor):
    """GPS receivers of ``len(node_seeds)`` vehicles; :meth:`step` with every physics (or
    snapshot) step's ground truth, at least as often as ``rate_hz``."""

    def __init__(
        self,
        spec: GpsSpec,
        node_seeds: Sequence[int],
        zones: Sequence[GpsOutageZone] = (),
        origin: tuple[float, float, float] | None = None,
    ):
        super().__init__(node_seeds, spec.rate_hz, (SensorName.GPS,), "gps", 6, 2)
        if zones and origin is None:
            raise ValueError("GPS outage zones need the scenario origin")
        self.spec = spec
        self.zones = OutageZones(zones, origin) if zones and origin is not None else None
        n = self.count
        normal, start_uniform = self.noise.initial(3, 1)
        self.error_ned_m = normal * np.array([spec.horizontal_sigma_m, spec.horizontal_sigma_m, spec.vertical_sigma_m])
        """The Gauss–Markov position errors (started in their stationary distribution)."""
        self._sigma = np.array([spec.horizontal_sigma_m, spec.horizontal_sigma_m, spec.vertical_sigma_m])
        self._tau = np.array(
            [spec.horizontal_time_constant_s, spec.horizontal_time_constant_s, spec.vertical_time_constant_s]
        )
        loss = spec.loss
        self._p_good_to_bad = loss.good_to_bad_probability
        self._p_bad_to_good = loss.bad_to_good_probability
        self._loss_in = (loss.loss_in_good, loss.loss_in_bad)
        self.channel_bad = start_uniform[:, 0] < loss.bad_fraction
        """Gilbert–Elliott state of each vehicle's channel (started stationary)."""
        self.delay_line: collections.deque[_Fix] = collections.deque()
        self.latest = GpsSample(
            time_s=nan_rows(n),
            lat_deg=nan_rows(n),
            lon_deg=nan_rows(n),
            alt_amsl_m=nan_rows(n),
            vel_ned_mps=nan_rows(n, 3),
            fix_type=read_only(np.zeros(n, dtype=np.int8)),
            satellites=read_only(np.zeros(n, dtype=np.int16)),
            eph_m=nan_rows(n),
            epv_m=nan_rows(n),
            hdop=nan_rows(n),
            vdop=nan_rows(n),
            fresh=read_only(np.zeros(n, dtype=bool)),
        )

    def step(self, truth: GroundTruth) -> GpsSample:
        """Measure if an epoch is due, deliver what has waited ``latency_s``; the latest fixes."""
        now = truth.time_s
        dt = self.due(now)
        if dt is not None:
            self.delay_line.append(self._measure(truth, dt))
        if not self.delay_line or self.delay_line[0].deliver_s > now + _EPS_S:
            return self.latest
        fresh = np.zeros(self.count, dtype=bool)
        values = {k: getattr(self.latest, k) for k in _FIELDS}
        times = self.latest.time_s
        table = self.failures[SensorName.GPS]
        table.update(now)
        while self.delay_line and self.delay_line[0].deliver_s <= now + _EPS_S:
            fix = self.delay_line.popleft()
            rows = fix.delivered
            if table.active:
                rows = rows & ~table.stopped
                renew = rows & ~table.frozen
            else:
                renew = rows
            if renew.all():  # (the usual fix: every row renewed, np.where's result is the fix's values)
                values = dict(fix.values)
            else:
                for k in _FIELDS:
                    mask = renew[:, None] if values[k].ndim == 2 else renew
                    values[k] = np.where(mask, fix.values[k], values[k])
            times = np.where(rows, now, times)
            fresh |= rows
        self.latest = GpsSample(
            time_s=read_only(times), fresh=read_only(fresh), **{k: read_only(v) for k, v in values.items()}
        )
        return self.latest

    def _measure(self, truth: GroundTruth, dt_s: float) -> _Fix:
        spec, n = self.spec, self.count
        normal, uniform = self.noise.sample()
        table = self.failures[SensorName.GPS]
        # one kernel (kernels.gps_measurement) around numpy's exponential, sine and cosine: the operations of the
        # numpy code it replaced (noise.gauss_markov_step, frames.ned_offset_to_geodetic), in their order
        phi = np.exp(-dt_s / self._tau)
        lat_rad = np.radians(truth.lat_deg)
        error = np.empty((n, 3))
        lat, lon, alt = np.empty(n), np.empty(n), np.empty(n)
        vel = np.empty((n, 3))
        fix_type, satellites = np.empty(n, dtype=np.int8), np.empty(n, dtype=np.int16)
        eph, epv, hdop, vdop = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        delivered, channel_bad = np.empty(n, dtype=bool), np.empty(n, dtype=bool)
        gps_measurement(
            self.error_ned_m,
            phi,
            self._sigma,
            normal,
            uniform,
            spec.velocity_sigma_mps,
            table.noise_factor if table.active else _NONE,
            table.bias if table.active else _NONE_3,
            np.sin(lat_rad),
            np.cos(lat_rad),
            truth.lat_deg,
            truth.lon_deg,
            truth.alt_amsl_m,
            truth.vel_ned_mps,
            WGS84_A_M,
            WGS84_E2,
            spec.horizontal_sigma_m,
            spec.vertical_sigma_m,
            spec.uere_m,
            FIX_3D_CODE,
            spec.satellites,
            self.channel_bad,
            self._loss_in[0],
            self._loss_in[1],
            self._p_bad_to_good,
            self._p_good_to_bad,
            _DEG_PER_RAD,
            error, lat, lon, alt, vel, fix_type, satellites, eph, epv, hdop, vdop, delivered, channel_bad,
        )  # fmt: skip
        self.error_ned_m = error
        self.channel_bad = channel_bad
        values: dict[str, np.ndarray] = {
            "lat_deg": lat,
            "lon_deg": lon,
            "alt_amsl_m": alt,
            "vel_ned_mps": vel,
            "fix_type": fix_type,
            "satellites": satellites,
            "eph_m": eph,
            "epv_m": epv,
            "hdop": hdop,
            "vdop": vdop,
        }
        if self.zones is not None:
            no_fix = self.zones.contains(truth.lat_deg, truth.lon_deg, truth.alt_amsl_m, truth.alt_agl_m)
            if no_fix.any():
                for k in ("lat_deg", "lon_deg", "alt_amsl_m", "eph_m", "epv_m", "hdop", "vdop"):
                    values[k] = np.where(no_fix, np.nan, values[k])
                values["vel_ned_mps"] = np.where(no_fix[:, None], np.nan, values["vel_ned_mps"])
                values["fix_type"] = np.where(no_fix, GpsFixType.NO_FIX, values["fix_type"]).astype(np.int8)
                values["satellites"] = np.where(no_fix, 0, values["satellites"]).astype(np.int16)
        return _Fix(deliver_s=truth.time_s + spec.latency_s, values=values, delivered=delivered)
