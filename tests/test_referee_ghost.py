"""The estimate ghost: a translucent vehicle at the EKF's estimate beside the truth vehicle.

A quadrotor hovers on its EKF while its GPS carries a 25 m northward bias step: the estimate
follows the biased fixes and the autopilot holds the *estimate* still, so truth and estimate
part by ~25 m. The ghost must sit at the estimate the REST API reports
(GET /api/nodes/{id}/sensors, "estimate"), for the selected node, and for every node with an
EKF when the all-nodes layer is on; in a real headless Chromium the ghost's pixels are where the
estimate projects and the vehicle's where the truth does.
"""

from __future__ import annotations

import io
import os
import time

import httpx
import numpy as np
import pytest

from imflysim import frames
from imflysim.referee import camera as cam
from imflysim.referee.ghost import GHOST_OPACITY, GHOST_RGB, EstimateGhostLayer, estimates_enu
from imflysim.referee.scene import enu_positions
from imflysim.referee.service import RefereeService
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from live_server import CHROMIUM_ARGS, WEBGL_ARGS, chromium_page, free_port, serving

RED = "#ff0000"
BIAS_AT_S, RUN_S = 15.0, 45.0
SCENARIO = {
    "name": "ghost",
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "red", "color": RED}],
    "groups": [
        {
            "name": "q",
            "model": "imfly_quad",
            "camp": "red",
            "altitude_m": 0,
            "sensors": {"failures": [{"sensor": "gps", "kind": "bias_step", "at_s": BIAS_AT_S, "bias": [25.0, 0, 0]}]},
            "mission": {
                "items": [
                    {"command": "takeoff", "alt_m": 30},
                    {"command": "loiter_unlim", "north_m": 0, "east_m": 0, "alt_m": 30},
                ]
            },
        },
        {
            "name": "t",
            "model": "imfly_quad",
            "camp": "red",
            "altitude_m": 0,
            "estimator": "truth",
            "layout": {"center": {"north_m": -300}},
        },
    ],
}


def _rest_estimate_enu(base: str, node_id: str, origin) -> np.ndarray:
    est = httpx.get(f"{base}/api/nodes/{node_id}/sensors", timeout=10).json()["estimate"]
    return np.array(frames.geodetic_to_enu(est["lat_deg"], est["lon_deg"], est["alt_amsl_m"], *origin), float)


def test_the_ghost_follows_the_selected_nodes_estimate_and_all_nodes_on_request(tmp_path):
    settings = Settings(port=free_port(), referee_port=0, scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO))
    referee = RefereeService(runtime, port=free_port(), start_thread=False)
    try:
        snap = runtime.runner.run_until(RUN_S)
        ghost, ghosts = referee.layers["ghost"], referee.layers["ghosts"]
        assert isinstance(ghost, EstimateGhostLayer) and ghost.visible and not ghosts.visible
        referee.frame(snap)
        assert not ghost.shown.any()  # nothing selected: no ghost
        referee.focus.select(0)
        referee.frame(snap)
        assert ghost.shown.tolist() == [True, False]
        with serving(settings, runtime) as base:
            rest = _rest_estimate_enu(base, snap.nodes[0].node_id, snap.origin)
        np.testing.assert_allclose(ghost.positions_enu[0], rest, atol=0.05)
        truth = enu_positions(snap)[0]
        gap = rest - truth
        assert 18.0 < gap[1] < 32.0 and abs(gap[0]) < 6.0  # the GPS bias: the estimate ~25 m north of the truth
        handle = next(iter(ghost.handles.values()))
        np.testing.assert_allclose(handle.batched_positions[0], rest, atol=0.05)
        assert handle.batched_scales[0] == pytest.approx(referee.vehicles.scales()[0], rel=1e-5)
        assert handle.batched_scales[1] < 1e-3  # the truth-estimator node has no ghost
        referee.focus.select(1)  # a node without an EKF: no ghost, even selected
        referee.frame(snap)
        assert not ghost.shown.any()
        referee.layers["ghost"].set_visible(False)
        referee.panel.layer_boxes["ghosts"].value = True
        referee.frame(runtime.runner.run_until(RUN_S + 0.5))
        assert ghosts.shown.tolist() == [True, False] and not ghost.shown.any()
    finally:
        referee.close()
        runtime.close()


def test_a_paused_referee_redraws_the_ghost_for_a_new_size_or_selection(tmp_path):
    settings = Settings(referee_port=0, scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO))
    referee = RefereeService(runtime, port=free_port(), start_thread=False)
    try:
        snap = runtime.runner.run_until(RUN_S)
        referee.frame(snap)
        ghost = referee.layers["ghost"]
        handle = next(iter(ghost.handles.values()))
        referee.focus.select(0)
        referee.frame(snap)  # the same snapshot (paused): the selection alone draws the ghost
        assert ghost.shown.tolist() == [True, False]
        referee.set_vehicle_size(10.0)
        referee.frame(snap)  # still paused: the ghost takes the vehicles' new size
        assert handle.batched_scales[0] == pytest.approx(referee.vehicles.scales()[0], rel=1e-5)
        assert referee.vehicles.scales()[0] == pytest.approx(10.0 * referee.vehicles.true_scales[0], rel=1e-5)
    finally:
        referee.close()
        runtime.close()


def test_estimates_enu_rotates_the_estimated_attitude_like_the_vehicles(tmp_path):
    runtime = Runtime(Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False), validate_scenario(SCENARIO))
    try:
        snap = runtime.runner.run_until(10.0)
        has, pos, wxyz = estimates_enu(snap)
        assert has.tolist() == [True, False]
        from imflysim.referee.scene import enu_quats

        truth_q = enu_quats(snap)[0]
        assert abs(float(np.dot(wxyz[0], truth_q))) > 0.999  # before the bias the EKF's attitude is the truth's
        assert np.linalg.norm(pos[0] - enu_positions(snap)[0]) < 8.0
    finally:
        runtime.close()


def _masks(png: bytes):
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    red = (r > 120) & (r - np.maximum(g, b) > 60)
    ghost = (r > 120) & (r - b > 40) & (g - b > 25) & (r - g < 60)  # the ghost's amber over the sky
    view = np.zeros_like(red)
    view[160:, 80:860] = True  # not the panel, the WebGL notice or the axes gizmo
    return red & view, ghost & view


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium")
def test_the_ghost_is_drawn_at_the_estimate_beside_the_vehicle_in_the_browser(tmp_path):
    assert GHOST_RGB[2] < 60 and GHOST_OPACITY >= 0.5  # what _masks looks for
    settings = Settings(port=free_port(), referee_port=free_port(), scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=1.0)
    referee = runtime.referee
    snap = runtime.runner.run_until(RUN_S)
    truth = enu_positions(snap)[0]
    referee.set_vehicle_size(10.0)
    for layer in ("ground", "grid", "homes", "labels", "trails", "missions"):
        referee.panel.layer_boxes[layer].value = False
    referee.focus.select(0)
    # from the west at the vehicle's height, 110 m away: the sky behind, north to the left
    look_at = truth + (0.0, 12.0, 0.0)
    position = look_at + (-110.0, 0.0, 0.0)
    referee.server.initial_camera.position = tuple(position)
    referee.server.initial_camera.look_at = tuple(look_at)
    referee.server.initial_camera.fov = np.deg2rad(40.0)
    referee.director.set_targets(*[cam.CameraPose(position, look_at)] * 2)
    try:
        with serving(settings, runtime) as base:
            estimate = _rest_estimate_enu(base, snap.nodes[0].node_id, snap.origin)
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
                red = ghost = None
                shot = b""
                while time.monotonic() < deadline:
                    shot = page.screenshot(timeout=180_000)
                    red, ghost = _masks(shot)
                    if red.sum() > 40 and ghost.sum() > 40:
                        break
                    time.sleep(0.5)
                clients = list(referee.server.get_clients().values())
                view = cam.CameraView.of_client(clients[0].camera) if clients else view  # as the shot was taken
    finally:
        runtime.close()
    if os.environ.get("IMFLYSIM_SAVE_SHOTS"):
        (tmp_path / "ghost.png").write_bytes(shot)
    assert view is not None and red is not None and ghost is not None
    assert red.sum() > 40 and ghost.sum() > 40, (red.sum(), ghost.sum())
    (tu, tv), (gu, gv) = view.project(np.stack([truth, estimate]))[0]
    ys, xs = np.nonzero(red)
    assert abs(xs.mean() - tu) < 15 and abs(ys.mean() - tv) < 15  # the vehicle at the truth
    ys, xs = np.nonzero(ghost)
    assert abs(xs.mean() - gu) < 15 and abs(ys.mean() - gv) < 15  # the ghost at the estimate
    assert abs(gu - tu) > 150  # and the two apart, as far as the estimate is from the truth
