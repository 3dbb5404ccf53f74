"""The IMU model: accelerometer and gyroscope of a group of vehicles (ICM-42688-P class).

Each axis of each vehicle measures ``(1 + scale_factor) · truth + bias + white noise``,
clipped at the full scale. The bias is a turn-on offset (drawn once per vehicle) plus
a random walk (``bias_random_walk`` density, stepped with the time since the last
sample); white noise has the data sheet's density, so its per-sample σ is
``density · √rate``. The truth is JSBSim's specific force at the centre of gravity and
its inertial body rates (``truth.JSBSIM_PROPERTIES``). The IMU samples at the physics
rate (``rate_hz: null``) or a configured rate. Accelerometer and gyroscope are two
failure channels (``accel``, ``gyro``).

Cost (bench/sensor_models.py, 100 vehicles, this machine): see docs/sensors.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.schema.sensors import ImuSpec, SensorName
from imflysim.sensors.base import PeriodicSensor, hold_failed, nan_rows, read_only, row_value
from imflysim.sensors.kernels import finite_rows, imu_frames
from imflysim.sensors.noise import white_sigma
from imflysim.sensors.truth import GroundTruth


@dataclass(frozen=True)
class ImuSample:
    """The latest accelerometer and gyroscope outputs of each vehicle (body FRD)."""

    accel_time_s: np.ndarray
    accel_body_mps2: np.ndarray
    gyro_time_s: np.ndarray
    gyro_body_radps: np.ndarray
    accel_fresh: np.ndarray
    gyro_fresh: np.ndarray

    def row(self, i: int) -> dict:
        times = [t for t in (self.accel_time_s[i], self.gyro_time_s[i]) if not np.isnan(t)]
        return {
            "time_s": max(times) if times else None,
            "accel_time_s": row_value(self.accel_time_s[i]),
            "gyro_time_s": row_value(self.gyro_time_s[i]),
            "accel_body_mps2": row_value(self.accel_body_mps2[i]),
            "gyro_body_radps": row_value(self.gyro_body_radps[i]),
        }


@dataclass(frozen=True)
class _FrameTruth:
    """The part of a :class:`GroundTruth` an IMU sample reads (one physics frame)."""

    time_s: float
    specific_force_body_mps2: np.ndarray
    rates_body_radps: np.ndarray


class ImuModel(PeriodicSensor):
    """IMUs of ``len(node_seeds)`` vehicles stepped at ``physics_rate_hz``.

    Accelerometer and gyroscope are computed together as six columns (accel x, y, z, gyro
    x, y, z): one draw, one chain of ufuncs per sample.
    """

    def __init__(self, spec: ImuSpec, node_seeds: Sequence[int], physics_rate_hz: float):
        rate = physics_rate_hz if spec.rate_hz is None else spec.rate_hz
        super().__init__(node_seeds, rate, (SensorName.ACCEL, SensorName.GYRO), "imu", 12)
        self.spec = spec
        n = self.count
        a, g = spec.accel, spec.gyro
        draws, _ = self.noise.initial(12)
        turn_on = np.repeat([a.turn_on_bias_sigma_mps2, g.turn_on_bias_sigma_radps], 3)
        self.bias = turn_on * draws[:, 0:6]
        """(n, 6) accel (m/s²) and gyro (rad/s) biases: turn-on plus the random walk so far."""
        self.scale = 1.0 + np.repeat([a.scale_factor_sigma, g.scale_factor_sigma], 3) * draws[:, 6:12]
        """(n, 6) per-axis ``1 + scale factor error`` (fixed)."""
        self._white = np.repeat(
            [
                white_sigma(a.noise_density_mps2_per_sqrt_hz, self.rate_hz),
                white_sigma(g.noise_density_radps_per_sqrt_hz, self.rate_hz),
            ],
            3,
        )
        self._walk = np.repeat([a.bias_random_walk_mps3_per_sqrt_hz, g.bias_random_walk_radps2_per_sqrt_hz], 3)
        self._full_scale = np.repeat([a.range_mps2, g.range_radps], 3)
        self._truth = np.empty((n, 6))
        self.latest = ImuSample(
            accel_time_s=nan_rows(n),
            accel_body_mps2=nan_rows(n, 3),
            gyro_time_s=nan_rows(n),
            gyro_body_radps=nan_rows(n, 3),
            accel_fresh=read_only(np.zeros(n, dtype=bool)),
            gyro_fresh=read_only(np.zeros(n, dtype=bool)),
        )
        self._all_fresh = read_only(np.ones(n, dtype=bool))
        self._every_frame: dict[int, np.ndarray] = {}
        """``arange(m)`` by ``m``: the due frames of a snapshot when every frame is due."""

    @property
    def accel_bias_mps2(self) -> np.ndarray:
        return self.bias[:, 0:3]

    @property
    def gyro_bias_radps(self) -> np.ndarray:
        return self.bias[:, 3:6]

    def step_frames(
        self, times_s: Sequence[float], truth: np.ndarray, rows: np.ndarray
    ) -> tuple[ImuSample, np.ndarray, np.ndarray, np.ndarray]:
        """Step through ``len(times_s)`` physics frames at once: the shard's way, one call per snapshot.
        ``truth`` ``(frames, shard rows, 6)``: each frame's specific force (m/s²) and inertial rates (rad/s) of
        the shard's rows, of which this group's are ``rows``. Returns the latest sample, the delta velocity
        and delta angle (``(n, 3)``, body) of the samples taken (each output times the sample period) and the rows
        whose delta velocity is finite (``(n,)``)."""
        due, dts = self.due_frames(times_s)
        n = self.count
        if not due:
            return self.latest, np.zeros((n, 3)), np.zeros((n, 3)), np.ones(n, dtype=bool)
        accel_table, gyro_table = self.failures[SensorName.ACCEL], self.failures[SensorName.GYRO]
        if accel_table.active or gyro_table.active:  # rare: per sample, with the failure logic of step()
            dv, dth = np.zeros((n, 3)), np.zeros((n, 3))
            for j, dt in zip(due, dts):
                frame = truth[j, rows]
                self._sample(times_s[j], dt, frame[:, 0:3], frame[:, 3:6], self.noise.normals())
                dv += self.latest.accel_body_mps2 * self.period_s
                dth += self.latest.gyro_body_radps * self.period_s
            return self.latest, dv, dth, finite_rows(dv)
        normal = self.noise.normals_block(len(due))  # (m, n, 12)
        bias, accel, gyro, dv, dth = (
            np.empty((n, 6)),
            np.empty((n, 3)),
            np.empty((n, 3)),
            np.empty((n, 3)),
            np.empty((n, 3)),
        )
        at, valid = np.empty(n), np.empty(n, dtype=bool)
        imu_frames(
            self.bias,
            self._walk,
            np.array(dts),
            normal,
            self.scale,
            self._white,
            self._full_scale,
            self.period_s,
            truth,
            self._frame_indices(due),
            rows,
            float(times_s[due[-1]]),
            bias, accel, gyro, dv, dth, at, valid,
        )  # fmt: skip
        self.bias = bias
        read_only(at)
        self.latest = ImuSample(at, read_only(accel), at, read_only(gyro), self._all_fresh, self._all_fresh)
        return self.latest, dv, dth, valid

    def _frame_indices(self, due: list[int]) -> np.ndarray:
        """``due`` as the kernel's index array (the usual ``0 … m−1`` of a snapshot's frames: one array kept)."""
        if due[-1] == len(due) - 1:
            every = self._every_frame.get(len(due))
            if every is None:
                every = self._every_frame[len(due)] = read_only(np.arange(len(due), dtype=np.intp))
            return every
        return np.array(due, dtype=np.intp)

    def _sample(
        self, time_s: float, dt: float, specific_force: np.ndarray, rates: np.ndarray, normal: np.ndarray
    ) -> None:
        truth = _FrameTruth(time_s, specific_force, rates)
        self._step_with(truth, dt, normal)

    def step(self, truth: GroundTruth) -> ImuSample:
        dt = self.due(truth.time_s)
        if dt is None:
            return self.latest
        return self._step_with(truth, dt, self.noise.normals())

    def _step_with(self, truth, dt: float, normal: np.ndarray) -> ImuSample:
        self.bias = self.bias + (self._walk * np.sqrt(dt)) * normal[:, 6:12]
        true_value = self._truth
        true_value[:, 0:3] = truth.specific_force_body_mps2
        true_value[:, 3:6] = truth.rates_body_radps
        white = self._white * normal[:, 0:6]
        bias = self.bias
        accel_table, gyro_table = self.failures[SensorName.ACCEL], self.failures[SensorName.GYRO]
        failing = accel_table.active or gyro_table.active
        if failing:
            factor = np.concatenate(
                [
                    np.repeat(accel_table.noise_factor[:, None], 3, axis=1),
                    np.repeat(gyro_table.noise_factor[:, None], 3, axis=1),
                ],
                axis=1,
            )
            white = white * factor
            bias = bias + np.concatenate([accel_table.bias, gyro_table.bias], axis=1)
        full = self._full_scale
        value = np.minimum(np.maximum(self.scale * true_value + bias + white, -full), full)
        accel, gyro = value[:, 0:3], value[:, 3:6]
        now = truth.time_s
        if failing:
            previous = self.latest
            accel, accel_t, accel_fresh = hold_failed(
                accel_table, accel, previous.accel_body_mps2, now, previous.accel_time_s
            )
            gyro, gyro_t, gyro_fresh = hold_failed(
                gyro_table, gyro, previous.gyro_body_radps, now, previous.gyro_time_s
            )
        else:
            accel_t = gyro_t = np.full(self.count, now)
            accel_fresh = gyro_fresh = self._all_fresh
        self.latest = ImuSample(
            read_only(accel_t),
            read_only(accel),
            read_only(gyro_t),
            read_only(gyro),
            read_only(accel_fresh),
            read_only(gyro_fresh),
        )
        return self.latest
