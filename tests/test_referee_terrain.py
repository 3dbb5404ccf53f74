"""The scenario's terrain as the referee's ground: a mesh of the heightmap, vehicles, homes and all on it.

The heightmap the simulation flies over (physics/terrain.py) is decimated into the referee's ENU
heightmap (ground.from_terrain) and drawn as a lit, textured mesh over the flat field. In a real
headless Chromium a quadrotor resting on a hilltop is seen on the hill: below it the screenshot
shows the hill's ground, above it the sky, where a flat ground would leave sky below it too.
"""

from __future__ import annotations

import io
import os
import time

import numpy as np
import pytest

from imflysim.physics.terrain import Heightmap as TerrainMap
from imflysim.referee import camera as cam
from imflysim.referee import ground
from imflysim.referee.scene import enu_positions, ground_lifts_m
from imflysim.referee.service import RefereeService
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from live_server import CHROMIUM_ARGS, WEBGL_ARGS, chromium_page, free_port, serving

HILL_M, SIGMA_M, RES_M = 60.0, 60.0, 10.0
RED = "#ff0000"


def _hill() -> list[list[float]]:
    axis = -200.0 + RES_M * np.arange(41)
    nn, ee = np.meshgrid(axis, axis, indexing="ij")
    return (HILL_M * np.exp(-(nn**2 + ee**2) / (2 * SIGMA_M**2))).round(3).tolist()


SCENARIO = {
    "name": "hill",
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "red", "color": RED}],
    "environment": {
        "terrain": {"grid": _hill(), "resolution_m": RES_M, "south_west": {"north_m": -200, "east_m": -200}}
    },
    "groups": [{"name": "q", "model": "imfly_quad", "camp": "red", "altitude_m": 0, "estimator": "truth"}],
}


def test_the_referee_heightmap_is_the_simulations_terrain_decimated_in_enu():
    rng = np.random.default_rng(2)
    heights = rng.uniform(0, 50, (601, 401))
    terrain = TerrainMap(heights, -3000.0, -1000.0, 10.0, 420.0)
    drawn = ground.from_terrain(terrain, origin_alt_m=400.0)
    assert drawn.heights_m.shape == (201, 134)  # every 3rd post: at most 257 a side
    assert drawn.width_m == 133 * 30.0 and drawn.height_m == 6000.0
    assert drawn.center_en_m == (-1000.0 + 133 * 15.0, 0.0)
    for row, col in ((0, 0), (600, 399), (300, 120), (3, 6)):  # kept posts: row from the south, col from the west
        north, east = -3000.0 + 10.0 * row, -1000.0 + 10.0 * col
        assert drawn.height_at(east, north) == pytest.approx(heights[row, col] + 20.0)
    fine = ground.from_terrain(TerrainMap(heights[:50, :40], 0.0, 0.0, 10.0, 400.0), origin_alt_m=400.0)
    north, east = rng.uniform(0, 490, 30), rng.uniform(0, 390, 30)
    np.testing.assert_allclose(
        [fine.height_at(e, n) for n, e in zip(north, east, strict=True)],
        TerrainMap(heights[:50, :40], 0.0, 0.0, 10.0, 400.0).elevation_m(north, east) - 400.0,
        atol=1e-9,
    )


def test_a_scenario_with_terrain_draws_it_and_the_homes_stand_on_it(tmp_path):
    runtime = Runtime(Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False), validate_scenario(SCENARIO))
    referee = RefereeService(runtime, port=free_port(), start_thread=False)
    try:
        snap = runtime.runner.run_until(3.0)
        referee.frame(snap)
        assert referee.server.scene.get_handle_by_name("/ground/terrain") is not None
        drawn = referee._context().heightmap
        assert drawn is not None and drawn.height_at(0.0, 0.0) == pytest.approx(HILL_M, abs=0.01)
        vehicle = enu_positions(snap)[0]
        assert vehicle[2] == pytest.approx(drawn.height_at(vehicle[0], vehicle[1]), abs=0.4)  # resting on the mesh
        homes = referee.layers["homes"].points
        assert homes[0, 2] == pytest.approx(HILL_M + referee.layers["homes"].LIFT_M, abs=0.05)
    finally:
        referee.close()
        runtime.close()


def _classes(png: bytes):
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    red = (r > 120) & (r - np.maximum(g, b) > 60)
    sky = (b >= g) & (b > r + 8)
    earth = (g > b + 12) | ((r > b + 12) & ~red)  # the field texture's greens and browns, lit or shaded
    return red, sky, earth


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium")
def test_a_quadrotor_resting_on_a_hill_is_drawn_on_the_hill(tmp_path):
    settings = Settings(port=free_port(), referee_port=free_port(), scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=1.0)
    referee = runtime.referee
    referee.set_vehicle_size(12.0)
    for layer in ("grid", "homes", "labels", "trails", "missions"):
        referee.panel.layer_boxes[layer].value = False
    # from the south, 15 m below the hilltop and 250 m away, looking at it: a flat ground's horizon would lie
    # some 90 px below the vehicle (its far edge lower still), the hill fills that band
    position, look_at = (0.0, -250.0, HILL_M - 15.0), (0.0, 0.0, HILL_M)
    referee.server.initial_camera.position = position
    referee.server.initial_camera.look_at = look_at
    referee.server.initial_camera.fov = np.deg2rad(30.0)
    referee.director.set_targets(*[cam.CameraPose(np.array(position), np.array(look_at))] * 2)
    try:
        with serving(settings, runtime) as base:
            with chromium_page({"width": 1280, "height": 800}, CHROMIUM_ARGS + WEBGL_ARGS) as (page, _):
                page.set_default_timeout(180_000)
                page.goto(f"{base}/referee/")
                page.get_by_text("IMFlySim referee").first.wait_for()
                deadline = time.monotonic() + 240.0  # software WebGL on a loaded machine: patience, not a threshold
                view = None
                while view is None and time.monotonic() < deadline:
                    clients = list(referee.server.get_clients().values())
                    view = cam.CameraView.of_client(clients[0].camera) if clients else None
                    time.sleep(0.1)
                red = sky = earth = None
                shot, previous = b"", None
                while time.monotonic() < deadline:  # until the vehicle shows and two shots a second apart agree
                    shot = page.screenshot(timeout=180_000)
                    red, sky, earth = _classes(shot)
                    outside = np.ones_like(red)
                    outside[160:, 80:860] = False  # not the panel, the WebGL notice or the axes gizmo
                    red[outside] = False
                    if red.sum() > 30 and previous is not None and (earth == previous).mean() > 0.99:
                        break
                    previous = earth if red.sum() > 30 else None
                    time.sleep(1.0)
                clients = list(referee.server.get_clients().values())
                view = cam.CameraView.of_client(clients[0].camera) if clients else view  # as the shot was taken
                vehicle = referee.vehicles.drawn_positions(runtime.runner.latest)[0]  # standing on the hill
    finally:
        runtime.close()
    if os.environ.get("IMFLYSIM_SAVE_SHOTS"):
        (tmp_path / "hill.png").write_bytes(shot)
    assert red is not None and sky is not None and earth is not None and red.sum() > 30, (
        f"the vehicle never showed: {int(red.sum()) if red is not None else None} red px in the view, "
        f"camera {None if view is None else view.position.round(1)}, vehicle drawn at {vehicle.round(2)}"
    )
    assert view is not None
    u, v = view.project(vehicle[None, :])[0][0]
    ys, xs = np.nonzero(red)
    assert abs(xs.mean() - u) < 15 and abs(ys.mean() - v) < 15  # the red pixels are where the vehicle projects
    bottom, top = ys.max(), ys.min()
    cols = slice(int(xs.min()), int(xs.max()) + 1)
    below = earth[bottom + 6 : bottom + 50, cols]
    above = sky[max(top - 50, 0) : top - 6, cols]
    assert below.mean() > 0.8, f"under the vehicle: {below.mean():.2f} ground"  # the hill, not the sky
    assert above.mean() > 0.8, f"over the vehicle: {above.mean():.2f} sky"
    # and the hill's flank reaches down to the flat ground's horizon, which is well below the vehicle
    horizon_v = view.project(np.array([[0.0, 1e5, HILL_M - 15.0]]))[0][0][1]
    assert horizon_v - bottom > 60


def test_a_boosted_vehicle_resting_on_the_hill_stands_on_it_and_one_in_the_air_is_not_moved(tmp_path):
    # drawn 12x its size about its centre of gravity, a resting quadrotor's model would reach 1.5 m into the hill
    runtime = Runtime(Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False), validate_scenario(SCENARIO))
    referee = RefereeService(runtime, port=free_port(), start_thread=False)
    try:
        snap = runtime.runner.run_until(3.0)
        referee.set_vehicle_size(12.0)
        referee.frame(snap)
        batches = referee.vehicles
        handle = next(iter(batches.handles.values()))
        vehicle = enu_positions(snap)[0]
        agl = float(snap.col("alt_agl_m")[0])
        depth = float(batches.depths_m[0])
        assert 0.05 < depth < 0.5 and 0.0 < agl < 0.5  # the quad's model reaches below its CG; it rests on its gear
        drawn_z = float(handle.batched_positions[0][2])
        bottom = drawn_z - 12.0 * depth
        assert bottom == pytest.approx(vehicle[2] - agl, abs=0.01)  # the model's lowest point is on the ground
        assert drawn_z - vehicle[2] > 1.0
        drawn = referee._context().heightmap
        assert drawn is not None and bottom == pytest.approx(drawn.height_at(vehicle[0], vehicle[1]), abs=0.4)
        ghost_lift = referee.layers["ghost"].lifts_m
        assert ghost_lift[0] == pytest.approx(drawn_z - vehicle[2], abs=1e-4)  # an estimate ghost stands beside it
        # true size: nothing to lift
        referee.set_vehicle_size(1.0)
        referee.frame(snap)
        assert float(handle.batched_positions[0][2]) == pytest.approx(vehicle[2], abs=1e-4)
    finally:
        referee.close()
        runtime.close()


def test_ground_lifts_raise_only_what_would_sink_and_never_more_than_the_growth():
    depth = np.array([0.126, 0.126, 0.126, 0.126], np.float32)
    boost = np.array([12.0, 12.0, 12.0, 1.0], np.float32)
    agl = np.array([0.15, 40.0, -3.0, 0.0], np.float32)  # resting, flying, below the ground (a wreck), true size
    lifts = ground_lifts_m(depth, boost, agl)
    np.testing.assert_allclose(lifts, [12 * 0.126 - 0.15, 0.0, 11 * 0.126, 0.0], atol=1e-5)
    assert ground_lifts_m(depth[:1], boost[:1], np.array([1.0], np.float32))[0] == pytest.approx(12 * 0.126 - 1.0)
