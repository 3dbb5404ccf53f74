"""Helpers for the sensor tests: ground truth built from a few arrays, and Allan deviation."""

from __future__ import annotations

import dataclasses

import numpy as np

from imflysim.frames import STANDARD_GRAVITY_MPS2
from imflysim.sensors.truth import GroundTruth

ORIGIN = (32.568, 116.785, 25.0)


def truth(time_s: float, n: int, **fields) -> GroundTruth:
    """Vehicles level and at rest 100 m above the origin's terrain in the standard atmosphere,
    with any field overridden (scalars and single rows are broadcast to ``n`` rows)."""
    base = {
        "lat_deg": ORIGIN[0],
        "lon_deg": ORIGIN[1],
        "alt_amsl_m": ORIGIN[2] + 100.0,
        "alt_agl_m": 100.0,
        "vel_ned_mps": (0.0, 0.0, 0.0),
        "quat_wxyz": (1.0, 0.0, 0.0, 0.0),
        "rates_body_radps": (0.0, 0.0, 0.0),
        "specific_force_body_mps2": (0.0, 0.0, -STANDARD_GRAVITY_MPS2),
        "true_airspeed_mps": 0.0,
        "static_pressure_pa": 100_000.0,
        "temperature_k": 288.15,
        "air_density_kgpm3": 1.2,
    }
    base.update(fields)
    cols = {"vel_ned_mps": 3, "quat_wxyz": 4, "rates_body_radps": 3, "specific_force_body_mps2": 3}
    out = {}
    for name, value in base.items():
        shape = (n, cols[name]) if name in cols else (n,)
        out[name] = np.broadcast_to(np.asarray(value, dtype=float), shape).copy()
    t = GroundTruth(time_s=time_s, **out)
    t.check()
    return t


def at(base: GroundTruth, time_s: float) -> GroundTruth:
    """The same truth at another instant (no arrays copied)."""
    return dataclasses.replace(base, time_s=time_s)


def allan_deviation(samples: np.ndarray, rate_hz: float, taus_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of a rate signal sampled at ``rate_hz`` (IEEE Std 952).

    ``samples`` is ``(time, ...)``: every trailing column gets its own curve. Returns the
    ``taus`` actually used (whole numbers of samples) and the deviations ``(len(taus), ...)``.
    """
    x = np.asarray(samples, dtype=float)
    theta = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)]) / rate_hz  # integrated signal
    ms = np.unique(np.maximum(1, np.round(np.asarray(taus_s) * rate_hz).astype(int)))
    ms = ms[ms <= (len(x) - 1) // 2]
    out = []
    for m in ms:
        tau = m / rate_hz
        d = theta[2 * m :] - 2.0 * theta[m:-m] + theta[: -2 * m]
        out.append(np.sqrt(np.mean(d * d, axis=0) / (2.0 * tau * tau)))
    return ms / rate_hz, np.array(out)


def fit_white_and_random_walk(taus_s: np.ndarray, adev: np.ndarray) -> tuple[float, float]:
    """Least-squares fit of ``σ²(τ) = N²/τ + K²τ/3`` (white noise N, rate random walk K),
    weighted by relative error; returns ``(N, K)``."""
    a = np.stack([1.0 / taus_s, taus_s / 3.0], axis=1) / (adev**2)[:, None]
    coef, *_ = np.linalg.lstsq(a, np.ones_like(taus_s), rcond=None)
    return float(np.sqrt(max(coef[0], 0.0))), float(np.sqrt(max(coef[1], 0.0)))
