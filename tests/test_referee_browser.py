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
from pathlib import Path

import httpx
import numpy as np
import pytest

from imflysim.referee import camera as cam
from imflysim.referee.labels import label_box_px
from imflysim.referee.scene import enu_positions
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from live_server import CHROMIUM_ARGS as BASE_CHROMIUM_ARGS
from live_server import WEBGL_ARGS, chromium_page, free_port, serving

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,  # a real Chromium per test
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
        {
            "name": "r",
            "count": 4,
            "model": "F450",
            "camp": "red",
            "altitude_m": 50,
            "layout": {"type": "grid", "spacing_m": 6, "center": {"east_m": -25}},
        },
        {
            "name": "b",
            "count": 4,
            "model": "F450",
            "camp": "blue",
            "altitude_m": 50,
            "layout": {"type": "grid", "spacing_m": 6, "center": {"east_m": 25}},
        },
    ],
}
CAMERA_POSITION, CAMERA_LOOK_AT = (0.0, -80.0, 110.0), (0.0, 0.0, 50.0)
SHOT_TIMEOUT_MS = 180_000
"""Software WebGL on a shared, loaded machine: a first frame of the full scene can take a while."""
SETTLE_S = 240.0
"""How long a test waits for the scene to arrive in the browser (patience, not a threshold)."""


@pytest.fixture
def live(tmp_path) -> Iterator[tuple[str, Runtime]]:
    """uvicorn serving the API app (with the referee proxy) in a thread."""
    port = free_port()
    settings = Settings(port=port, referee_port=free_port(), scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=1.0)
    referee = runtime.referee
    referee.set_vehicle_size(12.0)  # 0.45 m quads are specks at 100 m
    for layer in ("ground", "grid", "homes", "labels", "trails", "missions"):  # only vehicles carry camp colours
        referee.panel.layer_boxes[layer].value = False
    referee.server.initial_camera.position = CAMERA_POSITION
    referee.server.initial_camera.look_at = CAMERA_LOOK_AT
    referee.server.initial_camera.fov = np.deg2rad(75.0)
    referee.director.set_targets(*[cam.CameraPose(np.array(CAMERA_POSITION), np.array(CAMERA_LOOK_AT))] * 2)
    try:
        with serving(settings, runtime) as base:
            yield base, runtime
    finally:
        runtime.close()


@pytest.fixture
def page(live):
    base, runtime = live
    with chromium_page(VIEWPORT, CHROMIUM_ARGS) as (page, _):
        page.set_default_timeout(SHOT_TIMEOUT_MS)  # clicks wait for a busy software-rendering page
        page.goto(f"{base}/referee/")
        deadline = time.monotonic() + SETTLE_S
        while not runtime.referee.server.get_clients():
            assert time.monotonic() < deadline, "the page never connected to the referee"
            time.sleep(0.1)
        page.get_by_text("IMFlySim referee").first.wait_for()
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
    deadline = time.monotonic() + SETTLE_S
    while True:
        try:
            fov = client.camera.fov
            break
        except AssertionError:  # the camera state has not arrived yet
            assert time.monotonic() < deadline
            time.sleep(0.1)
    red = blue = None
    while time.monotonic() < deadline:
        red, blue = _masks(page.screenshot(timeout=SHOT_TIMEOUT_MS))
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


def _wait_state(base: str, state: str, timeout_s: float = 60.0) -> dict:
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
    page.get_by_text("not applied").first.wait_for()
    assert page.get_by_text("start_time").count() > 0
    after = _sim(base)
    assert (after["state"], after["time_s"], after["frame"], after["node_count"]) == (
        before["state"],
        before["time_s"],
        before["frame"],
        before["node_count"],
    )
    assert httpx.get(f"{base}/api/scenario", timeout=10).json() == scenario_before


# -- the default scenario, as a new user first sees it ---------------------------------------------

DEFAULT_SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "default.yaml"


@pytest.fixture
def default_live(tmp_path):
    """The default scenario served as ``make run`` serves it (referee through the proxy), MAVLink off."""
    import yaml

    port = free_port()
    settings = Settings(port=port, referee_port=free_port(), scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(yaml.safe_load(DEFAULT_SCENARIO.read_text())), speed=1.0)
    try:
        with serving(settings, runtime) as base:
            with chromium_page(VIEWPORT, CHROMIUM_ARGS) as (page, errors):
                page.goto(f"{base}/referee/")
                page.set_default_timeout(SHOT_TIMEOUT_MS)
                page.get_by_text("IMFlySim referee").first.wait_for()
                yield page, runtime, errors
    finally:
        runtime.close()


def _client_view(runtime, timeout_s: float = SETTLE_S):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        clients = list(runtime.referee.server.get_clients().values())
        view = cam.CameraView.of_client(clients[0].camera) if clients else None
        if view is not None:
            return clients[0], view
        time.sleep(0.1)
    raise AssertionError("the browser never reported its camera")


def _settled_screenshot(page, runtime, timeout_s: float = SETTLE_S):
    """A screenshot once the scene has arrived: camp-coloured pixels in the view and the labels placed."""
    deadline = time.monotonic() + timeout_s
    shot = None
    while time.monotonic() < deadline:
        shot = page.screenshot(timeout=SHOT_TIMEOUT_MS)
        red, blue = _camp_masks(shot)
        if red.sum() > 30 and blue.sum() > 30 and runtime.referee.layers["labels"].placed:
            return shot
        time.sleep(0.5)
    return shot


def _camp_masks(png: bytes):
    """Pixels of the default scenario's camp colours (#e03c31 red, #2f6fdf blue, lit and shaded)."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    red = (r > 110) & (r - np.maximum(g, b) > 70)
    blue = (b > 110) & (b - r > 60) & (b - g > 25)
    view = np.zeros_like(red)
    view[160:, 80:860] = True  # not the panel, the WebGL notice or the axes gizmo
    return red & view, blue & view


def test_first_view_of_the_default_scenario_frames_every_node(default_live):
    page, runtime, errors = default_live
    png = _settled_screenshot(page, runtime)
    client, view = _client_view(runtime)
    assert view.same_as(runtime.referee.layers["labels"].view)  # the camera the screenshot was taken with
    snap = runtime.runner.latest
    pos = runtime.referee.vehicles.drawn_positions(snap)  # a vehicle resting on the ground is drawn standing on it
    # Every node projects inside the viewport, through the camera pose and fov the browser reports.
    region = cam.free_region(view.width_px, view.height_px)
    px, depth = view.project(pos)
    assert (depth > 0).all()
    assert view.in_view(pos, region).all(), px[~view.in_view(pos, region)]
    # Each vehicle shows its camp's colour where it projects (the camp-coloured mission paths and
    # homes are thin lines and dots; a vehicle drawn ≥ 20 px gives a blob). The automatic size
    # reaches a loaded browser a little after the first frame: look again until the deadline.
    camps = np.array([info.camp for info in snap.nodes])

    def missing(shot: bytes) -> list[str]:
        red, blue = _camp_masks(shot)
        out = []
        for camp, mask in (("red", red), ("blue", blue)):
            if mask.sum() <= 30:
                out.append(f"no {camp} pixels")
            for p in px[camps == camp]:
                patch = mask[int(p[1]) - 10 : int(p[1]) + 11, int(p[0]) - 10 : int(p[0]) + 11]
                if patch.sum() < 3:
                    out.append(f"no {camp} vehicle drawn at {p}")
        return out

    deadline = time.monotonic() + SETTLE_S
    while missing(png) and time.monotonic() < deadline:
        time.sleep(1.0)
        png = page.screenshot(timeout=SHOT_TIMEOUT_MS)
    assert not missing(png), missing(png)
    # The ground reads as ground: no white void; the sky is above it.
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    scene = img[200:780, 80:860]
    white = (scene.min(axis=2) > 235).mean()
    assert white < 0.05, f"{white:.0%} of the view is white"
    assert not errors


def test_shown_labels_do_not_overlap(default_live):
    page, runtime, errors = default_live
    png = _settled_screenshot(page, runtime)
    client, view = _client_view(runtime)
    labels = runtime.referee.layers["labels"]
    assert labels.view is not None and labels.view.same_as(cam.CameraView.of_client(client.camera))
    shown = [(h.text, np.asarray(h.position)) for h in labels.handles if h.visible]
    assert len(shown) >= 3
    # Boxes from the projections of the shown labels' positions, viser's label size and anchor.
    boxes = []
    for text, position in shown:
        ((x, y),) = view.project(position[None])[0]
        w, h = label_box_px(text)
        boxes.append((x - w / 2, y - h, x + w / 2, y))
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert not (a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]), (a, b)
    # The size model holds for what the browser drew: each label's white background lies inside its box.
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    whiteish = img.min(axis=2) > 225
    for (x0, y0, x1, y1), (text, _) in zip(boxes, shown):
        inner = whiteish[int(y0) + 2 : int(y1) - 2, int(x0) + 4 : int(x1) - 4]
        assert inner.mean() > 0.3, f"label {text!r} is not drawn in its box"
        ring = np.concatenate([whiteish[int(y0) - 6, int(x0) : int(x1)], whiteish[int(y1) + 6, int(x0) : int(x1)]])
        assert ring.mean() < 0.5, f"label {text!r} is drawn bigger than its box"


def test_timeline_scrub_moves_the_vehicles_in_the_browser(default_live):
    page, runtime, errors = default_live
    _settled_screenshot(page, runtime)
    client, view = _client_view(runtime)
    for layer in ("labels", "missions", "trails", "homes"):  # only the vehicles in camp colours
        runtime.referee.panel.layer_boxes[layer].value = False
    runtime.set_speed(4.0)
    runtime.start()
    deadline = time.monotonic() + SETTLE_S
    while runtime.runner.latest.time_s < 12.0:
        assert time.monotonic() < deadline, "the simulation did not reach 12 s"
        time.sleep(0.2)
    runtime.pause()
    time.sleep(1.0)
    live_png = page.screenshot(timeout=SHOT_TIMEOUT_MS)
    live_snap = runtime.referee._shown
    # Scrub in the browser: type a time into the timeline slider's number field.
    field = page.locator("xpath=//*[normalize-space(text())='Time (s)']/ancestor::*[.//input][1]//input").last
    field.fill("2")
    field.press("Enter")
    deadline = time.monotonic() + SETTLE_S
    while runtime.referee.timeline.state.value != "paused" or abs(runtime.referee.timeline.cursor_s - 2.0) > 0.15:
        assert time.monotonic() < deadline, "the scrub never reached the referee"
        time.sleep(0.1)
    time.sleep(1.5)
    past_png = page.screenshot(timeout=SHOT_TIMEOUT_MS)
    past_snap = runtime.referee._shown
    # the moment shown is the recent past's snapshot at or before 2 s: the buffer holds the moments the referee
    # drew, at 4x about 0.2 s of simulated time apart, so it can be that much earlier
    kept = runtime.referee.past.at(2.0)
    assert kept is not None and past_snap.time_s == kept.time_s and 1.5 < past_snap.time_s <= 2.0 + 1e-9
    assert live_snap.time_s > 11.0
    # The vehicles moved on screen: each camp's colour centroid follows the projected positions.
    camps = np.array([info.camp for info in live_snap.nodes])
    wings = np.array(["wing" in info.group for info in live_snap.nodes])
    for snap, png in ((live_snap, live_png), (past_snap, past_png)):
        px, _ = view.project(enu_positions(snap))
        red, _ = _camp_masks(png)
        ys, xs = np.nonzero(red)
        expect = px[(camps == "red") & wings]
        near = np.min(np.hypot(xs[:, None] - expect[:, 0], ys[:, None] - expect[:, 1]), axis=0)
        assert np.median(near) < 25, "the red wings are not drawn where that moment has them"
    moved = np.linalg.norm(
        view.project(enu_positions(live_snap))[0] - view.project(enu_positions(past_snap))[0], axis=1
    )
    assert np.median(moved[wings]) > 40  # ~10 s of flight at 17 m/s, seen from ~1 km
