"""The EKF estimate's assembly as one compiled kernel over a group's vehicles (numba).

After :func:`~imflysim.autopilot.ekf_kernel.ekf_step`, :meth:`~imflysim.autopilot.estimator.EkfEstimator.estimate`
turns the filter's state into the :class:`~imflysim.autopilot.estimator.Estimate` the autopilot flies on: the
position's geodetic coordinates (the group's :class:`~imflysim.frames.LocalFrame` back to WGS-84), the airspeed
(the latest fresh reading, or the ground speed without an airspeed sensor), the terrain datum taken when a vehicle
aligns on its gear, the height above the terrain, and copies of the filter's outputs. That was ≈ 45 numpy calls a
snapshot (≈ 25 of them ``frames.ecef_to_geodetic``), their cost numpy's per-call overhead on a group of one row
(docs/benchmarks.md §17, "The autopilot's per-snapshot cost"). Here it is one call.

Written in the numpy code's order of operations (``frames.LocalFrame.geodetic`` and ``frames.ecef_to_geodetic``,
``estimator.py``'s ``np.where`` chains), with ``math``'s functions where numpy's ufuncs were (the same libm on the
machines we run: tests/test_estimate_kernel.py compares the bytes with the numpy formulas). Cached on disk and
holding the GIL, as ekf_kernel.py is.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from imflysim import frames
from imflysim.autopilot.ekf_kernel import EARTH_RADIUS_M

ELLIPSOID_CONSTANTS = np.array(
    [
        frames.WGS84_A_M,
        frames.WGS84_B_M,
        frames.WGS84_E_M,
        frames.WGS84_E_M**2,
        frames.WGS84_A_M / frames.WGS84_B_M,
        frames.WGS84_A_M**2,
        frames.WGS84_B_M**2,
        frames.POLE_BETA_RAD,
    ]
)
"""WGS-84 as :func:`ecef_to_geodetic_at` takes it: ``frames``' semi-axes a, b and linear eccentricity e, then the
constants its numpy formula folds in Python (e², a/b, a², b²) and the pole's β."""


@numba.njit(cache=True, error_model="numpy")
def ecef_to_geodetic_at(
    x: float,
    y: float,
    z: float,
    a: float,
    b: float,
    e: float,
    e2: float,
    a_over_b: float,
    a2: float,
    b2: float,
    pole_beta: float,
) -> tuple[float, float, float]:
    """``frames.ecef_to_geodetic`` of one point (You 2000, as pymap3d): the same operations in the same order.
    ``a``, ``b``, ``e`` are the ellipsoid's semi-axes and linear eccentricity, ``e2``, ``a_over_b``, ``a2``, ``b2``
    the Python constants the numpy formula folds (``e**2``, ``a / b``, ``a**2``, ``b**2``)."""  # fmt: skip
    r = math.sqrt(x * x + y * y + z * z)
    u = math.sqrt(0.5 * (r * r - e2) + 0.5 * math.hypot(r * r - e2, 2 * e * z))
    hxy = math.hypot(x, y)
    hue = math.hypot(u, e)
    if abs(u) <= 1e-8 or abs(hxy) <= 1e-8:  # the Earth's axis or its centre (pymap3d's isclose(·, 0))
        beta = 0.0 if abs(z) <= 1e-8 else (math.pi / 2 if z > 0 else -math.pi / 2)
    else:
        beta = math.atan(hue / u * z / hxy)
        beta = beta + ((b * u - a * hue + e2) * math.sin(beta)) / (a * hue * 1 / math.cos(beta) - e2 * math.cos(beta))
    lat = math.atan(a_over_b * math.tan(beta))
    cos_beta = math.cos(beta)
    if beta >= pole_beta:
        lat, cos_beta = math.pi / 2, 0.0
    elif beta <= -pole_beta:
        lat, cos_beta = -math.pi / 2, 0.0
    lon = math.atan2(y, x)
    alt = math.hypot(z - b * math.sin(beta), hxy - a * cos_beta)
    if x * x / a2 + y * y / a2 + z * z / b2 < 1:
        alt = -alt
    return math.degrees(lat), math.degrees(lon), alt


_T = numba.types
_F1, _F2, _F3, _B1 = _T.float64[::1], _T.float64[:, ::1], _T.float64[:, :, ::1], _T.boolean[::1]
"""The kernels' array types: C-contiguous and writable (the filter's state, the sensing's inputs, the group's rows)."""

_A2_M2 = frames.WGS84_A_M**2
_B_OVER_A_2 = (frames.WGS84_B_M / frames.WGS84_A_M) ** 2
"""The constants ``frames.LocalFrame.ned`` folds in Python."""


@numba.njit(cache=True)
def ned_at(lat_deg: float, lon_deg: float, alt_m: float, ecef0: np.ndarray, rot: np.ndarray, out: np.ndarray) -> None:
    """``LocalFrame.ned`` of one point (its radians, sines, cosines and hypot, then its compiled products and sums,
    in their order) into ``out`` (north, east, down); ``ecef0`` and ``rot`` are the frame's origin in ECEF and its
    ECEF → NED rotation. The environments' view kernel projects with it too."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    cos_lat, sin_lat = math.cos(lat), math.sin(lat)
    radius = _A2_M2 / math.hypot(frames.WGS84_A_M * cos_lat, frames.WGS84_B_M * sin_lat)
    dx = (radius + alt_m) * cos_lat * math.cos(lon) - ecef0[0]
    dy = (radius + alt_m) * cos_lat * math.sin(lon) - ecef0[1]
    dz = (radius * _B_OVER_A_2 + alt_m) * sin_lat - ecef0[2]
    out[0] = rot[0, 0] * dx + rot[0, 1] * dy + rot[0, 2] * dz
    out[1] = rot[1, 0] * dx + rot[1, 1] * dy
    out[2] = rot[2, 0] * dx + rot[2, 1] * dy + rot[2, 2] * dz


@numba.njit(_F2(_F2, _B1, _F1, _F2), cache=True)
def fixes_ned(lla: np.ndarray, fresh: np.ndarray, ecef0: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """The GPS fixes ``lla`` (n, 3: latitude, longitude, altitude AMSL) in the filter's frame, every row when some
    fix is ``fresh`` (the filter reads only those), else a copy of ``lla`` as it is."""
    n = lla.shape[0]
    out = lla.copy()
    some = False
    for k in range(n):
        some = some or fresh[k]
    if some:
        for k in range(n):
            ned_at(lla[k, 0], lla[k, 1], lla[k, 2], ecef0, rot, out[k])
    return out


SCALARS = ("lat_deg", "lon_deg", "alt_amsl_m", "airspeed", "agl", "pos_h_std_m", "pos_v_std_m")
"""The rows of :func:`ekf_estimate`'s (7, n) float block, in order."""
VECTORS = ("pos", "vel", "euler", "rates")
"""The (n, 3) planes of its (4, n, 3) block."""
FLAGS = ("valid", "pos_valid", "initialised")
"""The rows of its (3, n) bool block (converged, horizontal position valid, aligned)."""


@numba.njit(
    _T.Tuple((_F2, _F3, _T.boolean[:, ::1]))(
        _T.float64, _T.float64, _F1, _F2, _F1, _F2, _T.int64, _T.int64, _B1, _T.boolean, _B1, _F1,
        _F2, _F2, _F2, _F2, _B1, _F1, _B1, _B1, _F3, _B1, _F1, _F1,
    ),
    cache=True,
)  # fmt: skip
def ekf_estimate(
    time_s: float,
    frame_alt_m: float,
    ecef0: np.ndarray,
    rows: np.ndarray,
    ellipsoid: np.ndarray,
    states: np.ndarray,
    alt_col: int,
    agl_col: int,
    on_ground: np.ndarray,
    has_inputs: bool,
    airspeed_fresh: np.ndarray,
    ias: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    euler: np.ndarray,
    rates: np.ndarray,
    aligned: np.ndarray,
    aligned_s: np.ndarray,
    converged: np.ndarray,
    pos_valid: np.ndarray,
    cov: np.ndarray,
    use_truth: np.ndarray,
    # state (updated in place)
    airspeed_mps: np.ndarray,
    terrain_datum_m: np.ndarray,
):
    """Every vehicle's estimate from the filter's state (see module docstring), in three new blocks: (7, n) float64
    rows :data:`SCALARS` (latitude, longitude, altitude AMSL, airspeed, height above the terrain, and the 1σ
    horizontal and vertical position deviations √(σ²_n + σ²_e) and σ_d from ``cov``, 0 where a row flies on truth:
    ``use_truth``), (4, n, 3) float64 planes :data:`VECTORS` (copies of the filter's position, velocity, Euler angles,
    rates) and (3, n) bool rows :data:`FLAGS` (copies of converged, position-valid, aligned). Each row and plane of a
    block is C-contiguous (the estimate's columns are views of them: three arrays to box, not fourteen).
    ``ecef0`` is the frame's origin in ECEF, ``rows`` its ECEF → NED rotation (3 × 3), ``ellipsoid`` the constants of
    :func:`ecef_to_geodetic_at` in its order (a, b, e, e², a/b, a², b², the pole's β). ``has_inputs`` false: no
    sensor data this step (no airspeed reading either). One explicit signature (C-contiguous writable arrays, as the
    estimator's are): ``make setup`` compiles it."""
    n = p.shape[0]
    scalars = np.empty((7, n))
    vectors = np.empty((4, n, 3))
    flags = np.empty((3, n), dtype=np.bool_)
    a, b, e, e2, a_over_b, a2, b2, pole_beta = (
        ellipsoid[0], ellipsoid[1], ellipsoid[2], ellipsoid[3], ellipsoid[4], ellipsoid[5], ellipsoid[6], ellipsoid[7]
    )  # fmt: skip
    for k in range(n):
        has_air = False
        if has_inputs:
            has_air = np.isfinite(ias[k])
            if airspeed_fresh[k] and has_air:
                airspeed_mps[k] = ias[k]
        alt_amsl_m = states[k, alt_col]
        if aligned[k] and aligned_s[k] == time_s and on_ground[k]:  # aligned on its gear this step: the datum
            p0, p1 = p[k, 0], p[k, 1]
            terrain_datum_m[k] = frame_alt_m - p[k, 2] + (p0 * p0 + p1 * p1) / (2 * EARTH_RADIUS_M) - alt_amsl_m
        # the position back to WGS-84 (LocalFrame.geodetic: the transposed rotation, then ecef_to_geodetic)
        north, east, down = p[k, 0], p[k, 1], p[k, 2]
        x = ecef0[0] + rows[0, 0] * north + rows[1, 0] * east + rows[2, 0] * down
        y = ecef0[1] + rows[0, 1] * north + rows[1, 1] * east + rows[2, 1] * down
        z = ecef0[2] + rows[0, 2] * north + rows[1, 2] * east + rows[2, 2] * down
        lat, lon, alt = ecef_to_geodetic_at(x, y, z, a, b, e, e2, a_over_b, a2, b2, pole_beta)
        scalars[0, k], scalars[1, k], scalars[2, k] = lat, lon, alt
        ground = alt_amsl_m - states[k, agl_col] + terrain_datum_m[k]
        scalars[3, k] = airspeed_mps[k] if has_air else math.hypot(v[k, 0], v[k, 1])
        scalars[4, k] = alt - ground
        scalars[5, k] = 0.0 if use_truth[k] else math.sqrt(cov[k, 0, 0] + cov[k, 1, 1])
        scalars[6, k] = 0.0 if use_truth[k] else math.sqrt(cov[k, 2, 2])
        for i in range(3):
            vectors[0, k, i] = p[k, i]
            vectors[1, k, i] = v[k, i]
            vectors[2, k, i] = euler[k, i]
            vectors[3, k, i] = rates[k, i]
        flags[0, k] = converged[k]
        flags[1, k] = pos_valid[k]
        flags[2, k] = aligned[k]
    return scalars, vectors, flags


@numba.njit(
    _T.Tuple((_F2, _F3, _T.boolean[:, ::1]))(
        _F2, _T.int64, _T.int64, _T.int64, _T.int64, _T.int64, _T.int64, _T.int64, _T.int64, _F1, _F2
    ),
    cache=True,
)  # fmt: skip
def truth_estimate(
    states: np.ndarray,
    lat_col: int,
    lon_col: int,
    alt_col: int,
    vel_col: int,
    euler_col: int,
    rates_col: int,
    airspeed_col: int,
    agl_col: int,
    ecef0: np.ndarray,
    rot: np.ndarray,
):
    """Ground truth's estimate (``estimator: truth``) in :func:`ekf_estimate`'s three blocks: the state rows' latitude,
    longitude, altitude, airspeed and height above the terrain (deviations 0), their position in the frame
    (:func:`ned_at`: ``LocalFrame.ned``'s bits), velocity, Euler angles and rates (three columns each from
    ``vel_col``, ``euler_col``, ``rates_col``), valid where the position is finite, position valid and aligned.
    Copies, not views of the rows: the snapshot's estimate table shares them as the EKF's."""
    n = states.shape[0]
    scalars = np.empty((7, n))
    vectors = np.empty((4, n, 3))
    flags = np.empty((3, n), dtype=np.bool_)
    for k in range(n):
        lat, lon, alt = states[k, lat_col], states[k, lon_col], states[k, alt_col]
        scalars[0, k], scalars[1, k], scalars[2, k] = lat, lon, alt
        scalars[3, k] = states[k, airspeed_col]
        scalars[4, k] = states[k, agl_col]
        scalars[5, k] = 0.0
        scalars[6, k] = 0.0
        pos = vectors[0, k]
        ned_at(lat, lon, alt, ecef0, rot, pos)
        for i in range(3):
            vectors[1, k, i] = states[k, vel_col + i]
            vectors[2, k, i] = states[k, euler_col + i]
            vectors[3, k, i] = states[k, rates_col + i]
        flags[0, k] = np.isfinite(pos[0]) and np.isfinite(pos[1]) and np.isfinite(pos[2])
        flags[1, k] = True
        flags[2, k] = True
    return scalars, vectors, flags
