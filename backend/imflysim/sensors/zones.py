"""GPS outage zones: where a receiver has no fix (urban canyon, jamming).

The scenario's ``environment.gps_outage_zones`` (``schema.sensors.GpsOutageZone``): a
circle or a polygon in the scenario's local NED frame (``frames.geodetic_to_ned`` about
the origin; vertices given as lat/lon are converted once) and an altitude band above
the terrain or above mean sea level. :meth:`OutageZones.contains` tests a group's
vehicles at once: a crossing-number test over the polygon edges, vectorised over the
vehicles.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.frames import geodetic_to_ned
from imflysim.schema.sensors import GpsOutageZone, ZoneAltitudeFrame, ZonePoint


@dataclass(frozen=True)
class _Zone:
    north_m: np.ndarray
    """Polygon vertices (or the circle's centre, one entry)."""
    east_m: np.ndarray
    radius_m: float | None
    alt_min_m: float
    alt_max_m: float
    agl: bool


class OutageZones:
    """The outage zones of a scenario about its origin ``(lat_deg, lon_deg, alt_m)``."""

    def __init__(self, specs: Sequence[GpsOutageZone], origin: tuple[float, float, float]):
        self.origin = origin
        self.zones = tuple(self._compile(z) for z in specs)

    def __bool__(self) -> bool:
        return bool(self.zones)

    def _point(self, p: ZonePoint) -> tuple[float, float]:
        if p.north_m is not None and p.east_m is not None:
            return p.north_m, p.east_m
        assert p.lat_deg is not None and p.lon_deg is not None, "a zone point is one pair (schema)"
        n, e, _ = geodetic_to_ned(p.lat_deg, p.lon_deg, self.origin[2], *self.origin)
        return float(n), float(e)

    def _compile(self, spec: GpsOutageZone) -> _Zone:
        points = [spec.circle.center] if spec.circle is not None else (spec.polygon or [])
        ne = np.array([self._point(p) for p in points])
        return _Zone(
            north_m=ne[:, 0],
            east_m=ne[:, 1],
            radius_m=spec.circle.radius_m if spec.circle is not None else None,
            alt_min_m=-np.inf if spec.alt_min_m is None else spec.alt_min_m,
            alt_max_m=np.inf if spec.alt_max_m is None else spec.alt_max_m,
            agl=spec.alt_frame == ZoneAltitudeFrame.AGL,
        )

    def contains(
        self, lat_deg: np.ndarray, lon_deg: np.ndarray, alt_amsl_m: np.ndarray, alt_agl_m: np.ndarray
    ) -> np.ndarray:
        """Which vehicles are inside some zone (shape and altitude band), as a bool array."""
        inside = np.zeros(np.shape(lat_deg), dtype=bool)
        if not self.zones:
            return inside
        north, east, _ = geodetic_to_ned(lat_deg, lon_deg, alt_amsl_m, *self.origin)
        north, east = np.asarray(north), np.asarray(east)
        for z in self.zones:
            alt = alt_agl_m if z.agl else alt_amsl_m
            in_band = (alt >= z.alt_min_m) & (alt <= z.alt_max_m)
            if z.radius_m is not None:
                in_shape = (north - z.north_m[0]) ** 2 + (east - z.east_m[0]) ** 2 <= z.radius_m**2
            else:
                in_shape = _in_polygon(north, east, z.north_m, z.east_m)
            inside |= in_band & in_shape
        return inside


def _in_polygon(north: np.ndarray, east: np.ndarray, poly_n: np.ndarray, poly_e: np.ndarray) -> np.ndarray:
    """Crossing-number point-in-polygon test (east as x, north as y), vectorised over points."""
    inside = np.zeros(north.shape, dtype=bool)
    k = len(poly_n)
    for a in range(k):
        b = (a + 1) % k
        na, ea, nb, eb = poly_n[a], poly_e[a], poly_n[b], poly_e[b]
        if na == nb:
            continue
        straddles = (na > north) != (nb > north)
        east_cross = ea + (north - na) * (eb - ea) / (nb - na)
        inside ^= straddles & (east < east_cross)
    return inside
