"""Units and reference frames, in one place.

Conventions (docs/conventions.md): SI units everywhere outside ``physics/``; geodetic
positions on WGS-84 (degrees, metres above mean sea level); local frames are NED
(north-east-down) or ENU (east-north-up) about a geodetic origin; body frame is FRD;
quaternions are ``(w, x, y, z)`` rotating body vectors into NED; Euler angles are
3-2-1 (yaw, pitch, roll) in radians unless the name says ``_deg``.

**The one projection.** Every local position in IMFlySim — the snapshot and the REST
API, the referee's scene, scenario layouts and missions, the autopilot, MAVLink's
LOCAL_POSITION_NED and offboard setpoints — is a :class:`LocalFrame`: the WGS-84
tangent plane at a geodetic origin (ECEF difference rotated into north, east, down;
pymap3d's ``geodetic2ned``). Altitudes AMSL are used as the ellipsoid heights, alike
everywhere. Frames with different origins are related exactly by :class:`FrameChange`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import pymap3d
import pymap3d.vincenty
from pymap3d.ecef import geodetic2ecef

FT_TO_M = 0.3048
M_TO_FT = 1.0 / FT_TO_M
KT_TO_MPS = 1852.0 / 3600.0
MPS_TO_KT = 1.0 / KT_TO_MPS
LBF_TO_N = 4.4482216152605
SLUG_FT3_TO_KG_M3 = 515.378818
STANDARD_GRAVITY_MPS2 = 9.80665

_ELLIPSOID = pymap3d.Ellipsoid.from_name("wgs84")
WGS84_A_M, WGS84_B_M = _ELLIPSOID.semimajor_axis, _ELLIPSOID.semiminor_axis
WGS84_E2 = _ELLIPSOID.eccentricity**2
"""The first eccentricity squared (as :func:`ned_offset_to_geodetic` computes it; the GPS model's kernel reads it)."""
WGS84_E_M = math.sqrt(WGS84_A_M**2 - WGS84_B_M**2)
POLE_BETA_RAD = math.pi / 2 - float(np.finfo(float).eps)
"""WGS-84's semi-axes and linear eccentricity (m), and the reduced latitude beyond which a point is at a pole: the
constants of :func:`ecef_to_geodetic`, public for the compiled kernels that repeat its operations."""


def ecef_to_geodetic(x, y, z):
    """ECEF metres → WGS-84 ``(lat_deg, lon_deg, alt_m)`` (scalars or arrays): pymap3d's ``ecef2geodetic``
    (You 2000, without iterations), the same operations in the same order, so the same values bit for bit,
    without its masked copies: a third of its cost on a swarm's 100 points (the estimate's geodetic output
    each snapshot, docs/benchmarks.md §9). The poles, the Earth's axis and its centre are taken by ``np.where``
    (tests/test_frames.py holds it to pymap3d everywhere)."""
    x, y, z = np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.asarray(z, dtype=float)
    a, b, e = WGS84_A_M, WGS84_B_M, WGS84_E_M
    r = np.sqrt(x**2 + y**2 + z**2)
    u = np.sqrt(0.5 * (r**2 - e**2) + 0.5 * np.hypot(r**2 - e**2, 2 * e * z))  # eqn. 4a
    hxy = np.hypot(x, y)
    hue = np.hypot(u, e)
    degenerate = (np.abs(u) <= 1e-8) | (np.abs(hxy) <= 1e-8)  # pymap3d's isclose(·, 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.arctan(hue / u * z / hxy)  # eqn. 4b
        beta = beta + ((b * u - a * hue + e**2) * np.sin(beta)) / (a * hue * 1 / np.cos(beta) - e**2 * np.cos(beta))
    if degenerate.any():
        axis = np.where(np.abs(z) <= 1e-8, 0.0, np.where(z > 0, math.pi / 2, -math.pi / 2))
        beta = np.where(degenerate, axis, beta)
    lat = np.arctan(a / b * np.tan(beta))  # eqn. 4c
    lat = np.where(beta >= POLE_BETA_RAD, math.pi / 2, lat)
    lat = np.where(beta <= -POLE_BETA_RAD, -math.pi / 2, lat)
    lon = np.arctan2(y, x)
    cos_beta = np.cos(beta)
    cos_beta = np.where(beta >= POLE_BETA_RAD, 0, cos_beta)
    cos_beta = np.where(beta <= -POLE_BETA_RAD, 0, cos_beta)
    alt = np.hypot(z - b * np.sin(beta), hxy - a * cos_beta)  # eqn. 7
    inside = x**2 / a**2 + y**2 / a**2 + z**2 / b**2 < 1
    alt = np.where(inside, -alt, alt)[()]  # a scalar for scalars, as pymap3d gives
    return np.degrees(lat), np.degrees(lon), alt


def _vectors(*values) -> bool:
    """All 1-D float64 arrays of one length (the compiled path of :meth:`LocalFrame.ned`)."""
    first = values[0]
    if type(first) is not np.ndarray or first.ndim != 1 or first.dtype != np.float64:
        return False
    return all(type(v) is np.ndarray and v.dtype == np.float64 and v.shape == first.shape for v in values[1:])


_A2_M2 = WGS84_A_M**2
_B_OVER_A_2 = (WGS84_B_M / WGS84_A_M) ** 2


@functools.cache
def _ecef_ned_kernel():
    """The compiled arithmetic of :meth:`LocalFrame.ned` on vectors, built (or loaded from numba's disk cache) at
    the first use: a process that never projects an array does not import numba for it.

    pymap3d's ``geodetic2ecef`` after its sines, cosines and hypot (numpy's, given), then the ECEF difference
    rotated into north, east, down: the products and sums of the numpy branch, in its order, so the two agree bit
    for bit (tests/test_step_path.py). That chain was ≈ 30 numpy calls, most of an environment's observation of
    one node (docs/benchmarks.md §17). One signature (read-only vectors of any layout) takes every caller's."""
    import numba  # noqa: PLC0415 (the first vector projection pays numba's import, not every importer of frames)

    vector = numba.types.Array(numba.types.float64, 1, "A", readonly=True)
    triple = numba.types.UniTuple(numba.types.float64, 3)

    @numba.njit((vector, vector, vector, vector, vector, vector, triple, numba.types.UniTuple(triple, 3)), cache=True)
    def ecef_ned(hypot, alt_m, cos_lat, sin_lat, cos_lon, sin_lon, ecef0, rows):
        n = hypot.shape[0]
        north, east, down = np.empty(n), np.empty(n), np.empty(n)
        (a, b, c), (d, e, _), (g, h, i) = rows
        for k in range(n):
            radius = _A2_M2 / hypot[k]
            dx = (radius + alt_m[k]) * cos_lat[k] * cos_lon[k] - ecef0[0]
            dy = (radius + alt_m[k]) * cos_lat[k] * sin_lon[k] - ecef0[1]
            dz = (radius * _B_OVER_A_2 + alt_m[k]) * sin_lat[k] - ecef0[2]
            north[k] = a * dx + b * dy + c * dz
            east[k] = d * dx + e * dy
            down[k] = g * dx + h * dy + i * dz
        return north, east, down

    return ecef_ned


@dataclass(frozen=True)
class LocalFrame:
    """A local NED frame: the WGS-84 tangent plane at ``(lat_deg, lon_deg, alt_m)``.

    ``ned`` and ``geodetic`` take scalars or numpy arrays (plain ufuncs, so they keep the
    GIL on the simulation thread, docs/architecture.md). Down is along the origin's
    vertical: a point at the origin's altitude ``d`` metres away lies ``d²/2R`` below the
    plane (3 cm at 600 m, 0.8 m at 3.2 km). A frame pickles as its three numbers.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    """Origin altitude AMSL, metres."""
    _ecef: tuple[float, float, float] = field(init=False, repr=False, compare=False)
    _rows: tuple[tuple[float, float, float], ...] = field(init=False, repr=False, compare=False)
    """ECEF → NED rotation, row by row (north, east, down)."""

    def __post_init__(self):
        for name in ("lat_deg", "lon_deg", "alt_m"):
            value = getattr(self, name)
            try:
                number = float(value)
            except (TypeError, ValueError):
                number = math.nan
            if not math.isfinite(number):
                raise ValueError(f"local frame origin: {name} = {value!r} is not a finite number")
            object.__setattr__(self, name, number)
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"local frame origin: lat_deg = {self.lat_deg} is outside -90..90")
        x0, y0, z0 = geodetic2ecef(self.lat_deg, self.lon_deg, self.alt_m, _ELLIPSOID)
        lat, lon = math.radians(self.lat_deg), math.radians(self.lon_deg)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        object.__setattr__(self, "_ecef", (float(x0), float(y0), float(z0)))
        object.__setattr__(self, "_rows", ((-sl * co, -sl * so, cl), (-so, co, 0.0), (-cl * co, -cl * so, -sl)))

    def __reduce__(self):
        return (LocalFrame, (self.lat_deg, self.lon_deg, self.alt_m))

    @property
    def ecef_origin_m(self) -> tuple[float, float, float]:
        """The origin in ECEF (m): what :meth:`ned` subtracts before it rotates."""
        return self._ecef

    @property
    def ecef_to_ned_rows(self) -> tuple[tuple[float, float, float], ...]:
        """The rows of the rotation from ECEF to this frame's north, east, down (what :meth:`ned` multiplies by)."""
        return self._rows

    @property
    def origin(self) -> tuple[float, float, float]:
        """``(lat_deg, lon_deg, alt_m)``."""
        return (self.lat_deg, self.lon_deg, self.alt_m)

    def ned(self, lat_deg, lon_deg, alt_m):
        """Geodetic point(s) → ``(north_m, east_m, down_m)`` in this frame."""
        if _vectors(lat_deg, lon_deg, alt_m):  # the arithmetic of the branch below in one compiled call
            lat, lon = np.radians(lat_deg), np.radians(lon_deg)
            cos_lat, sin_lat = np.cos(lat), np.sin(lat)
            hypot = np.hypot(WGS84_A_M * cos_lat, WGS84_B_M * sin_lat)
            return _ecef_ned_kernel()(hypot, alt_m, cos_lat, sin_lat, np.cos(lon), np.sin(lon), self._ecef, self._rows)
        x, y, z = geodetic2ecef(lat_deg, lon_deg, alt_m, _ELLIPSOID)
        x0, y0, z0 = self._ecef
        dx, dy, dz = x - x0, y - y0, z - z0
        (a, b, c), (d, e, _), (g, h, i) = self._rows
        return a * dx + b * dy + c * dz, d * dx + e * dy, g * dx + h * dy + i * dz

    def geodetic(self, north_m, east_m, down_m):
        """``(north_m, east_m, down_m)`` in this frame → geodetic ``(lat_deg, lon_deg, alt_m)``."""
        (a, b, c), (d, e, f), (g, h, i) = self._rows
        x0, y0, z0 = self._ecef
        x = x0 + a * north_m + d * east_m + g * down_m  # the transposed rotation
        y = y0 + b * north_m + e * east_m + h * down_m
        z = z0 + c * north_m + f * east_m + i * down_m
        return ecef_to_geodetic(x, y, z)

    def change_to(self, other: LocalFrame) -> FrameChange:
        """The exact map from NED in this frame to NED in ``other``."""
        src, dst = self._rows, other._rows
        # NED_other = R_other · (R_selfᵀ · NED_self + ECEF_self − ECEF_other)
        m = tuple(tuple(sum(dst[r][k] * src[c][k] for k in range(3)) for c in range(3)) for r in range(3))
        delta = tuple(s - o for s, o in zip(self._ecef, other._ecef))
        t = tuple(sum(dst[r][k] * delta[k] for k in range(3)) for r in range(3))
        return FrameChange(m, t)  # type: ignore[arg-type]


@dataclass(frozen=True)
class FrameChange:
    """NED in one :class:`LocalFrame` → NED in another: a rotation and an offset (exact:
    both frames are rigid transforms of ECEF). Scalars or arrays."""

    rotation: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
    offset_m: tuple[float, float, float]

    def apply(self, north_m, east_m, down_m):
        (a, b, c), (d, e, f), (g, h, i) = self.rotation
        tn, te, td = self.offset_m
        return (
            a * north_m + b * east_m + c * down_m + tn,
            d * north_m + e * east_m + f * down_m + te,
            g * north_m + h * east_m + i * down_m + td,
        )

    def rotate(self, north, east, down):
        """A vector (a velocity) re-expressed in the other frame's axes."""
        (a, b, c), (d, e, f), (g, h, i) = self.rotation
        return (a * north + b * east + c * down, d * north + e * east + f * down, g * north + h * east + i * down)


def geodetic_to_ned(lat_deg, lon_deg, alt_m, lat0_deg, lon0_deg, alt0_m):
    """Geodetic point(s) to NED metres about the origin (accepts scalars or arrays)."""
    return LocalFrame(lat0_deg, lon0_deg, alt0_m).ned(lat_deg, lon_deg, alt_m)


def ned_to_geodetic(north_m, east_m, down_m, lat0_deg, lon0_deg, alt0_m):
    """NED metres about the origin to geodetic ``(lat_deg, lon_deg, alt_m)``."""
    return LocalFrame(lat0_deg, lon0_deg, alt0_m).geodetic(north_m, east_m, down_m)


def ned_offset_to_geodetic(north_m, east_m, down_m, lat_deg, lon_deg, alt_m):
    """Geodetic point(s) moved by small NED offsets (metres), with the WGS-84 radii of
    curvature at each point: it agrees with :func:`ned_to_geodetic` to micrometres for
    offsets of metres and to millimetres for tens of metres (the tangent plane leaves a
    parallel by d²·tan(lat)/2R), at a fraction of its cost (sensor errors)."""
    a, e2 = _ELLIPSOID.semimajor_axis, _ELLIPSOID.eccentricity**2
    lat = np.radians(lat_deg)
    s = np.sin(lat)
    w = np.sqrt(1.0 - e2 * s * s)
    prime_vertical = a / w
    meridian = a * (1.0 - e2) / (w * w * w)
    return (
        lat_deg + np.degrees(np.asarray(north_m) / (meridian + alt_m)),
        lon_deg + np.degrees(np.asarray(east_m) / ((prime_vertical + alt_m) * np.cos(lat))),
        alt_m - np.asarray(down_m),
    )


def surface_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Distance along the WGS-84 ellipsoid between two points (Vincenty, via pymap3d), metres.

    What PX4's distance checks mean by "how far" (MIS_DIST_1WP); the local frame's horizontal
    offset is a tangent-plane projection and falls short of it far from the origin."""
    dist_m, _ = pymap3d.vincenty.vdist(lat1_deg, lon1_deg, lat2_deg, lon2_deg, ell=_ELLIPSOID)
    return float(dist_m)


def geodetic_to_enu(lat_deg, lon_deg, alt_m, lat0_deg, lon0_deg, alt0_m):
    """Geodetic point(s) to ENU metres about the origin."""
    n, e, d = geodetic_to_ned(lat_deg, lon_deg, alt_m, lat0_deg, lon0_deg, alt0_m)
    return e, n, -d


def enu_to_geodetic(east_m, north_m, up_m, lat0_deg, lon0_deg, alt0_m):
    """ENU metres about the origin to geodetic ``(lat_deg, lon_deg, alt_m)``."""
    return ned_to_geodetic(north_m, east_m, -up_m, lat0_deg, lon0_deg, alt0_m)


def euler_to_quat(roll_rad, pitch_rad, yaw_rad):
    """3-2-1 Euler angles to the body→NED quaternion ``(w, x, y, z)`` (scalars or arrays)."""
    cr, sr = np.cos(np.multiply(roll_rad, 0.5)), np.sin(np.multiply(roll_rad, 0.5))
    cp, sp = np.cos(np.multiply(pitch_rad, 0.5)), np.sin(np.multiply(pitch_rad, 0.5))
    cy, sy = np.cos(np.multiply(yaw_rad, 0.5)), np.sin(np.multiply(yaw_rad, 0.5))
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Body→NED quaternion ``(w, x, y, z)`` to 3-2-1 Euler ``(roll, pitch, yaw)`` radians."""
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_multiply(a, b):
    """Hamilton product ``a ⊗ b`` of ``(w, x, y, z)`` quaternions (scalars or arrays)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


_S = math.sqrt(0.5)
_Q_NED_TO_ENU = (0.0, _S, _S, 0.0)  # 180° about (north + east)/√2: swaps N/E, flips down
_Q_FLU_TO_FRD = (0.0, 1.0, 0.0, 0.0)  # 180° about body x


def quat_ned_to_enu(w, x, y, z):
    """Re-express a body(FRD)→NED quaternion as body(FLU)→ENU (the 3D viewer's frame).

    Accepts scalars or numpy arrays: ``q_enu = q(NED→ENU) ⊗ q_ned ⊗ q(FLU→FRD)``.
    """
    return quat_multiply(quat_multiply(_Q_NED_TO_ENU, (w, x, y, z)), _Q_FLU_TO_FRD)


def wrap_pi(angle_rad):
    """Wrap radians into [-pi, pi)."""
    return (np.asarray(angle_rad) + math.pi) % (2 * math.pi) - math.pi


def quat_rotate_body_to_ned(quat_wxyz, vec_body):
    """Rotate body(FRD) vectors into NED by body→NED quaternions; rows are vehicles.

    ``quat_wxyz`` is ``(n, 4)``, ``vec_body`` ``(n, 3)``; plain ufuncs (no matrix
    products), so a call never lets go of the GIL (docs/architecture.md).
    """
    return _quat_rotate(quat_wxyz, vec_body, 1.0)


def quat_rotate_ned_to_body(quat_wxyz, vec_ned):
    """Rotate NED vectors into the body(FRD) frame: the inverse of :func:`quat_rotate_body_to_ned`."""
    return _quat_rotate(quat_wxyz, vec_ned, -1.0)


def _quat_rotate(q, v, sign: float):
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w, x, y, z = q[..., 0], sign * q[..., 1], sign * q[..., 2], sign * q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    # v' = v + 2 w (u × v) + 2 u × (u × v), u = (x, y, z)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty(np.broadcast_shapes(q.shape[:-1], v.shape[:-1]) + (3,))
    out[..., 0] = vx + w * tx + (y * tz - z * ty)
    out[..., 1] = vy + w * ty + (z * tx - x * tz)
    out[..., 2] = vz + w * tz + (x * ty - y * tx)
    return out
