"""Fixed radio sites (ground stations, jammers): a scenario point and a height above the ground.

A site is given like a zone point (``north_m``/``east_m`` about the origin, or
``lat_deg``/``lon_deg``, ``schema.sensors.ZonePoint``) with its antenna ``height_m`` above
the terrain under it; :func:`site_position` places the antenna in both frames
(``frames`` conversions) on the scenario's ground.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from imflysim.frames import geodetic_to_ned, ned_to_geodetic
from imflysim.schema.sensors import ZonePoint

if TYPE_CHECKING:
    from imflysim.datalink.terrain import Ground


@dataclass(frozen=True)
class SitePosition:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    height_agl_m: float
    north_m: float
    east_m: float
    down_m: float


def site_position(
    point: ZonePoint, height_m: float, origin: tuple[float, float, float], ground: Ground
) -> SitePosition:
    """The antenna of a site ``height_m`` above the ground at ``point``."""
    if point.lat_deg is not None and point.lon_deg is not None:
        lat, lon = point.lat_deg, point.lon_deg
        north0, east0, _ = geodetic_to_ned(lat, lon, 0.0, *origin)
    else:
        assert point.north_m is not None and point.east_m is not None, "a zone point is one pair (schema)"
        north0, east0 = point.north_m, point.east_m
        lat, lon, _ = ned_to_geodetic(point.north_m, point.east_m, 0.0, *origin)
    lat, lon = float(lat), float(lon)
    ground_m = float(np.asarray(ground.elevation_m(np.array([float(north0)]), np.array([float(east0)])))[0])
    alt = ground_m + height_m
    north, east, down = geodetic_to_ned(lat, lon, alt, *origin)
    return SitePosition(lat, lon, alt, float(height_m), float(north), float(east), float(down))
