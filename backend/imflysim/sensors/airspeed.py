"""The differential-pressure airspeed sensor model (MS4525DO class, pitot-static).

The pitot measures the dynamic pressure ``½ ρ V²`` of the true airspeed and the air
density at the vehicle (JSBSim's atmosphere; incompressible, as PX4 assumes below
Mach 0.3), plus a zero offset (constant, turn-on and a slow random walk) and white
noise, clipped at the full scale. The indicated airspeed is ``√(2 Δp / ρ₀)`` with the
sea-level standard density, as PX4 computes it. One failure channel (``airspeed``; a
``bias_step`` is in pascals).

Cost (bench/sensor_models.py, 100 vehicles, this machine): see docs/sensors.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.schema.sensors import AirspeedSpec, SensorName
from imflysim.sensors.base import PeriodicSensor, hold_failed, nan_rows, read_only, row_value
from imflysim.sensors.truth import GroundTruth

SEA_LEVEL_DENSITY_KGPM3 = 1.225


@dataclass(frozen=True)
class AirspeedSample:
    time_s: np.ndarray
    diff_pressure_pa: np.ndarray
    indicated_airspeed_mps: np.ndarray
    fresh: np.ndarray

    def row(self, i: int) -> dict:
        return {k: row_value(getattr(self, k)[i]) for k in ("time_s", "diff_pressure_pa", "indicated_airspeed_mps")}


class AirspeedModel(PeriodicSensor):
    def __init__(self, spec: AirspeedSpec, node_seeds: Sequence[int]):
        super().__init__(node_seeds, spec.rate_hz, (SensorName.AIRSPEED,), "airspeed", 2)
        self.spec = spec
        n = self.count
        self.offset_pa = spec.offset_pa + spec.turn_on_offset_sigma_pa * self.noise.initial(1)[0][:, 0]
        """Zero offset: constant plus turn-on plus the drift so far."""
        self.latest = AirspeedSample(nan_rows(n), nan_rows(n), nan_rows(n), read_only(np.zeros(n, dtype=bool)))

    def step(self, truth: GroundTruth) -> AirspeedSample:
        dt = self.due(truth.time_s)
        if dt is None:
            return self.latest
        spec = self.spec
        normal = self.noise.normals()
        self.offset_pa = self.offset_pa + spec.bias_random_walk_pa_per_sqrt_s * np.sqrt(dt) * normal[:, 1]
        white = spec.noise_pa * normal[:, 0]
        offset = self.offset_pa
        table = self.failures[SensorName.AIRSPEED]
        if table.active:
            white = white * table.noise_factor
            offset = offset + table.bias[:, 0]
        tas = truth.true_airspeed_mps
        dp = np.minimum(
            np.maximum(0.5 * truth.air_density_kgpm3 * tas * tas + offset + white, -spec.range_pa), spec.range_pa
        )
        dp, times, fresh = hold_failed(table, dp, self.latest.diff_pressure_pa, truth.time_s, self.latest.time_s)
        ias = np.sqrt(2.0 * np.maximum(dp, 0.0) / SEA_LEVEL_DENSITY_KGPM3)
        self.latest = AirspeedSample(read_only(times), read_only(dp), read_only(ias), read_only(fresh))
        return self.latest
