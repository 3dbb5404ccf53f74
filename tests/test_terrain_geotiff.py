"""GeoTIFF terrain: a DEM's georeferencing, CRS and nodata honoured, resampled about the origin, bad files refused.

Two kinds of file: a real DEM (ASTER GDEM of the Mongón area, Peru, in UTM zone 17S, LZW; provenance
in tests/data/terrain/README.md) and GeoTIFFs this file writes with tifffile (EPSG:4326 and UTM,
PixelIsArea and PixelIsPoint, holes marked by GDAL_NODATA), whose elevations are a known function
of the model coordinates so every resampled post can be checked against it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import tifffile
from pyproj import Transformer

from imflysim.errors import ScenarioError
from imflysim.frames import LocalFrame
from imflysim.physics.geotiff import read_geotiff_dem
from imflysim.sim.client import NodeClient
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.simulation import Simulation, terrain_of
from scenario_factory import scenario_dict

MONGON = Path(__file__).parent / "data" / "terrain" / "mongon_aster_gdem_utm17s.tif"
MONGON_CENTRE = (-9.636740524549548, -78.29937136949181)
"""The lat/lon of the Mongón DEM's centre (its UTM 17S tie point plus half its 117 × 30.85 m)."""


def _write_geotiff(path: Path, values: np.ndarray, tie: tuple, scale: tuple, keys: list[int], nodata=None) -> Path:
    extratags = [
        (33550, "d", 3, (*scale, 0.0), False),  # ModelPixelScaleTag
        (33922, "d", 6, (0.0, 0.0, 0.0, *tie, 0.0), False),  # ModelTiepointTag
        (34735, "H", len(keys), tuple(keys), False),  # GeoKeyDirectoryTag
    ]
    if nodata is not None:
        extratags.append((42113, "s", 0, str(nodata), False))  # GDAL_NODATA
    tifffile.imwrite(path, values, extratags=extratags)
    return path


def _geokeys(model: int, crs_key: int, epsg: int, raster_type: int = 1) -> list[int]:
    """A GeoKeyDirectory: version 1.1.0, three keys (model type, raster type, the CRS code)."""
    return [1, 1, 0, 3, 1024, 0, 1, model, 1025, 0, 1, raster_type, crs_key, 0, 1, epsg]


def _terrain_scenario(path: Path, origin: tuple[float, float], **terrain) -> dict:
    spec = {"file": str(path), "resolution_m": 20.0} | terrain
    return scenario_dict(
        origin={"lat_deg": origin[0], "lon_deg": origin[1], "alt_m": 100.0}, environment={"terrain": spec}
    )


@pytest.mark.parametrize("raster_type", [1, 2])
def test_a_utm_dem_written_here_is_resampled_to_its_model_coordinates(tmp_path, raster_type):
    # elevations 200 + 0.02·(x − x_tie) − 0.01·(y_tie − y): a plane in UTM metres (bilinear resampling keeps it)
    utm = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    origin = (47.3, 8.5)
    ox, oy = utm.transform(origin[1], origin[0])
    x_tie, y_tie, px = ox - 1510.0, oy + 1490.0, 25.0
    centre = 0.5 if raster_type == 1 else 0.0  # PixelIsArea: the tie point is the pixel's corner
    cols, rows = np.meshgrid(np.arange(120), np.arange(120))
    x = x_tie + (cols + centre) * px
    y = y_tie - (rows + centre) * px
    values = (200.0 + 0.02 * (x - x_tie) - 0.01 * (y_tie - y)).astype(np.float32)
    path = _write_geotiff(
        tmp_path / "plane.tif", values, (x_tie, y_tie), (px, px), _geokeys(1, 3072, 32632, raster_type)
    )
    sim = Simulation(validate_scenario(_terrain_scenario(path, origin)))
    frame = LocalFrame(origin[0], origin[1], 100.0)
    rng = np.random.default_rng(3)
    north, east = rng.uniform(-1000, 1000, 200), rng.uniform(-1000, 1000, 200)
    lat, lon, _ = frame.geodetic(north, east, 0.0)
    px_x, px_y = utm.transform(lon, lat)
    expected = 200.0 + 0.02 * (px_x - x_tie) - 0.01 * (y_tie - px_y)
    np.testing.assert_allclose(sim.terrain.elevation_m(north, east), expected, atol=0.02)
    # the default size: the largest square about the origin inside the DEM (1.5 km to its nearest edge, less its
    # half-pixel border and the grid's convergence)
    half = -sim.terrain.north_m
    assert 1350.0 < half <= 1490.0 and sim.terrain.resolution_m == 20.0


def test_a_geographic_dem_with_holes_fills_them_from_the_nearest_valid_heights(tmp_path):
    origin = (32.568, 116.785)
    lon_w, lat_n, step = 116.77, 32.58, 0.0002  # ≈ 19 m × 22 m pixels, 200 × 150 of them
    cols, rows = np.meshgrid(np.arange(200), np.arange(150))
    lon = lon_w + (cols + 0.5) * step
    lat = lat_n - (rows + 0.5) * step
    values = (50.0 + 2000.0 * (lon - lon_w) + 1000.0 * (lat_n - lat)).astype(np.float32)
    plane = values.copy()
    values[70:80, 70:90] = -9999.0  # a hole about the origin
    path = _write_geotiff(tmp_path / "geo.tif", values, (lon_w, lat_n), (step, step), _geokeys(2, 2048, 4326), -9999)
    dem = read_geotiff_dem(path)
    assert np.isnan(dem.elevations_m).sum() == 200 and dem.epsg == 4326
    scenario = validate_scenario(_terrain_scenario(path, origin, size_m=1000.0))
    sim = Simulation(scenario)
    terrain = sim.terrain
    assert terrain.extent_m == (1000.0, 1000.0) and terrain.north_m == -500.0
    heights = terrain.heights_m + terrain.base_alt_m
    assert np.isfinite(heights).all() and heights.min() > 40.0  # no −9999 leaked in
    frame = LocalFrame(origin[0], origin[1], 100.0)
    north, east = np.array([-400.0, 300.0, 450.0]), np.array([350.0, -420.0, 0.0])  # away from the hole
    lat_p, lon_p, _ = frame.geodetic(north, east, 0.0)
    np.testing.assert_allclose(
        terrain.elevation_m(north, east), 50 + 2000 * (lon_p - lon_w) + 1000 * (lat_n - lat_p), atol=0.02
    )
    # inside the hole: heights from its rim, within the plane's range there
    hole_lat, hole_lon = lat_n - 75.5 * step, lon_w + 80.5 * step
    n_h, e_h, _ = frame.ned(hole_lat, hole_lon, 100.0)
    rim = plane[69:81, 69:91]
    assert rim.min() - 0.5 < float(terrain.elevation_m(n_h, e_h)) < rim.max() + 0.5


def test_the_mongon_aster_dem_is_read_in_utm_17s_and_a_quadrotor_stands_on_it():
    dem = read_geotiff_dem(MONGON)
    assert dem.elevations_m.shape == (117, 117) and dem.epsg == 32717
    assert (
        dem.dx == pytest.approx(30.85) and 238.0 <= np.nanmin(dem.elevations_m) < np.nanmax(dem.elevations_m) <= 1094.0
    )
    group = {"name": "q", "model": "imfly_quad", "camp": "red", "altitude_m": 0, "layout": {"center": {"north_m": 300}}}
    data = _terrain_scenario(MONGON, MONGON_CENTRE, resolution_m=10.0) | {"groups": [group]}
    sim = Simulation(validate_scenario(data))
    terrain = sim.terrain
    # at DEM pixel centres the resampled terrain is the DEM (10 m posts over 30.85 m pixels: a little smoothing)
    utm = Transformer.from_crs("EPSG:32717", "EPSG:4326", always_xy=True)
    frame = LocalFrame(MONGON_CENTRE[0], MONGON_CENTRE[1], 100.0)
    rng = np.random.default_rng(5)
    rows, cols = rng.integers(10, 107, 60), rng.integers(10, 107, 60)
    lon, lat = utm.transform(dem.x0 + cols * dem.dx, dem.y0 - rows * dem.dy)
    north, east, _ = frame.ned(lat, lon, 100.0)
    error = terrain.elevation_m(north, east) - dem.elevations_m[rows, cols]
    assert np.abs(error).max() < 4.0 and np.abs(error).mean() < 1.0
    # a quadrotor placed on the ground there stands on the DEM's height
    for _ in range(90):
        snap = sim.step()
    ground = float(terrain.elevation_m(300.0, 0.0))
    assert snap.states[0, 2] - snap.states[0, 3] == pytest.approx(ground, abs=0.3)  # alt AMSL − AGL
    assert snap.states[0, 3] < 0.5 and NodeClient(sim, 0).landed


def test_the_data_link_reads_the_same_geotiff_terrain_as_the_physics():
    """One heightmap: the radios' line of sight, the stations' and the nodes' heights come from the simulation's."""
    group = {"name": "q", "model": "imfly_quad", "camp": "red", "altitude_m": 0, "layout": {"center": {"north_m": 300}}}
    datalink = {
        "line_of_sight": {"mode": "block"},
        "ground_stations": [{"name": "gcs", "position": {"north_m": 0, "east_m": 0}, "antenna_height_m": 5.0}],
    }
    data = _terrain_scenario(MONGON, MONGON_CENTRE, resolution_m=10.0) | {"groups": [group], "datalink": datalink}
    sim = Simulation(validate_scenario(data))
    link = sim.datalink
    assert link is not None and link.ground.heightmap is sim.terrain
    assert link.router.line_of_sight.heightmap is sim.terrain
    assert link.ground_link.line_of_sight.heightmap is sim.terrain
    station = link.ground_link.stations[0].site
    assert station.alt_amsl_m == pytest.approx(float(sim.terrain.elevation_m(0.0, 0.0)) + 5.0)
    for _ in range(30):
        snap = sim.step()
    positions = link.positions(snap)
    assert positions.height_agl_m[0] == pytest.approx(float(snap.states[0, 3]), abs=0.05)  # the physics' AGL


def _problem(data: dict) -> str:
    with pytest.raises(ScenarioError) as refused:
        validate_scenario(data)
    return str(refused.value)


def test_bad_geotiffs_are_refused_with_the_file_and_what_is_wrong(tmp_path):
    values = np.full((20, 20), 100.0, np.float32)
    plain = tmp_path / "plain.tif"
    tifffile.imwrite(plain, values)
    text = _problem(_terrain_scenario(plain, (47.3, 8.5)))
    assert "environment.terrain" in text and "plain.tif" in text and "ModelTiepointTag" in text
    custom = _write_geotiff(tmp_path / "custom.tif", values, (8.49, 47.31), (0.001, 0.001), _geokeys(2, 2048, 32767))
    text = _problem(_terrain_scenario(custom, (47.3, 8.5)))
    assert "custom.tif" in text and "unsupported CRS" in text and "user-defined" in text
    geocentric = _write_geotiff(tmp_path / "ecef.tif", values, (8.49, 47.31), (0.001, 0.001), _geokeys(3, 2048, 4978))
    assert "unsupported CRS" in _problem(_terrain_scenario(geocentric, (47.3, 8.5)))
    unknown = _write_geotiff(tmp_path / "unknown.tif", values, (8.49, 47.31), (0.001, 0.001), _geokeys(2, 2048, 1234))
    assert "EPSG:1234" in _problem(_terrain_scenario(unknown, (47.3, 8.5)))
    small = _write_geotiff(tmp_path / "small.tif", values, (8.49, 47.31), (0.001, 0.001), _geokeys(2, 2048, 4326))
    text = _problem(_terrain_scenario(small, (46.0, 8.5)))
    assert "small.tif" in text and "origin (46.00000, 8.50000) is outside the DEM" in text and "lat 47.29" in text
    text = _problem(_terrain_scenario(small, (47.3, 8.5), size_m=5000.0))
    assert "environment.terrain.size_m" in text and "reaches outside the DEM" in text
    text = _problem(_terrain_scenario(small, (47.3, 8.5), south_west={"north_m": 0, "east_m": 0}))
    assert "environment.terrain.south_west" in text and "georeferencing" in text
    holes = _write_geotiff(
        tmp_path / "holes.tif",
        np.full((20, 20), -1.0, np.float32),
        (8.49, 47.31),
        (0.001, 0.001),
        _geokeys(2, 2048, 4326),
        -1,
    )
    assert "only nodata" in _problem(_terrain_scenario(holes, (47.3, 8.5)))
    broken = tmp_path / "broken.tif"
    broken.write_bytes(b"II*\x00garbage")
    assert "broken.tif" in _problem(_terrain_scenario(broken, (47.3, 8.5)))
    assert "size_m is for a GeoTIFF" in _problem(
        scenario_dict(environment={"terrain": {"grid": [[0, 0], [0, 0]], "resolution_m": 10, "size_m": 100}})
    )


def test_a_geotiff_terrain_is_resampled_once_and_shared_until_the_file_changes(tmp_path):
    """The scenario's validation, the simulation (its shards and data link), the ground link and the referee each
    ask for the terrain: one resampled heightmap, read-only, is what they all hold; a changed file is read again."""
    path = tmp_path / "mongon.tif"
    path.write_bytes(MONGON.read_bytes())
    group = {"name": "q", "model": "imfly_quad", "camp": "red", "altitude_m": 0}
    scenario = validate_scenario(_terrain_scenario(path, MONGON_CENTRE, resolution_m=40.0) | {"groups": [group]})
    sim = Simulation(scenario)
    assert sim.terrain is not None and terrain_of(scenario) is sim.terrain
    assert sim.shards[0].terrain is sim.terrain
    assert not sim.terrain.heights_m.flags.writeable
    other_resolution = validate_scenario(_terrain_scenario(path, MONGON_CENTRE, resolution_m=50.0))
    assert terrain_of(other_resolution) is not sim.terrain
    path.write_bytes(MONGON.read_bytes())  # the same bytes, a new modification time
    os.utime(path, ns=(path.stat().st_atime_ns, path.stat().st_mtime_ns + 10**9))
    again = terrain_of(scenario)
    assert again is not sim.terrain and np.array_equal(again.heights_m, sim.terrain.heights_m)
