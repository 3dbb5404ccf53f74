"""The battery's update (``battery.BatteryBank.update``) as one compiled kernel over a group's vehicles (numba).

The model is :mod:`imflysim.autopilot.battery`'s docstring; this is its only implementation of a step. It was
≈ 25 numpy calls a step on (n,) arrays, their cost numpy's per-call overhead (docs/benchmarks.md §9, "The
per-vehicle cost at 100 vehicles"). Written in the numpy code's order of operations (the rotors' mean of
``u**1.5`` summed left to right as numpy sums four values, ``np.maximum``'s and ``np.clip``'s NaN rules), so it
gives the same bits. Cached on disk and holding the GIL, as ekf_kernel.py is.
"""

from __future__ import annotations

import numba
import numpy as np

from imflysim.autopilot.kernel_scalars import clip, maximum

AVIONICS_A = 0.4
_MAH_PER_AS = 3.6
"""A·s per mAh."""


@numba.njit(cache=True)
def lipo_curve_at(soc: float, soc_points: np.ndarray, curve: np.ndarray) -> float:
    """The piecewise-linear open-circuit curve at ``soc`` (clipped to 0..1): ``battery.lipo_curve`` for one value."""
    soc = clip(soc, 0.0, 1.0)
    last = len(soc_points) - 2
    seg = 0
    for j in range(1, len(soc_points) - 1):
        if soc >= soc_points[j]:
            seg += 1
    if seg > last:
        seg = last
    x0, y0 = soc_points[seg], curve[seg]
    return y0 + (curve[seg + 1] - y0) * (soc - x0) / (soc_points[seg + 1] - x0)


@numba.njit(cache=True)
def lipo_curve_many(soc: np.ndarray, soc_points: np.ndarray, curve: np.ndarray) -> np.ndarray:
    """:func:`lipo_curve_at` of every value of ``soc``."""
    out = np.empty(soc.shape[0])
    for i in range(soc.shape[0]):
        out[i] = lipo_curve_at(soc[i], soc_points, curve)
    return out


@numba.njit(cache=True)
def battery_step(
    multicopter: bool,
    controls: np.ndarray,
    armed: np.ndarray,
    dt_s: float,
    power_max_w: np.ndarray,
    capacity: np.ndarray,
    cells: np.ndarray,
    v_charged: np.ndarray,
    v_empty: np.ndarray,
    r_int: np.ndarray,
    soc_points: np.ndarray,
    curve: np.ndarray,
    consumed_mah: np.ndarray,
    remaining: np.ndarray,
    current_a: np.ndarray,
    voltage_v: np.ndarray,
) -> None:
    """One step of every vehicle's battery: ``consumed_mah`` and ``remaining`` in place, ``current_a`` and
    ``voltage_v`` written. ``controls`` (n, 4): the rotors' commands (multicopter) or the fixed wing's controls
    with the throttle in column 3."""
    for i in range(controls.shape[0]):
        if multicopter:
            total = 0.0
            for j in range(controls.shape[1]):
                u = clip(controls[i, j], 0.0, 1.0)
                if j == 0:
                    total = u**1.5
                else:
                    total += u**1.5
            power = power_max_w[i] * (total / controls.shape[1])
        else:
            power = power_max_w[i] * clip(controls[i, 3], 0.0, 1.0)
        if not armed[i]:
            power = 0.0
        cap = capacity[i] if capacity[i] > 0 else np.inf
        ocv = cells[i] * (v_empty[i] + (v_charged[i] - v_empty[i]) * lipo_curve_at(remaining[i], soc_points, curve))
        current = power / maximum(ocv, 1.0) + AVIONICS_A
        consumed_mah[i] += current * dt_s / _MAH_PER_AS
        remaining[i] = clip(1.0 - consumed_mah[i] / cap, 0.0, 1.0)
        current_a[i] = current
        voltage_v[i] = maximum(ocv - current * maximum(r_int[i], 0.0) * cells[i], 0.0)
