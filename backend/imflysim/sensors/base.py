"""What every sensor model shares: its output clock, its failure channels, its generator.

A model of a group of ``count`` vehicles samples at its own rate on the simulated
clock: :meth:`PeriodicSensor.due` tells, for the ``time_s`` of a step, whether a
sample is due and how long since the last one. The first sample is taken at the first
step; later ones when the clock has passed the next multiple of the period (so a
50 Hz sensor stepped at 120 Hz samples on average 50 times a second). Failure commands
go to the model's channels (:class:`~imflysim.sensors.failures.FailureTable`).
Samples are frozen dataclasses of read-only arrays, one row per vehicle, each row with
the ``time_s`` of its latest sample, and ``fresh`` rows that got a new value when the
sample was made; a step with nothing new returns the same object. The latest value
wins, and a sample can travel in a snapshot (nothing outside a shard holds a model).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from imflysim.schema.sensors import SensorName
from imflysim.sensors.failures import FailureCommand, FailureTable
from imflysim.sensors.noise import NodeStreams

_EPS_S = 1e-9


def read_only(array: np.ndarray) -> np.ndarray:
    """``array`` made read-only (samples are immutable once handed out)."""
    array.setflags(write=False)  # (the same flag as ``array.flags.writeable = False``, in half its time)
    return array


def nan_rows(count: int, cols: int = 0) -> np.ndarray:
    return read_only(np.full((count, cols) if cols else count, np.nan))


def row_value(value) -> object:
    """One row's value as plain JSON data (NaN becomes ``None``)."""
    if isinstance(value, np.ndarray):
        return [row_value(v) for v in value.tolist()]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    value = float(value)
    return None if math.isnan(value) else value


class PeriodicSensor:
    """Base of the sensor models: clock, failure channels and generator of one group."""

    def __init__(
        self,
        node_seeds: Sequence[int],
        rate_hz: float,
        channels: Sequence[SensorName],
        stream: str,
        normals_per_sample: int,
        uniforms_per_sample: int = 0,
    ):
        if not node_seeds:
            raise ValueError(f"a {stream} model needs at least one vehicle")
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"{stream} rate_hz must be positive, not {rate_hz}")
        self.count = len(node_seeds)
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.noise = NodeStreams(node_seeds, stream, normals_per_sample, uniforms_per_sample)
        """Per-node draws (a node's noise does not depend on its group: ``noise.py``)."""
        self.failures = {ch: FailureTable(ch, self.count) for ch in channels}
        self._tables = tuple(self.failures.values())
        self.samples_taken = 0
        self._next_sample_s = -math.inf
        self._last_sample_s = math.nan

    def command(self, command: FailureCommand) -> None:
        """Queue a failure command for one of this model's channels (ValueError if it is not one)."""
        table = self.failures.get(command.sensor)
        if table is None:
            names = ", ".join(ch.value for ch in self.failures)
            raise ValueError(f"this model has the channel(s) {names}, not {command.sensor.value}")
        table.schedule(command)

    def due(self, time_s: float) -> float | None:
        """Seconds since the previous sample if one is due at ``time_s`` (the period for the
        first), else ``None``. Advances the clock when due."""
        if time_s < self._last_sample_s:
            raise ValueError(f"time goes backwards: {time_s} s after a sample at {self._last_sample_s} s")
        if time_s < self._next_sample_s - _EPS_S:
            return None
        dt = self.period_s if math.isnan(self._last_sample_s) else time_s - self._last_sample_s
        if math.isinf(self._next_sample_s):
            self._next_sample_s = time_s
        while self._next_sample_s <= time_s + _EPS_S:
            self._next_sample_s += self.period_s
        self._last_sample_s = time_s
        self.samples_taken += 1
        for table in self._tables:
            if time_s >= table.next_change_s:  # (what update checks first: a call saved while nothing changes)
                table.update(time_s)
        return dt

    def due_frames(self, times_s: Sequence[float]) -> tuple[list[int], list[float]]:
        """:meth:`due` at each of ``times_s`` in turn (one snapshot's physics frames): the indices of the due ones
        and, for each, the seconds since the previous sample. The same clock arithmetic, in one call; a time that
        goes backwards raises ValueError and leaves the clock as it was."""
        due_at: list[int] = []
        dts: list[float] = []
        last, upcoming, period = self._last_sample_s, self._next_sample_s, self.period_s
        for j, t in enumerate(times_s):
            if t < last:
                raise ValueError(f"time goes backwards: {t} s after a sample at {last} s")
            if t < upcoming - _EPS_S:
                continue
            dts.append(period if math.isnan(last) else t - last)
            due_at.append(j)
            if math.isinf(upcoming):
                upcoming = t
            while upcoming <= t + _EPS_S:
                upcoming += period
            last = t
        self._last_sample_s, self._next_sample_s = last, upcoming
        self.samples_taken += len(due_at)
        for j in due_at:  # the failure tables see every sample time, in order, as through due()
            t = times_s[j]
            for table in self._tables:
                if t >= table.next_change_s:
                    table.update(t)
        return due_at, dts


def hold_failed(
    table: FailureTable, values: np.ndarray, previous: np.ndarray, time_s: float, previous_time_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Apply a channel's stop and freeze to fresh ``values`` (bias and noise factor are the
    model's to apply): stopped rows keep their previous value and time, frozen rows their
    previous value with the new time. Returns ``(values, time_s per row, fresh rows)``."""
    if not table.active:
        return values, np.full(table.count, time_s), table.every_row
    keep = table.frozen | table.stopped
    if keep.any():
        mask = keep[:, None] if values.ndim == 2 else keep
        values = np.where(mask, previous, values)
    times = np.where(table.stopped, previous_time_s, time_s)
    return values, times, ~table.stopped
