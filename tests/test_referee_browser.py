"""The referee in a real headless Chromium, through the API server at /referee/.

The page is proxied (HTTP and websocket, subprotocol included) by the API app running
in uvicorn; viser renders with SwiftShader. Two camps of quadrotors in pure red and
pure blue sit left and right of the camera; the screenshot must show red pixels
where the red vehicles project and blue ones where the blue vehicles do.
"""

from __future__ import annotations

import io
import os
import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from live_server import CHROMIUM_ARGS as BASE_CHROMIUM_ARGS
from live_server import WEBGL_ARGS, chromium_page, free_port, serving

from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium"),
]

CHROMIUM_ARGS = BASE_CHROMIUM_ARGS + WEBGL_ARGS
VIEWPORT = {"width": 1280, "height": 800}
RED, BLUE = "#ff0000", "#0000ff"
SCENARIO = {
    "name": "browser",
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "red", "color": RED}, {"name": "blue", "color": BLUE}],
    "groups": [
        {"name": "r", "count": 4, "model": "F450", "camp": "red", "altitude_m": 50,
         "layout": {"type": "grid", "spacing_m": 6, "center": {"east_m": -25}}},
        {"name": "b", "count": 4, "model": "F450", "camp": "blue", "altitude_m": 50,
         "layout": {"type": "grid", "spacing_m": 6, "center": {"east_m": 25}}},
    ],
}
CAMERA_POSITION, CAMERA_LOOK_AT = (0.0, -80.0, 110.0), (0.0, 0.0, 50.0)


@pytest.fixture
def live(tmp_path) -> Iterator[tuple[str, Runtime]]:
    """uvicorn serving the API app (with the referee proxy) in a thread."""
    port = free_port()
    settings = Settings(port=port, referee_port=free_port(), scenarios_dir=tmp_path)
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=1.0)
    referee = runtime.referee
    referee.set_vehicle_scale(12.0)  # 0.45 m quads are specks at 100 m
    for layer in ("grid", "homes", "labels", "trails"):  # only vehicles carry camp colours
        referee.panel.layer_boxes[layer].value = False
    referee.server.initial_camera.position = CAMERA_POSITION
    referee.server.initial_camera.look_at = CAMERA_LOOK_AT
    try:
        with serving(settings, runtime) as base:
            yield base, runtime
    finally:
        runtime.close()


@pytest.fixture
def page(live):
    base, runtime = live
    with chromium_page(VIEWPORT, CHROMIUM_ARGS) as (page, _):
        page.goto(f"{base}/referee/")
        deadline = time.monotonic() + 30
        while not runtime.referee.server.get_clients():
            assert time.monotonic() < deadline, "the page never connected to the referee"
            time.sleep(0.1)
        page.get_by_text("IMFlySim referee").first.wait_for(timeout=20_000)
        yield page


def _project(points: np.ndarray, position, look_at, fov_rad: float, width: int, height: int) -> np.ndarray:
    """Pinhole projection (OpenCV camera: x right, y down, z forward), world +Z up."""
    position, look_at = np.asarray(position, float), np.asarray(look_at, float)
    forward = look_at - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rel = points - position
    x, y, z = rel @ right, rel @ down, rel @ forward
    f = (height / 2) / np.tan(fov_rad / 2)
    return np.stack([width / 2 + f * x / z, height / 2 + f * y / z], axis=1)


def _masks(png: bytes):
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    red = (r > 120) & (r - np.maximum(g, b) > 60)
    blue = (b > 120) & (b - np.maximum(r, g) > 60)
    # Only the 3D view: not the panel (right), the software-WebGL notice (top left)
    # or the axes gizmo (bottom left), which have reds and blues of their own.
    view = np.zeros_like(red)
    view[160:, 80:860] = True
    return red & view, blue & view


def test_page_renders_the_camps_where_they_are(page, live):
    _, runtime = live
    snap = runtime.runner.latest
    from imflysim.referee.scene import enu_positions

    pos = enu_positions(snap)
    camps = np.array([info.camp for info in snap.nodes])
    fov = np.deg2rad(75.0)  # viser's default vertical field of view
    client = next(iter(runtime.referee.server.get_clients().values()))
    deadline = time.monotonic() + 30
    while True:
        try:
            fov = client.camera.fov
            break
        except AssertionError:  # the camera state has not arrived yet
            assert time.monotonic() < deadline
            time.sleep(0.1)
    red = blue = None
    while time.monotonic() < deadline:
        red, blue = _masks(page.screenshot())
        if red.sum() > 50 and blue.sum() > 50:
            break
        time.sleep(0.5)
    assert red is not None and red.sum() > 50 and blue.sum() > 50, (red.sum(), blue.sum())
    h, w = red.shape
    for camp, mask in (("red", red), ("blue", blue)):
        expected = _project(pos[camps == camp], CAMERA_POSITION, CAMERA_LOOK_AT, fov, w, h)
        lo, hi = expected.min(axis=0) - 40, expected.max(axis=0) + 40
        ys, xs = np.nonzero(mask)
        inside = (xs >= lo[0]) & (xs <= hi[0]) & (ys >= lo[1]) & (ys <= hi[1])
        assert inside.mean() > 0.9, f"{camp} pixels are not where the {camp} vehicles are ({lo}, {hi})"
        assert inside.sum() > 50
    red_x = np.nonzero(red)[1].mean()
    blue_x = np.nonzero(blue)[1].mean()
    assert red_x < w / 2 < blue_x  # red camp west (left), blue camp east (right)


def _sim(base: str) -> dict:
    return httpx.get(f"{base}/api/sim", timeout=10).json()


def _wait_state(base: str, state: str, timeout_s: float = 15.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        s = _sim(base)
        if s["state"] == state:
            return s
        assert time.monotonic() < deadline, f"state stayed {s['state']!r}, wanted {state!r}"
        time.sleep(0.1)


def test_start_and_pause_buttons_drive_the_simulation(page, live):
    base, _ = live
    assert _sim(base)["state"] == "ready"
    page.get_by_role("button", name="Start", exact=True).click()
    running = _wait_state(base, "running")
    time.sleep(1.0)
    page.get_by_role("button", name="Pause", exact=True).click()
    paused = _wait_state(base, "paused")
    assert paused["time_s"] > running["time_s"]
    time.sleep(0.5)
    assert _sim(base)["time_s"] == paused["time_s"]  # paused means paused
    page.get_by_role("button", name="Resume", exact=True).click()
    _wait_state(base, "running")


def test_invalid_scenario_change_in_the_panel_changes_nothing(page, live):
    base, _ = live
    page.get_by_role("button", name="Start", exact=True).click()
    _wait_state(base, "running")
    page.get_by_role("button", name="Pause", exact=True).click()
    before = _wait_state(base, "paused")
    scenario_before = httpx.get(f"{base}/api/scenario", timeout=10).json()
    page.get_by_text("Scenario", exact=True).first.click()  # expand the folder
    field = page.locator("xpath=//*[normalize-space(text())='Start time (UTC)']/ancestor::*[.//input][1]//input")
    field.fill("yesterday")
    time.sleep(0.5)  # let the value reach the server
    page.get_by_role("button", name="Apply", exact=True).click()
    page.get_by_text("not applied").first.wait_for(timeout=10_000)
    assert page.get_by_text("start_time").count() > 0
    after = _sim(base)
    assert (after["state"], after["time_s"], after["frame"], after["node_count"]) == (
        before["state"], before["time_s"], before["frame"], before["node_count"])
    assert httpx.get(f"{base}/api/scenario", timeout=10).json() == scenario_before
