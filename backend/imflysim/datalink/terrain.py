"""Line of sight over terrain: does the ground (or the Earth's bulge) get between two radios?

The terrain is the simulation's own: :class:`~imflysim.physics.terrain.Heightmap` (the one
under every node's ground contact, read from a ``.npy``, a PNG or a GeoTIFF DEM, in the
scenario's local frame), or flat ground at the scenario's terrain elevation without one.
:class:`Ground` is that choice, with heights at local north/east.

A path is profiled as ITU-R P.452 does: the ray's height above the ground at a fraction
``s`` of the way is ``lerp(h_a, h_b, s) − s(1−s)d²/(2kR)`` on an Earth of radius ``kR``
(k = 4/3 for standard refraction), sampled every ``sample_spacing_m`` over a heightmap
(north/east interpolated linearly between the ends) or, over flat ground, at the bulge's
highest point in closed form. The worst obstacle gives the Fresnel–Kirchhoff ν and the
knife-edge loss J(ν) (``diffraction`` mode), or blocks the path if it reaches the ray
(``block`` mode). Beyond the radio horizon the bulge itself is the obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imflysim.datalink.propagation import SPEED_OF_LIGHT_MPS, fresnel_nu, knife_edge_loss_db
from imflysim.physics.terrain import Heightmap
from imflysim.schema.datalink import LineOfSightMode, LineOfSightSpec

EARTH_RADIUS_M = 6_371_000.0


@dataclass(frozen=True, eq=False)
class Ground:
    """The ground under the radios: the scenario's heightmap, or flat at ``flat_elevation_m`` (AMSL) without one."""

    heightmap: Heightmap | None
    flat_elevation_m: float

    def elevation_m(self, north_m, east_m) -> np.ndarray:
        """Ground altitude AMSL at local points (vectorised)."""
        if self.heightmap is None:
            return np.full(np.shape(north_m), float(self.flat_elevation_m))
        return self.heightmap.elevation_m(north_m, east_m)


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
        self.ground = Ground(heightmap, float(flat_elevation_m))
        self.flat_elevation_m = float(flat_elevation_m)
        self.effective_radius_m = spec.k_factor * EARTH_RADIUS_M

    @property
    def enabled(self) -> bool:
        return self.spec.mode != LineOfSightMode.OFF

    def obstruction(
        self,
        north_a: np.ndarray | None,
        east_a: np.ndarray | None,
        alt_a: np.ndarray,
        north_b: np.ndarray | None,
        east_b: np.ndarray | None,
        alt_b: np.ndarray,
        distance_m: np.ndarray,
        frequency_hz,
    ) -> PathObstruction:
        """The obstruction of paths between points ``a`` and ``b`` (local north/east, altitudes AMSL)
        at ``frequency_hz`` (one, or one per path); over flat ground the north/east are not needed."""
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
        north = np.asarray(north_a)[:, None] + s * (np.asarray(north_b) - np.asarray(north_a))[:, None]
        east = np.asarray(east_a)[:, None] + s * (np.asarray(east_b) - np.asarray(east_a))[:, None]
        return self._profile(alt_a, alt_b, d, (s, self.heightmap.elevation_m(north, east)), frequency_hz)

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
