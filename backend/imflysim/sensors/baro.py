"""The barometer model (MS5611 class) and the standard atmosphere's pressure altitude.

Pressure is the true static pressure at the vehicle (JSBSim's atmosphere,
``atmosphere/P-psf``) plus a bias — a turn-on offset and a slow random-walk drift —
and white noise; temperature is the true air temperature plus an offset and noise.
The altitude is the ICAO standard atmosphere's pressure altitude of the measured
pressure (what PX4 computes with ``BARO1_QNH`` = 1013.25 hPa). One failure channel
(``baro``; a ``bias_step`` is in pascals).

Cost (bench/sensor_models.py, 100 vehicles, this machine): see docs/sensors.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.schema.sensors import BaroSpec, SensorName
from imflysim.sensors.base import PeriodicSensor, hold_failed, nan_rows, read_only, row_value
from imflysim.sensors.kernels import baro_readings, troposphere_altitude
from imflysim.sensors.truth import GroundTruth

ISA_SEA_LEVEL_PRESSURE_PA = 101_325.0
ISA_SEA_LEVEL_TEMPERATURE_K = 288.15
ISA_LAPSE_RATE_K_PER_M = 0.0065
ISA_TROPOPAUSE_M = 11_000.0
_R_AIR = 287.05287  # J/(kg·K), ICAO Doc 7488
_G0 = 9.80665
_T_TROPOPAUSE_K = ISA_SEA_LEVEL_TEMPERATURE_K - ISA_LAPSE_RATE_K_PER_M * ISA_TROPOPAUSE_M
_EXPONENT = _R_AIR * ISA_LAPSE_RATE_K_PER_M / _G0
_NONE = np.zeros(0)
_P_TROPOPAUSE_PA = ISA_SEA_LEVEL_PRESSURE_PA * (_T_TROPOPAUSE_K / ISA_SEA_LEVEL_TEMPERATURE_K) ** (1.0 / _EXPONENT)
_TROPOSPHERE_SCALE_M = ISA_SEA_LEVEL_TEMPERATURE_K / ISA_LAPSE_RATE_K_PER_M
"""The troposphere's altitude per unit of ``1 − (p / p0) ** exponent`` (the first product of pressure_altitude_m)."""


def pressure_altitude_m(pressure_pa):
    """ICAO standard-atmosphere altitude of a static pressure (troposphere and the isothermal
    layer above it, to 20 km)."""
    p = np.asarray(pressure_pa, dtype=float)
    low = ISA_SEA_LEVEL_TEMPERATURE_K / ISA_LAPSE_RATE_K_PER_M * (1.0 - (p / ISA_SEA_LEVEL_PRESSURE_PA) ** _EXPONENT)
    if (p >= _P_TROPOPAUSE_PA).all():  # the usual case: no second branch to evaluate
        return low
    with np.errstate(invalid="ignore", divide="ignore"):
        high = ISA_TROPOPAUSE_M - _R_AIR * _T_TROPOPAUSE_K / _G0 * np.log(p / _P_TROPOPAUSE_PA)
    return np.where(p >= _P_TROPOPAUSE_PA, low, high)


def _sample_altitude_m(pressure_pa: np.ndarray) -> np.ndarray:
    """:func:`pressure_altitude_m` of a sample's pressures in one numpy power and one kernel call (was six numpy
    calls): the same operations in the same order, the power numpy's; the layer above the tropopause as there."""
    altitude = np.empty(len(pressure_pa))
    above = troposphere_altitude(
        (pressure_pa / ISA_SEA_LEVEL_PRESSURE_PA) ** _EXPONENT,
        pressure_pa,
        _TROPOSPHERE_SCALE_M,
        _P_TROPOPAUSE_PA,
        altitude,
    )
    return altitude if above else pressure_altitude_m(pressure_pa)


def standard_pressure_pa(alt_m):
    """ICAO standard-atmosphere static pressure at a pressure altitude (inverse of the above)."""
    h = np.asarray(alt_m, dtype=float)
    low = ISA_SEA_LEVEL_PRESSURE_PA * (1.0 - ISA_LAPSE_RATE_K_PER_M * h / ISA_SEA_LEVEL_TEMPERATURE_K) ** (
        1.0 / _EXPONENT
    )
    high = _P_TROPOPAUSE_PA * np.exp(-_G0 * (h - ISA_TROPOPAUSE_M) / (_R_AIR * _T_TROPOPAUSE_K))
    return np.where(h <= ISA_TROPOPAUSE_M, low, high)


@dataclass(frozen=True)
class BaroSample:
    time_s: np.ndarray
    pressure_pa: np.ndarray
    temperature_c: np.ndarray
    alt_m: np.ndarray
    """Standard-atmosphere pressure altitude of ``pressure_pa``."""
    fresh: np.ndarray

    def row(self, i: int) -> dict:
        return {k: row_value(getattr(self, k)[i]) for k in ("time_s", "pressure_pa", "temperature_c", "alt_m")}


class BaroModel(PeriodicSensor):
    def __init__(self, spec: BaroSpec, node_seeds: Sequence[int]):
        super().__init__(node_seeds, spec.rate_hz, (SensorName.BARO,), "baro", 3)
        self.spec = spec
        n = self.count
        draws, _ = self.noise.initial(2)
        self.bias_pa = spec.turn_on_bias_sigma_pa * draws[:, 0]
        """Turn-on offset plus the drift so far."""
        self.temperature_offset_c = spec.temperature_offset_sigma_c * draws[:, 1]
        self.latest = BaroSample(nan_rows(n), nan_rows(n), nan_rows(n), nan_rows(n), read_only(np.zeros(n, dtype=bool)))

    def step(self, truth: GroundTruth) -> BaroSample:
        dt = self.due(truth.time_s)
        if dt is None:
            return self.latest
        spec = self.spec
        table = self.failures[SensorName.BARO]
        failing = table.active
        n = self.count
        bias, pressure, temperature, times = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        baro_readings(
            self.bias_pa,
            spec.bias_random_walk_pa_per_sqrt_s * math.sqrt(dt),  # (IEEE's square root, as np.sqrt's)
            truth.static_pressure_pa,
            truth.temperature_k,
            self.temperature_offset_c,
            spec.noise_pa,
            spec.temperature_noise_c,
            self.noise.normals(),
            table.noise_factor if failing else _NONE,
            table.bias[:, 0] if failing else _NONE,
            truth.time_s,
            bias, pressure, temperature, times,
        )  # fmt: skip
        self.bias_pa = bias
        previous = self.latest
        if failing:
            temperature, _, _ = hold_failed(table, temperature, previous.temperature_c, truth.time_s, previous.time_s)
            pressure, times, fresh = hold_failed(table, pressure, previous.pressure_pa, truth.time_s, previous.time_s)
        else:  # (hold_failed's result while nothing fails: the kernel's times, every row fresh)
            fresh = table.every_row
        self.latest = BaroSample(
            read_only(times),
            read_only(pressure),
            read_only(temperature),
            read_only(_sample_altitude_m(pressure)),
            read_only(fresh),
        )
        return self.latest
