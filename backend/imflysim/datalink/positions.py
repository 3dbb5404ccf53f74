"""Where the nodes are, in the frames the data link needs: local NED and geodetic, and the
antenna height above the ground.

:class:`NodePositions` is built from either frame (``frames`` conversions about the
scenario origin) and the ground (``terrain.Ground``: the scenario's heightmap or flat ground): NED for distances and
directions (pymap3d's NED is an affine map of ECEF, so these are true straight-line
distances), geodetic for the terrain profile, height above ground for the two-ray model.
A node with a NaN position (crashed, not placed) neither sends nor hears.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imflysim.frames import geodetic_to_ned, ned_to_geodetic


def _column(values) -> np.ndarray:
    out = np.array(values, dtype=float, ndmin=1)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class NodePositions:
    north_m: np.ndarray
    east_m: np.ndarray
    down_m: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    height_agl_m: np.ndarray

    def __len__(self) -> int:
        return len(self.north_m)

    @staticmethod
    def from_geodetic(lat_deg, lon_deg, alt_amsl_m, origin: tuple[float, float, float], ground) -> NodePositions:
        """Positions from WGS-84 ``lat/lon/alt`` (``ground``: a ``terrain.Ground``, heights at local north/east)."""
        lat, lon, alt = (np.asarray(v, dtype=float) for v in (lat_deg, lon_deg, alt_amsl_m))
        if not lat.shape == lon.shape == alt.shape:
            raise ValueError(f"lat/lon/alt shapes differ: {lat.shape}, {lon.shape}, {alt.shape}")
        north, east, down = geodetic_to_ned(lat, lon, alt, *origin)
        agl = alt - np.asarray(ground.elevation_m(np.nan_to_num(north), np.nan_to_num(east)))
        return NodePositions(*(_column(v) for v in (north, east, down, lat, lon, alt, agl)))

    @staticmethod
    def from_frames(north_m, east_m, down_m, lat_deg, lon_deg, alt_amsl_m, ground) -> NodePositions:
        """Positions given in both frames (a snapshot has both: ``Snapshot.ned_m`` and its
        lat/lon/alt columns), so nothing is converted."""
        columns = [np.asarray(v, dtype=float) for v in (north_m, east_m, down_m, lat_deg, lon_deg, alt_amsl_m)]
        if len({c.shape for c in columns}) != 1:
            raise ValueError(f"position columns differ in shape: {[c.shape for c in columns]}")
        agl = columns[5] - np.asarray(ground.elevation_m(np.nan_to_num(columns[0]), np.nan_to_num(columns[1])))
        return NodePositions(*(_column(v) for v in (*columns, agl)))

    @staticmethod
    def from_ned(north_m, east_m, down_m, origin: tuple[float, float, float], ground) -> NodePositions:
        """Positions from local NED metres about ``origin``."""
        north, east, down = (np.asarray(v, dtype=float) for v in (north_m, east_m, down_m))
        if not north.shape == east.shape == down.shape:
            raise ValueError(f"north/east/down shapes differ: {north.shape}, {east.shape}, {down.shape}")
        lat, lon, alt = ned_to_geodetic(north, east, down, *origin)
        lat, lon, alt = (np.asarray(v, dtype=float) for v in (lat, lon, alt))
        agl = alt - np.asarray(ground.elevation_m(np.nan_to_num(north), np.nan_to_num(east)))
        return NodePositions(*(_column(v) for v in (north, east, down, lat, lon, alt, agl)))
