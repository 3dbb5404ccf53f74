"""The ground and the sky the referee draws under and around the swarm.

The ground is a textured surface at the terrain height: the scenario's map image
(``environment.map``, centred on the origin) laid on a wider generated field
texture, so the view never ends at an image's edge; a light grid (10 m cells,
100 m sections) on top gives scale. When the scenario has a terrain heightmap
(``environment.terrain``, physics/terrain.py) the field texture drapes a mesh of it,
lit (so its slopes are shaded), over the flat field laid below its lowest point:
:func:`from_terrain` decimates the simulation's heightmap (at most
:data:`MAX_TERRAIN_POSTS` a side) into a :class:`Heightmap` in ENU, :func:`terrain_mesh`
makes the mesh, and ``SceneContext.heightmap`` is what the ground layer reads.

The sky is viser's background image — a vertical gradient from a pale horizon haze
to a deeper blue — and the scene's fog fades the far ground into the same haze, so
the ground meets the sky instead of stopping at a white void. Fog starts beyond the
framed swarm (:func:`fog_range`), so vehicles keep their camp colours.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import trimesh
from trimesh.visual.material import PBRMaterial

HORIZON_RGB = (214, 226, 236)
ZENITH_RGB = (92, 142, 204)
FIELD_RGB = (118, 142, 88)
"""Mean colour of the generated ground texture (grass and fields)."""
FIELD_TEXTURE_PX = 1024
FIELD_PATCH_M = 400.0
"""Typical side of one generated field patch."""
MIN_GROUND_HALF_WIDTH_M = 3000.0
MAX_TERRAIN_POSTS = 257
"""Posts a side of the drawn terrain mesh at most (≈ 131 k triangles): finer heightmaps are decimated."""


@dataclass(frozen=True)
class Heightmap:
    """Terrain heights on a regular grid, centred on a point of the local ENU frame.

    ``heights_m[row, col]``: row 0 is the northern edge, column 0 the western edge;
    heights are metres in the ENU frame (z = 0 is the scenario origin's altitude).
    """

    heights_m: np.ndarray
    width_m: float
    """East–west extent."""
    height_m: float
    """North–south extent."""
    center_en_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        h = np.asarray(self.heights_m, float)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise ValueError(f"heightmap heights_m must be a 2-D grid of at least 2 × 2, got shape {h.shape}")
        if not np.all(np.isfinite(h)):
            bad = np.argwhere(~np.isfinite(h))[0]
            raise ValueError(f"heightmap heights_m[{bad[0]}, {bad[1]}] is not finite")
        if not (self.width_m > 0 and self.height_m > 0):
            raise ValueError(f"heightmap extent must be positive, got {self.width_m} × {self.height_m} m")

    def height_at(self, east_m: float, north_m: float) -> float:
        """Bilinear height at a point (clamped to the grid's edge)."""
        h = np.asarray(self.heights_m, float)
        rows, cols = h.shape
        x = (east_m - self.center_en_m[0] + self.width_m / 2) / self.width_m * (cols - 1)
        y = (self.center_en_m[1] + self.height_m / 2 - north_m) / self.height_m * (rows - 1)
        x, y = float(np.clip(x, 0, cols - 1)), float(np.clip(y, 0, rows - 1))
        c0, r0 = min(int(x), cols - 2), min(int(y), rows - 2)
        fx, fy = x - c0, y - r0
        top = h[r0, c0] * (1 - fx) + h[r0, c0 + 1] * fx
        bottom = h[r0 + 1, c0] * (1 - fx) + h[r0 + 1, c0 + 1] * fx
        return float(top * (1 - fy) + bottom * fy)


def from_terrain(terrain, origin_alt_m: float, max_posts: int = MAX_TERRAIN_POSTS) -> Heightmap:
    """The referee's view of the simulation's terrain (a ``physics.terrain.Heightmap``: rows from the south,
    heights above its ``base_alt_m``): every ``k``-th post so at most ``max_posts`` a side remain, rows from the
    north, heights in the ENU frame (z = 0 at ``origin_alt_m``)."""
    h = np.asarray(terrain.heights_m, float)
    rows, cols = h.shape
    step = max(1, math.ceil((max(rows, cols) - 1) / (max_posts - 1)))
    kept = h[::step, ::step]
    kept_rows, kept_cols = kept.shape
    width = (kept_cols - 1) * step * terrain.resolution_m
    height = (kept_rows - 1) * step * terrain.resolution_m
    z = kept[::-1] + (terrain.base_alt_m - origin_alt_m)
    center = (terrain.east_m + width / 2, terrain.north_m + height / 2)
    return Heightmap(np.ascontiguousarray(z), width, height, center)


def terrain_mesh(heightmap: Heightmap, texture: np.ndarray | None = None) -> trimesh.Trimesh:
    """A triangulated surface of ``heightmap`` in ENU metres, textured with ``texture`` (H, W, 3) if given."""
    h = np.asarray(heightmap.heights_m, float)
    rows, cols = h.shape
    east = np.linspace(-heightmap.width_m / 2, heightmap.width_m / 2, cols) + heightmap.center_en_m[0]
    north = np.linspace(heightmap.height_m / 2, -heightmap.height_m / 2, rows) + heightmap.center_en_m[1]
    ee, nn = np.meshgrid(east, north)
    vertices = np.stack([ee.ravel(), nn.ravel(), h.ravel()], axis=1)
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])  # counter-clockwise seen from above
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    if texture is not None:
        uu, vv = np.meshgrid(np.linspace(0, 1, cols), np.linspace(1, 0, rows))
        from PIL import Image

        mesh.visual = trimesh.visual.TextureVisuals(
            uv=np.stack([uu.ravel(), vv.ravel()], axis=1),
            material=PBRMaterial(
                name="terrain",
                baseColorTexture=Image.fromarray(np.asarray(texture, np.uint8)),
                metallicFactor=0.0,
                roughnessFactor=1.0,
            ),
        )
    return mesh


@functools.lru_cache(maxsize=4)
def field_texture(size_px: int = FIELD_TEXTURE_PX, seed: int = 7, cells: int = 12) -> np.ndarray:
    """A generated ground texture (H, W, 3 uint8): ``cells`` × ``cells`` field patches in greens and
    browns, their boundaries, noise. Deterministic; the noise is periodic, so it also tiles.
    """
    rng = np.random.default_rng(seed)
    n = size_px

    def periodic_noise(cells: int, amplitude: float) -> np.ndarray:
        grid = rng.normal(0.0, 1.0, (cells, cells))
        # bilinear upsampling of a periodic grid
        t = np.arange(n) * cells / n
        i0 = np.floor(t).astype(int)
        f = t - i0
        i1 = (i0 + 1) % cells
        rows = grid[i0] * (1 - f)[:, None] + grid[i1] * f[:, None]
        out = rows[:, i0] * (1 - f)[None, :] + rows[:, i1] * f[None, :]
        return out * amplitude

    # fields: a patchwork of rectangles in a few crop colours
    palette = np.array(
        [(112, 140, 80), (132, 152, 86), (96, 124, 70), (150, 140, 96), (124, 134, 78), (104, 132, 88)], float
    )
    edges = np.sort(rng.choice(np.arange(1, n), cells - 1, replace=False))
    col_edges = np.sort(rng.choice(np.arange(1, n), cells - 1, replace=False))
    row_of = np.searchsorted(edges, np.arange(n), side="right")
    col_of = np.searchsorted(col_edges, np.arange(n), side="right")
    ids = rng.integers(0, len(palette), (cells, cells))
    patch = ids[row_of[:, None], col_of[None, :]]
    img = palette[patch]
    shade = periodic_noise(64, 7.0) + periodic_noise(256, 4.0)
    img += shade[..., None]
    # field boundaries and a few tracks: slightly darker lines
    for e in edges:
        img[max(0, e - 1) : e + 1, :] *= 0.9
    for e in col_edges:
        img[:, max(0, e - 1) : e + 1] *= 0.9
    return np.clip(img, 0, 255).astype(np.uint8)


def sky_gradient(height_px: int = 256) -> np.ndarray:
    """(H, 4, 3) uint8: zenith at the top, horizon haze at the bottom (viser stretches it)."""
    t = np.linspace(0.0, 1.0, height_px)[:, None] ** 0.8
    rgb = np.array(ZENITH_RGB, float) * (1 - t) + np.array(HORIZON_RGB, float) * t
    return np.repeat(rgb[:, None, :], 4, axis=1).astype(np.uint8)


def ground_half_width_m(swarm_extent_m: float) -> float:
    """Half the side of the ground square: three times the swarm's extent, at least 3 km, round 500 m."""
    return max(MIN_GROUND_HALF_WIDTH_M, math.ceil(3.0 * swarm_extent_m / 500.0) * 500.0)


def fog_range(camera_distance_m: float, ground_half_width_m: float) -> tuple[float, float]:
    """(near, far) of the fog: clear over the framed swarm, opaque towards the ground's edge."""
    near = camera_distance_m * 1.6 + 0.2 * ground_half_width_m
    far = max(near * 1.5, camera_distance_m + 1.2 * ground_half_width_m)
    return near, far
