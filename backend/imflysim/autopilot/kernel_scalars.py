"""Scalar helpers the autopilot's numba kernels share (``ekf_kernel``, ``multicopter_kernel``, ``battery_kernel``).

Written out rather than ``min``/``max`` chains so that a NaN behaves as numpy's does in the numpy code the
kernels replaced.
"""

from __future__ import annotations

import numba


@numba.njit(cache=True)
def clip(a: float, lo: float, hi: float) -> float:
    """np.clip's semantics (a NaN stays NaN)."""
    if a < lo:
        return lo
    if a > hi:
        return hi
    return a


@numba.njit(cache=True)
def maximum(a: float, b: float) -> float:
    """np.maximum's semantics (a NaN in either wins, ties keep ``a``)."""
    if a >= b or a != a:
        return a
    return b
