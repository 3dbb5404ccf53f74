"""The magnetometer model (HMC5883L class): IGRF-14 at the vehicle, in the body frame.

The Earth's field at each vehicle's position comes from the scenario's geomagnetic
grid (``geomagnetic.py``, IGRF-14 on the scenario's date), refreshed once a second of
simulated time (the field changes by well under a nanotesla over the metres a
vehicle flies in a second, and the interpolation is the model's costliest part);
it is rotated into the body frame by the true attitude, then the vehicle's soft-iron
matrix and hard-iron offset act on it and white noise is added, in gauss (what
MAVLink's ``HIGHRES_IMU.xmag`` carries). One failure channel (``mag``).

Cost (bench/sensor_models.py, 100 vehicles, this machine): see docs/sensors.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime

import numpy as np

from imflysim.schema.sensors import MagSpec, SensorName
from imflysim.sensors.base import PeriodicSensor, hold_failed, nan_rows, read_only, row_value
from imflysim.sensors.geomagnetic import NT_PER_GAUSS, geomagnetic_grid
from imflysim.sensors.kernels import mag_readings
from imflysim.sensors.truth import GroundTruth

FIELD_REFRESH_S = 1.0
_NONE, _NONE_3 = np.zeros(0), np.zeros((0, 3))
"""No failure channel's factor and bias (:func:`~imflysim.sensors.kernels.mag_readings`)."""


@dataclass(frozen=True)
class MagSample:
    time_s: np.ndarray
    field_body_gauss: np.ndarray
    """What the sensor reads (body FRD, gauss)."""
    field_ned_gauss: np.ndarray
    """The model's Earth field at the vehicle (NED, gauss): the truth the reading came from."""
    fresh: np.ndarray

    def row(self, i: int) -> dict:
        return {k: row_value(getattr(self, k)[i]) for k in ("time_s", "field_body_gauss", "field_ned_gauss")}


class MagModel(PeriodicSensor):
    """Magnetometers of a group flying about ``origin`` (lat, lon) on ``date``."""

    def __init__(self, spec: MagSpec, node_seeds: Sequence[int], date: datetime, origin: tuple[float, float]):
        super().__init__(node_seeds, spec.rate_hz, (SensorName.MAG,), "mag", 3)
        self.spec = spec
        self.grid = geomagnetic_grid(date, float(origin[0]), float(origin[1]))
        self.soft_iron = np.asarray(spec.soft_iron, dtype=float)
        self.hard_iron_gauss = np.asarray(spec.hard_iron_gauss, dtype=float)
        self._soft_iron_acts = not np.array_equal(self.soft_iron, np.eye(3))
        self._hard_iron_acts = bool(np.any(self.hard_iron_gauss))
        n = self.count
        self.field_ned_gauss = nan_rows(n, 3)
        """The Earth field at each vehicle, as last refreshed."""
        self._next_refresh_s = -np.inf
        self.latest = MagSample(nan_rows(n), nan_rows(n, 3), nan_rows(n, 3), read_only(np.zeros(n, dtype=bool)))

    def step(self, truth: GroundTruth) -> MagSample:
        dt = self.due(truth.time_s)
        if dt is None:
            return self.latest
        if truth.time_s >= self._next_refresh_s:
            field = self.grid.field_ned_nt(truth.lat_deg, truth.lon_deg, truth.alt_amsl_m) / NT_PER_GAUSS
            self.field_ned_gauss = read_only(field)
            self._next_refresh_s = truth.time_s + FIELD_REFRESH_S
        table = self.failures[SensorName.MAG]
        failing = table.active
        reading, times = np.empty((self.count, 3)), np.empty(self.count)
        mag_readings(
            truth.quat_wxyz,
            self.field_ned_gauss,
            self.soft_iron,
            self._soft_iron_acts,
            self.hard_iron_gauss,
            self._hard_iron_acts,
            self.spec.noise_gauss,
            self.noise.normals(),
            self.spec.range_gauss,
            table.noise_factor if failing else _NONE,
            table.bias if failing else _NONE_3,
            truth.time_s,
            reading,
            times,
        )
        if failing:
            reading, times, fresh = hold_failed(
                table, reading, self.latest.field_body_gauss, truth.time_s, self.latest.time_s
            )
        else:  # (hold_failed's result while nothing fails: the kernel's times, every row fresh)
            fresh = table.every_row
        self.latest = MagSample(read_only(times), read_only(reading), self.field_ned_gauss, read_only(fresh))
        return self.latest
