"""GeoTIFF terrain: a digital elevation model read with its georeferencing and resampled into a heightmap.

A GeoTIFF DEM (one band of elevations AMSL, metres) places its pixels by a tie point and a
pixel scale (``ModelTiepointTag`` + ``ModelPixelScaleTag``: the raster point ``(I, J)`` is the
model point ``(X, Y)``, a pixel is ``Sx × Sy`` model units, rows run south), in the coordinate
reference system its GeoKeys name: geographic (``GeographicTypeGeoKey``, e.g. EPSG:4326, X the
longitude) or projected (``ProjectedCSTypeGeoKey``, e.g. a UTM zone, EPSG:326xx/327xx). Pixels
are areas (``GTRasterTypeGeoKey`` PixelIsArea: the tie point is a pixel's corner) or points
(PixelIsPoint: its centre). GDAL's ``GDAL_NODATA`` tag marks the holes.

:func:`heightmap_from_geotiff` resamples it into a :class:`~imflysim.physics.terrain.Heightmap`
about the scenario origin: a square grid of ``resolution_m`` posts in the scenario's local frame,
each post's geodetic position projected into the DEM's CRS (pyproj) and the DEM interpolated
bilinearly there over its valid pixels; a post with only holes around it takes the nearest
resampled height. tifffile reads the file (imagecodecs decodes LZW, Deflate, ZSTD, …).
Everything wrong with a file is refused with the file's name and what is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imflysim.errors import ScenarioError
from imflysim.frames import LocalFrame

PIXEL_IS_AREA, PIXEL_IS_POINT = 1, 2
MODEL_PROJECTED, MODEL_GEOGRAPHIC = 1, 2
USER_DEFINED = 32767
METRE = 9001
BOUNDARY_SAMPLES = 64
"""Points per DEM edge when finding the largest square about the origin inside it."""


@dataclass(frozen=True)
class GeoTiffDem:
    """A DEM as read: elevations (NaN where nodata), its CRS's EPSG code, and pixel centres' model coordinates
    ``x = x0_m + col·dx``, ``y = y0_m − row·dy`` (model units: metres, or degrees for a geographic CRS)."""

    elevations_m: np.ndarray
    epsg: int
    x0: float
    y0: float
    dx: float
    dy: float


def _problem(path: Path, text: str) -> ValueError:
    return ValueError(f"{path.name}: {text}")


def read_geotiff_dem(path: Path) -> GeoTiffDem:
    """Read a one-band GeoTIFF DEM; ``ValueError`` naming the file and what is wrong."""
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            if not tif.pages:
                raise _problem(path, "no image in the file")
            page = tif.pages.first
            geo = tif.geotiff_metadata if tif.is_geotiff else None
            if not geo or "ModelTiepoint" not in geo or "ModelPixelScale" not in geo:
                what = "ModelTransformationTag" if geo and "ModelTransformation" in geo else "no"
                raise _problem(
                    path, f"{what} georeferencing: a GeoTIFF DEM needs ModelTiepointTag and ModelPixelScaleTag"
                )
            nodata_tag = page.tags.get("GDAL_NODATA")
            values = page.asarray()
    except ValueError as exc:
        if str(exc).startswith(path.name):
            raise
        raise _problem(path, f"cannot read it as a TIFF: {exc}") from None
    except (OSError, tifffile.TiffFileError) as exc:
        raise _problem(path, f"cannot read it as a TIFF: {exc}") from None
    if values.ndim != 2:
        raise _problem(path, f"a DEM has one band of elevations, this image is {values.shape}")
    elevations = values.astype(np.float64)
    if nodata_tag is not None:
        text = str(nodata_tag.value).strip().strip("\x00")
        try:
            nodata = float(text)
        except ValueError:
            raise _problem(path, f"GDAL_NODATA {text!r} is not a number") from None
        if math.isnan(nodata):
            elevations[np.isnan(elevations)] = np.nan
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                in_type = np.array(nodata).astype(values.dtype) if values.dtype.kind in "fiu" else None
            if in_type is not None:
                elevations[values == in_type] = np.nan
    elevations[~np.isfinite(elevations)] = np.nan
    model = int(geo.get("GTModelTypeGeoKey", 0))
    if model == MODEL_GEOGRAPHIC:
        code = geo.get("GeographicTypeGeoKey")
    elif model == MODEL_PROJECTED:
        code = geo.get("ProjectedCSTypeGeoKey")
    else:
        raise _problem(path, f"unsupported CRS: GTModelTypeGeoKey {model} is neither projected (1) nor geographic (2)")
    if code is None or int(code) == USER_DEFINED:
        raise _problem(path, "unsupported CRS: a user-defined coordinate system (only EPSG codes are read)")
    vertical = geo.get("VerticalUnitsGeoKey")
    if vertical is not None and int(vertical) != METRE:
        raise _problem(path, f"elevations in VerticalUnitsGeoKey {int(vertical)}, not metres (9001)")
    tie, scale = [float(v) for v in geo["ModelTiepoint"]], [float(v) for v in geo["ModelPixelScale"]]
    if len(tie) < 6 or len(scale) < 2:
        raise _problem(path, "ModelTiepointTag or ModelPixelScaleTag is too short")
    if len(tie) > 6:
        raise _problem(path, "several tie points (a warped image): one tie point and a pixel scale only")
    dx, dy = scale[0], scale[1]
    if not (math.isfinite(dx) and math.isfinite(dy) and dx > 0 and dy > 0):
        raise _problem(path, f"ModelPixelScaleTag {scale[:2]} is not two positive numbers")
    # the model point of pixel (0, 0)'s centre
    centre = 0.5 if int(geo.get("GTRasterTypeGeoKey", PIXEL_IS_AREA)) == PIXEL_IS_AREA else 0.0
    i, j, x, y = tie[0], tie[1], tie[3], tie[4]
    x0 = x + (centre - i) * dx
    y0 = y - (centre - j) * dy
    return GeoTiffDem(elevations, int(code), x0, y0, dx, dy)


class _Projection:
    """Geodetic ↔ the DEM's fractional pixel indices (row, col), through pyproj."""

    def __init__(self, dem: GeoTiffDem, path: Path):
        from pyproj import CRS, Transformer
        from pyproj.exceptions import CRSError

        try:
            crs = CRS.from_epsg(dem.epsg)
        except CRSError:
            raise _problem(
                path, f"unsupported CRS: EPSG:{dem.epsg} is not a known coordinate reference system"
            ) from None
        self.to_model = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        self.to_geodetic = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
        self.dem = dem
        self.crs_name = crs.name

    def pixel(self, lat_deg, lon_deg):
        x, y = self.to_model.transform(lon_deg, lat_deg)
        d = self.dem
        return (d.y0 - np.asarray(y)) / d.dy, (np.asarray(x) - d.x0) / d.dx

    def geodetic(self, row, col):
        d = self.dem
        lon, lat = self.to_geodetic.transform(d.x0 + np.asarray(col) * d.dx, d.y0 - np.asarray(row) * d.dy)
        return np.asarray(lat), np.asarray(lon)


def _bilinear_valid(values: np.ndarray, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Bilinear interpolation over the valid (non-NaN) pixels only; NaN where none of the four is valid."""
    rows, cols = values.shape
    i = np.clip(np.floor(row).astype(np.intp), 0, rows - 2)
    j = np.clip(np.floor(col).astype(np.intp), 0, cols - 2)
    ti, tj = np.clip(row - i, 0.0, 1.0), np.clip(col - j, 0.0, 1.0)
    total = np.zeros(row.shape)
    weight = np.zeros(row.shape)
    for di, dj, w in ((0, 0, (1 - ti) * (1 - tj)), (0, 1, (1 - ti) * tj), (1, 0, ti * (1 - tj)), (1, 1, ti * tj)):
        v = values[i + di, j + dj]
        ok = ~np.isnan(v)
        total += np.where(ok, v, 0.0) * w
        weight += np.where(ok, w, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(weight > 1e-12, total / weight, np.nan)


def _fill_holes(heights: np.ndarray) -> np.ndarray:
    """Each NaN post takes the height of the nearest filled post (grown one ring at a time)."""
    out = heights.copy()
    for _ in range(sum(out.shape)):
        holes = np.isnan(out)
        if not holes.any():
            break
        padded = np.pad(out, 1, constant_values=np.nan)
        neighbours = np.stack(
            [padded[1 + di : 1 + di + out.shape[0], 1 + dj : 1 + dj + out.shape[1]] for di, dj in _RING]
        )
        known = ~np.isnan(neighbours)
        count = known.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            grown = np.where(known, neighbours, 0.0).sum(axis=0) / count
        out = np.where(holes & (count > 0), grown, out)
    return out


_RING = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))
COARSE_CELLS = 128
"""Posts are projected exactly on at most this many cells a side and interpolated between (the map from the local
frame to a DEM's pixels is smooth: over a 10 km square the interpolation is off by far less than a millimetre)."""


def _post_pixels(projection: _Projection, frame: LocalFrame, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The DEM's fractional (row, col) under every post of the square grid ``axis × axis`` (north, east)."""
    n = len(axis)
    step = max(1, math.ceil((n - 1) / COARSE_CELLS))
    coarse = np.unique(np.r_[np.arange(0, n, step), n - 1])
    cn, ce = np.meshgrid(axis[coarse], axis[coarse], indexing="ij")
    lat, lon, _ = frame.geodetic(cn, ce, 0.0)
    row_c, col_c = projection.pixel(lat, lon)
    t = np.interp(np.arange(n), coarse, np.arange(len(coarse), dtype=float))
    i0 = np.minimum(np.floor(t).astype(np.intp), len(coarse) - 2)
    f = t - i0

    def fine(values: np.ndarray) -> np.ndarray:
        rows = values[i0] * (1 - f)[:, None] + values[i0 + 1] * f[:, None]
        return rows[:, i0] * (1 - f)[None, :] + rows[:, i0 + 1] * f[None, :]

    return fine(np.asarray(row_c, float)), fine(np.asarray(col_c, float))


def heightmap_from_geotiff(
    path: Path,
    origin: tuple[float, float, float],
    resolution_m: float,
    size_m: float | None,
    scale_m: float,
    base_alt_m: float,
    max_posts: int,
    where: str,
    source: str,
):
    """The scenario's heightmap from the GeoTIFF DEM at ``path``: ``size_m`` square about the scenario origin
    (``None``: the largest square about it inside the DEM, at most ``max_posts`` posts), posts ``resolution_m``
    apart, heights ``scale_m`` × the DEM's above ``base_alt_m``. :class:`ScenarioError` at ``where``."""
    from imflysim.physics.terrain import Heightmap

    try:
        dem = read_geotiff_dem(path)
        projection = _Projection(dem, path)
    except ValueError as exc:
        raise ScenarioError(source, [(where, str(exc))]) from None
    frame = LocalFrame(*origin)
    rows, cols = dem.elevations_m.shape
    r0, c0 = (float(v) for v in projection.pixel(origin[0], origin[1]))
    if not (0.0 <= r0 <= rows - 1 and 0.0 <= c0 <= cols - 1):
        lat_s, lon_w = projection.geodetic(rows - 1, 0)
        lat_n, lon_e = projection.geodetic(0, cols - 1)
        raise ScenarioError(
            source,
            [
                (
                    where,
                    f"{path.name}: the scenario origin ({origin[0]:.5f}, {origin[1]:.5f}) is outside the DEM, which "
                    f"covers lat {float(lat_s):.5f}..{float(lat_n):.5f}, lon {float(lon_w):.5f}..{float(lon_e):.5f} "
                    f"({projection.crs_name})",
                )
            ],
        )
    # the largest square about the origin inside the DEM (pixel centres): the least Chebyshev distance to its edge
    t = np.linspace(0.0, 1.0, BOUNDARY_SAMPLES)
    edge_r = np.concatenate([np.zeros_like(t), np.full_like(t, rows - 1), t * (rows - 1), t * (rows - 1)])
    edge_c = np.concatenate([t * (cols - 1), t * (cols - 1), np.zeros_like(t), np.full_like(t, cols - 1)])
    lat, lon = projection.geodetic(edge_r, edge_c)
    north, east, _ = frame.ned(lat, lon, origin[2])
    inside_half_m = float(np.min(np.maximum(np.abs(north), np.abs(east))))
    if size_m is None:
        half = min(inside_half_m, (math.isqrt(max_posts) - 1) * resolution_m / 2)
    elif size_m / 2 > inside_half_m:
        raise ScenarioError(
            source,
            [
                (
                    f"{where}.size_m",
                    f"{path.name}: a {size_m:g} m square about the origin reaches outside the DEM "
                    f"(at most {2 * inside_half_m:.0f} m fits)",
                )
            ],
        )
    else:
        half = size_m / 2
    n = int(math.floor(2 * half / resolution_m)) + 1
    if n < 2:
        raise ScenarioError(
            source, [(where, f"{path.name}: resolution_m {resolution_m:g} leaves fewer than 2 × 2 posts in the DEM")]
        )
    if n * n > max_posts:
        raise ScenarioError(source, [(where, f"{n * n} posts is more than {max_posts}")])
    south_west = -(n - 1) * resolution_m / 2
    axis = south_west + np.arange(n) * resolution_m
    row, col = _post_pixels(projection, frame, axis)
    heights = _bilinear_valid(dem.elevations_m, row, col)
    if np.isnan(heights).all():
        raise ScenarioError(source, [(where, f"{path.name}: only nodata about the scenario origin")])
    heights = _fill_holes(heights) * scale_m - base_alt_m
    return Heightmap(heights, south_west, south_west, resolution_m, base_alt_m)
