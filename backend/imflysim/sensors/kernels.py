"""The sensor models' per-sample arithmetic as compiled kernels (numba), and their ahead-of-time compilation.

A one-node shard steps its sensor models once per snapshot on one-row arrays, where numpy's fixed cost per
call (≈ 1 µs), not arithmetic, was the models' cost: the IMU's frames of a snapshot took ≈ 40 numpy calls
(docs/benchmarks.md §17). Each kernel here is one call for what was a chain of them, over every row and frame
of a group at once. The arithmetic is that of the numpy formulas it replaced, operation for operation and in
the same order (additions, products, square roots, comparisons: IEEE-exact everywhere, so the results are
bit-identical on any machine); transcendental functions (sine, power, exponential) stay numpy calls in the
models, whose SIMD implementations can differ from the C library's in the last bit. numpy's ``minimum`` and
``maximum`` propagate a NaN; :func:`_clip` does too.

``python -m imflysim.sensors.kernels`` compiles them into numba's disk cache (``make setup`` runs it), as
``imflysim.autopilot.kernels`` does the autopilot's. The kernels hold the GIL (docs/architecture.md, "No short
GIL releases on the sim thread").
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np


@numba.njit(cache=True)
def _clip(value: float, limit: float) -> float:
    """``np.minimum(np.maximum(value, -limit), limit)`` (a NaN stays NaN)."""
    if value < -limit:
        value = -limit
    if value > limit:
        return limit
    return value


@numba.njit(cache=True)
def imu_frames(bias, walk, dts, normal, scale, white, full, period_s, truth, frames, rows):
    """The IMU samples of one snapshot's due frames, for every row of a group.

    ``bias`` (n, 6) the biases before the first sample; ``walk``, ``white``, ``full`` (6,) the random-walk
    densities, white-noise sigmas and full scales; ``dts`` (m,) each sample's time since the previous one;
    ``normal`` (m, n, 12) the samples' draws (white noise in 0–5, the walk's in 6–11); ``scale`` (n, 6);
    ``truth`` (frames, shard rows, 6) the specific force and inertial rates of the snapshot's physics frames
    (SI), of which ``frames`` (m,) are the due ones and ``rows`` (n,) the group's shard rows.

    Returns the biases after the last sample (n, 6), the last sample's accelerometer and gyroscope (n, 3)
    each, and the delta velocity and delta angle (n, 3) each: ``bias + cumsum(walk)``, ``min(max(scale ·
    truth + bias + white · normal, −full), full)`` and ``value.sum(axis=0) · period_s`` as numpy computes them.
    """
    m = dts.shape[0]
    n = rows.shape[0]
    new_bias = np.empty((n, 6))
    accel = np.empty((n, 3))
    gyro = np.empty((n, 3))
    dvel = np.empty((n, 3))
    dtheta = np.empty((n, 3))
    root = np.empty(m)
    for j in range(m):
        root[j] = math.sqrt(dts[j])
    for i in range(n):
        r = rows[i]
        for c in range(6):
            b0 = bias[i, c]
            walked = 0.0
            total = 0.0
            value = 0.0
            for j in range(m):
                step = walk[c] * root[j] * normal[j, i, 6 + c]
                walked = step if j == 0 else walked + step
                value = _clip(
                    scale[i, c] * truth[frames[j], r, c] + (b0 + walked) + white[c] * normal[j, i, c], full[c]
                )
                total = value if j == 0 else total + value
            new_bias[i, c] = b0 + walked
            if c < 3:
                accel[i, c] = value
                dvel[i, c] = total * period_s
            else:
                gyro[i, c - 3] = value
                dtheta[i, c - 3] = total * period_s
    return new_bias, accel, gyro, dvel, dtheta


def _imu_once() -> None:
    n, m = 2, 3
    for normal in (np.zeros((n, m, 12)).transpose(1, 0, 2), np.zeros((m, n, 12))):  # a block's view, a copy
        imu_frames(
            np.zeros((n, 6)), np.ones(6), np.full(m, 0.01), normal, np.ones((n, 6)), np.ones(6), np.ones(6), 0.01,
            np.zeros((m, n, 6)), np.arange(m, dtype=np.intp), np.arange(n, dtype=np.intp),
        )  # fmt: skip


def compile_all() -> dict[str, float]:
    """Compile (or load from the cache) every kernel; seconds each took."""
    took = {}
    for name, call in (("imu", _imu_once),):
        t0 = time.perf_counter()
        call()
        took[name] = time.perf_counter() - t0
    return took


if __name__ == "__main__":
    for kernel, seconds in compile_all().items():
        print(f"sensor {kernel} kernel ready in {seconds:.2f} s")
