"""The downward rangefinder model (LIDAR-Lite v3 class).

The beam points along the body z axis (down in level flight); over flat terrain the
slant range is the height above the terrain over the cosine of the tilt,
``agl / (R_ned_from_body)₃₃``. Inside ``[min_range_m, max_range_m]`` the reading is
that range plus white noise; outside it, or with the beam above the horizon, there is
no valid reading (``valid`` false, ``distance_m`` NaN), as PX4's ``distance_sensor``
reports signal quality 0. One failure channel (``rangefinder``; metres).

Cost (bench/sensor_models.py, 100 vehicles, this machine): see docs/sensors.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.schema.sensors import RangefinderSpec, SensorName
from imflysim.sensors.base import PeriodicSensor, hold_failed, nan_rows, read_only, row_value
from imflysim.sensors.truth import GroundTruth

_MIN_BEAM_COSINE = 0.05
"""The beam must point at least ~3° below the horizon to see the ground."""


@dataclass(frozen=True)
class RangefinderSample:
    time_s: np.ndarray
    distance_m: np.ndarray
    valid: np.ndarray
    fresh: np.ndarray

    def row(self, i: int) -> dict:
        return {k: row_value(getattr(self, k)[i]) for k in ("time_s", "distance_m", "valid")}


class RangefinderModel(PeriodicSensor):
    def __init__(self, spec: RangefinderSpec, node_seeds: Sequence[int]):
        super().__init__(node_seeds, spec.rate_hz, (SensorName.RANGEFINDER,), "rangefinder", 1)
        self.spec = spec
        n = self.count
        self.latest = RangefinderSample(
            nan_rows(n), nan_rows(n), read_only(np.zeros(n, dtype=bool)), read_only(np.zeros(n, dtype=bool))
        )

    def step(self, truth: GroundTruth) -> RangefinderSample:
        if self.due(truth.time_s) is None:
            return self.latest
        spec = self.spec
        q = truth.quat_wxyz
        beam_cos = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)  # body z · NED down
        sees_ground = beam_cos > _MIN_BEAM_COSINE
        slant = np.where(sees_ground, np.maximum(truth.alt_agl_m, 0.0) / np.where(sees_ground, beam_cos, 1.0), np.inf)
        white = spec.noise_m * self.noise.normals()[:, 0]
        table = self.failures[SensorName.RANGEFINDER]
        if table.active:
            white = white * table.noise_factor
            slant = slant + table.bias[:, 0]
        valid = (slant >= spec.min_range_m) & (slant <= spec.max_range_m)
        distance = np.where(valid, slant + white, np.nan)
        previous = self.latest
        if table.active:
            valid, _, _ = hold_failed(table, valid, previous.valid, truth.time_s, previous.time_s)
        distance, times, fresh = hold_failed(table, distance, previous.distance_m, truth.time_s, previous.time_s)
        self.latest = RangefinderSample(read_only(times), read_only(distance), read_only(valid), read_only(fresh))
        return self.latest
