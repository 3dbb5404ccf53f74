"""Terrain: a heightmap in the scenario's local frame, under every node's ground contact.

A :class:`Heightmap` is a regular grid of heights (metres, row 0 the southern edge,
column 0 the western edge) with its south-west corner at ``(north_m, east_m)`` of the
scenario's local frame and ``resolution_m`` between posts; heights are above the
scenario's field elevation, so a grid of zeros is the flat terrain. It is read from a
NumPy ``.npy`` file, a greyscale PNG (value × ``scale_m``), a GeoTIFF DEM (georeferenced,
resampled about the scenario origin: physics/geotiff.py) or given inline, and
interpolated bilinearly; outside the grid the terrain keeps the nearest edge's height.
The shard sets each node's JSBSim terrain elevation from it once per snapshot (the
ground contact, ``alt_agl_m`` and the rangefinder follow); the autopilot looks up the
terrain under a mission item with it (its terrain map).

A GeoTIFF is resampled once per process: the scenario's validation, the simulation, the ground link and the
referee each ask for the scenario's terrain, and a resampled DEM (seconds of CPU and tens of MB at 2 m,
docs/benchmarks.md §16) is held once, read-only, and shared (:data:`GEOTIFF_CACHE_ENTRIES`, keyed by the
file's path, size and modification time and every parameter of the resampling).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imflysim.errors import ScenarioError

MAX_POSTS = 4096 * 4096
GEOTIFF_CACHE_ENTRIES = 4
"""Resampled GeoTIFF terrains kept per process (the least recently used goes first)."""
_geotiff_cache: OrderedDict[tuple, Heightmap] = OrderedDict()
_geotiff_lock = threading.Lock()


@dataclass(frozen=True, eq=False)
class Heightmap:
    """Heights ``(rows north, cols east)`` in metres above ``base_alt_m``; plain data (picklable)."""

    heights_m: np.ndarray
    north_m: float
    east_m: float
    resolution_m: float
    base_alt_m: float

    def __post_init__(self):
        self.heights_m.flags.writeable = False

    @property
    def extent_m(self) -> tuple[float, float]:
        rows, cols = self.heights_m.shape
        return (rows - 1) * self.resolution_m, (cols - 1) * self.resolution_m

    def elevation_m(self, north_m, east_m) -> np.ndarray:
        """Terrain altitude AMSL at local points (vectorised, bilinear, edges held outside the grid)."""
        h = self.heights_m
        rows, cols = h.shape
        fi = np.clip((np.asarray(north_m, dtype=float) - self.north_m) / self.resolution_m, 0.0, rows - 1)
        fj = np.clip((np.asarray(east_m, dtype=float) - self.east_m) / self.resolution_m, 0.0, cols - 1)
        i = np.minimum(np.floor(fi).astype(np.intp), max(rows - 2, 0))
        j = np.minimum(np.floor(fj).astype(np.intp), max(cols - 2, 0))
        ti, tj = fi - i, fj - j
        i1, j1 = np.minimum(i + 1, rows - 1), np.minimum(j + 1, cols - 1)
        top = h[i, j] * (1 - tj) + h[i, j1] * tj
        bottom = h[i1, j] * (1 - tj) + h[i1, j1] * tj
        return self.base_alt_m + top * (1 - ti) + bottom * ti


GEOTIFF_SUFFIXES = (".tif", ".tiff")


def load_heightmap(
    spec,
    base_alt_m: float,
    base_dir: Path | None,
    source: str = "<scenario>",
    origin: tuple[float, float, float] | None = None,
) -> Heightmap:
    """The heightmap of a scenario's ``environment.terrain`` (``schema.scenario.TerrainSpec``); a GeoTIFF needs the
    scenario ``origin`` (lat, lon, alt) it is resampled about."""
    where = "environment.terrain"
    geotiff = spec.file is not None and Path(spec.file).suffix.lower() in GEOTIFF_SUFFIXES
    if spec.size_m is not None and not geotiff:
        raise ScenarioError(source, [(f"{where}.size_m", "size_m is for a GeoTIFF DEM (a grid has its own size)")])
    if spec.grid is not None:
        heights = np.asarray(spec.grid, dtype=float)
    else:
        path = Path(spec.file)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        if geotiff:
            if "south_west" in spec.model_fields_set:
                raise ScenarioError(
                    source, [(f"{where}.south_west", f"{path.name}: a GeoTIFF places itself (its georeferencing)")]
                )
            if origin is None:
                raise ValueError("a GeoTIFF terrain is resampled about the scenario origin: pass origin")
            if not path.is_file():
                raise ScenarioError(source, [(f"{where}.file", f"cannot read {path}: no such file")])
            return _geotiff_heightmap(path, origin, spec, base_alt_m, where, source)
        try:
            if path.suffix.lower() == ".npy":
                heights = np.load(path, allow_pickle=False)
            elif path.suffix.lower() == ".png":
                from PIL import Image

                with Image.open(path) as image:
                    heights = np.asarray(image.convert("F"), dtype=float)[::-1]  # image row 0 is the north edge
            else:
                raise ScenarioError(
                    source, [(f"{where}.file", f"{path.name}: not a .npy, .png or GeoTIFF (.tif) heightmap")]
                )
        except ScenarioError:
            raise
        except (OSError, ValueError) as exc:
            raise ScenarioError(source, [(f"{where}.file", f"cannot read {path}: {exc}")]) from None
    if heights.ndim != 2 or min(heights.shape) < 2:
        raise ScenarioError(
            source, [(where, f"a heightmap is a 2-D grid of at least 2 × 2 posts, not {heights.shape}")]
        )
    if heights.size > MAX_POSTS:
        raise ScenarioError(source, [(where, f"{heights.size} posts is more than {MAX_POSTS}")])
    heights = heights.astype(float) * spec.scale_m
    if not np.isfinite(heights).all():
        raise ScenarioError(source, [(where, "the heightmap has non-finite heights")])
    return Heightmap(heights, spec.south_west.north_m, spec.south_west.east_m, spec.resolution_m, base_alt_m)


def _geotiff_heightmap(path: Path, origin, spec, base_alt_m: float, where: str, source: str) -> Heightmap:
    """The GeoTIFF at ``path`` resampled about ``origin``: read once per process while the file is unchanged (a
    file that fails is read, and refused, every time)."""
    from imflysim.physics.geotiff import heightmap_from_geotiff

    stat = path.stat()
    key = (
        str(path.resolve()), stat.st_size, stat.st_mtime_ns, tuple(float(v) for v in origin),
        spec.resolution_m, spec.size_m, spec.scale_m, float(base_alt_m),
    )  # fmt: skip
    with _geotiff_lock:
        hit = _geotiff_cache.get(key)
        if hit is not None:
            _geotiff_cache.move_to_end(key)
            return hit
    heightmap = heightmap_from_geotiff(
        path, origin, spec.resolution_m, spec.size_m, spec.scale_m, base_alt_m, MAX_POSTS, where, source
    )
    with _geotiff_lock:
        _geotiff_cache[key] = heightmap
        while len(_geotiff_cache) > GEOTIFF_CACHE_ENTRIES:
            _geotiff_cache.popitem(last=False)
    return heightmap
