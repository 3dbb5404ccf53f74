"""Line of sight over terrain: does the ground (or the Earth's bulge) get between two radios?

The heightmap is an injected dependency: anything with ``height_amsl_m(lat_deg, lon_deg)``
vectorised over numpy arrays (:class:`Heightmap`; a plain function can be wrapped in
:class:`CallableHeightmap`; :class:`GridHeightmap` interpolates a regular grid). Without
one the ground is flat at the scenario's terrain elevation.

A path is profiled as ITU-R P.452 does: the ray's height above the ground at a fraction
``s`` of the way is ``lerp(h_a, h_b, s) − s(1−s)d²/(2kR)`` on an Earth of radius ``kR``
(k = 4/3 for standard refraction), sampled every ``sample_spacing_m`` over a heightmap
(lat/lon interpolated linearly between the ends) or, over flat ground, at the bulge's
highest point in closed form. The worst obstacle gives the Fresnel–Kirchhoff ν and the
knife-edge loss J(ν) (``diffraction`` mode), or blocks the path if it reaches the ray
(``block`` mode). Beyond the radio horizon the bulge itself is the obstacle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from imflysim.datalink.propagation import SPEED_OF_LIGHT_MPS, fresnel_nu, knife_edge_loss_db
from imflysim.schema.datalink import LineOfSightMode, LineOfSightSpec

EARTH_RADIUS_M = 6_371_000.0


class Heightmap(Protocol):
    def height_amsl_m(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        """Ground height above mean sea level at each point."""
        ...


@dataclass(frozen=True)
class FlatTerrain:
    elevation_m: float

    def height_amsl_m(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        return np.full(np.shape(lat_deg), self.elevation_m)


@dataclass(frozen=True)
class CallableHeightmap:
    """A heightmap from a function ``f(lat_deg, lon_deg) -> heights`` (vectorised)."""

    function: Callable[[np.ndarray, np.ndarray], np.ndarray]

    def height_amsl_m(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        return np.asarray(self.function(np.asarray(lat_deg), np.asarray(lon_deg)), dtype=float)


class GridHeightmap:
    """Heights on a regular latitude/longitude grid, bilinear in between, clamped at the edges.

    ``heights_m[i, j]`` is at ``(south_lat_deg + i·step_lat_deg, west_lon_deg + j·step_lon_deg)``.
    """

    def __init__(
        self, south_lat_deg: float, west_lon_deg: float, step_lat_deg: float, step_lon_deg: float, heights_m: np.ndarray
    ):
        heights = np.array(heights_m, dtype=float)
        if heights.ndim != 2 or min(heights.shape) < 2:
            raise ValueError(f"a grid heightmap needs a 2-D array of at least 2 × 2 heights, not {heights.shape}")
        if not np.isfinite(heights).all():
            raise ValueError("grid heights must be finite")
        if not (step_lat_deg > 0 and step_lon_deg > 0):
            raise ValueError("grid steps must be positive")
        self.south_lat_deg, self.west_lon_deg = float(south_lat_deg), float(west_lon_deg)
        self.step_lat_deg, self.step_lon_deg = float(step_lat_deg), float(step_lon_deg)
        self.heights_m = heights
        self.heights_m.flags.writeable = False

    def height_amsl_m(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        rows, cols = self.heights_m.shape
        y = np.clip((np.asarray(lat_deg) - self.south_lat_deg) / self.step_lat_deg, 0.0, rows - 1.0)
        x = np.clip((np.asarray(lon_deg) - self.west_lon_deg) / self.step_lon_deg, 0.0, cols - 1.0)
        i = np.minimum(y.astype(np.int64), rows - 2)
        j = np.minimum(x.astype(np.int64), cols - 2)
        fy, fx = y - i, x - j
        flat = self.heights_m.ravel()
        h00, h01 = flat[i * cols + j], flat[i * cols + j + 1]
        h10, h11 = flat[(i + 1) * cols + j], flat[(i + 1) * cols + j + 1]
        return (1 - fy) * ((1 - fx) * h00 + fx * h01) + fy * ((1 - fx) * h10 + fx * h11)


@dataclass(frozen=True)
class PathObstruction:
    """Per path: the knife-edge loss (dB), whether terrain reaches the ray, and the worst ν."""

    loss_db: np.ndarray
    blocked: np.ndarray
    nu: np.ndarray


class LineOfSight:
    """The line-of-sight test of a scenario: its mode and its terrain."""

    def __init__(self, spec: LineOfSightSpec, heightmap: Heightmap | None, flat_elevation_m: float):
        self.spec = spec
        self.heightmap = heightmap
        self.ground: Heightmap = heightmap if heightmap is not None else FlatTerrain(flat_elevation_m)
        self.flat_elevation_m = float(flat_elevation_m)
        self.effective_radius_m = spec.k_factor * EARTH_RADIUS_M

    @property
    def enabled(self) -> bool:
        return self.spec.mode != LineOfSightMode.OFF

    def obstruction(
        self,
        lat_a: np.ndarray | None,
        lon_a: np.ndarray | None,
        alt_a: np.ndarray,
        lat_b: np.ndarray | None,
        lon_b: np.ndarray | None,
        alt_b: np.ndarray,
        distance_m: np.ndarray,
        frequency_hz,
    ) -> PathObstruction:
        """The obstruction of paths between points ``a`` and ``b`` (altitudes AMSL) at
        ``frequency_hz`` (one, or one per path)."""
        n = np.shape(distance_m)
        if not self.enabled or n == (0,):
            zeros = np.zeros(n)
            return PathObstruction(zeros, np.zeros(n, dtype=bool), np.full(n, -np.inf))
        d = np.maximum(np.asarray(distance_m, dtype=float), 1.0)
        alt_a, alt_b = np.asarray(alt_a, dtype=float), np.asarray(alt_b, dtype=float)
        frequency_hz = np.broadcast_to(np.asarray(frequency_hz, dtype=float), d.shape)
        if self.heightmap is None:
            # over flat ground only the bulge can obstruct: skip paths that clear it by more than the
            # ν = −0.78 margin (below which J(ν) = 0) even at its highest, d²/(8kR) at mid-path
            lam = SPEED_OF_LIGHT_MPS / frequency_hz
            worst_m = self.flat_elevation_m + d * d / (8.0 * self.effective_radius_m) - np.minimum(alt_a, alt_b)
            near = np.flatnonzero(worst_m > -0.78 * np.sqrt(lam * d / 8.0) - 1.0)
            out = PathObstruction(np.zeros(n), np.zeros(n, dtype=bool), np.full(n, -np.inf))
            if near.size:
                sub = self._profile(alt_a[near], alt_b[near], d[near], None, frequency_hz[near])
                out.loss_db[near], out.blocked[near], out.nu[near] = sub.loss_db, sub.blocked, sub.nu
            return out
        count = int(min(self.spec.max_samples, max(2, np.ceil(d.max() / self.spec.sample_spacing_m))))
        s = (np.arange(1, count + 1) / (count + 1))[None, :]
        lat = np.asarray(lat_a)[:, None] + s * (np.asarray(lat_b) - np.asarray(lat_a))[:, None]  # (given with a map)
        lon = np.asarray(lon_a)[:, None] + s * (np.asarray(lon_b) - np.asarray(lon_a))[:, None]
        return self._profile(alt_a, alt_b, d, (s, self.heightmap.height_amsl_m(lat, lon)), frequency_hz)

    def _profile(self, alt_a: np.ndarray, alt_b: np.ndarray, d: np.ndarray, samples, frequency_hz: np.ndarray):
        """Worst obstacle of paths: over ``samples`` (fractions, ground heights) or, over flat
        ground (``None``), at the bulge's highest point relative to the ray."""
        n = d.shape
        if samples is None:
            s = np.clip(0.5 - (alt_b - alt_a) * self.effective_radius_m / (d * d), 0.001, 0.999)[:, None]
            ground = np.full(s.shape, self.flat_elevation_m)
        else:
            s, ground = samples
        dd = d[:, None]
        ray = alt_a[:, None] + s * (alt_b - alt_a)[:, None] - s * (1.0 - s) * dd * dd / (2.0 * self.effective_radius_m)
        above_ray = ground - ray
        nu = fresnel_nu(above_ray, s * dd, (1.0 - s) * dd, frequency_hz[:, None])
        worst = nu.max(axis=1)
        blocked = (above_ray > 0.0).any(axis=1)
        if self.spec.mode == LineOfSightMode.BLOCK:
            return PathObstruction(np.zeros(n), blocked, worst)
        return PathObstruction(knife_edge_loss_db(worst), blocked, worst)
