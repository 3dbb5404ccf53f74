"""An independent WGS-84 conversion for the tests: geodetic ↔ ECEF ↔ local NED.

Written out from the textbook definitions (the ellipsoid's a and f, the prime-vertical
radius, a fixed-point iteration for the inverse) with ``math`` only — no pymap3d, no
``imflysim.frames`` — so the tests can hold the simulator's one projection against code
it does not share. Heights are ellipsoid heights (the simulator uses AMSL altitudes as
such, docs/conventions.md). Scalars only.
"""

from __future__ import annotations

import math

A_M = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)


def to_ecef(lat_deg: float, lon_deg: float, h_m: float) -> tuple[float, float, float]:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    n = A_M / math.sqrt(1.0 - E2 * math.sin(lat) ** 2)
    return (
        (n + h_m) * math.cos(lat) * math.cos(lon),
        (n + h_m) * math.cos(lat) * math.sin(lon),
        (n * (1.0 - E2) + h_m) * math.sin(lat),
    )


def from_ecef(x: float, y: float, z: float) -> tuple[float, float, float]:
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - E2))
    h = 0.0
    for _ in range(20):
        n = A_M / math.sqrt(1.0 - E2 * math.sin(lat) ** 2)
        h = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1.0 - E2 * n / (n + h)))
    return math.degrees(lat), math.degrees(lon), h


def _axes(lat0_deg: float, lon0_deg: float):
    """North, east and down unit vectors of the origin, in ECEF."""
    lat, lon = math.radians(lat0_deg), math.radians(lon0_deg)
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return (-sl * co, -sl * so, cl), (-so, co, 0.0), (-cl * co, -cl * so, -sl)


def geodetic_to_ned(lat_deg, lon_deg, h_m, origin) -> tuple[float, float, float]:
    """``origin`` = (lat_deg, lon_deg, h_m)."""
    p, o = to_ecef(lat_deg, lon_deg, h_m), to_ecef(*origin)
    d = [a - b for a, b in zip(p, o)]
    return tuple(sum(u * v for u, v in zip(axis, d)) for axis in _axes(origin[0], origin[1]))  # type: ignore[return-value]


def ned_to_geodetic(north_m, east_m, down_m, origin) -> tuple[float, float, float]:
    o = to_ecef(*origin)
    north, east, down = _axes(origin[0], origin[1])
    p = [oc + north_m * nc + east_m * ec + down_m * dc for oc, nc, ec, dc in zip(o, north, east, down)]
    return from_ecef(*p)
