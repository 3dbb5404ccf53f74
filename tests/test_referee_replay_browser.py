"""The referee's timeline driving a replay, in a real headless Chromium (through the API server at /referee/).

A short real run of two camps of wings flying east is recorded, then served by ``imflysim replay``'s runtime.
The timeline's slider spans the whole recording; scrubbing it in the browser seeks the replay itself, so
``GET /api/sim`` reports the moment scrubbed to and the vehicles are drawn where the recording has them then
(each camp's colour at the projections of the recorded positions through the camera the browser reports).
Play and Hold on the timeline play and pause the replay the REST routes control.
"""

from __future__ import annotations

import io
import os
import time

import httpx
import numpy as np
import pytest

from imflysim.recording.recorder import Recorder
from imflysim.recording.replay import RecordedRun
from imflysim.referee import camera as cam
from imflysim.referee.scene import enu_positions
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from live_server import CHROMIUM_ARGS, WEBGL_ARGS, chromium_page, free_port, serving
from recording_helpers import fly

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,  # a real flight recorded, then a real Chromium
    pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium"),
]

VIEWPORT = {"width": 1280, "height": 800}
RED, BLUE = "#ff0000", "#0000ff"
SCENARIO = {
    "name": "replay-browser",
    "seed": 5,
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "red", "color": RED}, {"name": "blue", "color": BLUE}],
    "groups": [
        {
            "name": "r",
            "count": 2,
            "model": "c172x",
            "camp": "red",
            "altitude_m": 300,
            "heading_deg": 90,
            "layout": {"type": "line", "spacing_m": 120},
        },
        {
            "name": "b",
            "count": 2,
            "model": "c172x",
            "camp": "blue",
            "altitude_m": 300,
            "heading_deg": 90,
            "layout": {"type": "line", "spacing_m": 120, "center": {"north_m": 400}},
        },
    ],
}
RECORD_S = 8.0
SHOT_TIMEOUT_MS = 180_000
SETTLE_S = 240.0
"""How long the test waits for the loaded machine's software WebGL (patience, not a threshold)."""


def _camp_masks(png: bytes):
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    red = (r > 120) & (r - np.maximum(g, b) > 60)
    blue = (b > 120) & (b - np.maximum(r, g) > 60)
    view = np.zeros_like(red)
    view[160:, 80:860] = True  # not the panel, the software-WebGL notice or the axes gizmo
    return red & view, blue & view


@pytest.fixture
def replay_page(tmp_path):
    recorder = Recorder(tmp_path / "recordings")
    live = fly(validate_scenario(SCENARIO), RECORD_S, recorder)
    (path,) = recorder.close()
    settings = Settings(port=free_port(), referee_port=free_port(), scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, speed=1.0, replay=RecordedRun(path))
    referee = runtime.referee
    referee.set_vehicle_size(4.0)
    for layer in ("ground", "grid", "homes", "labels", "trails", "missions"):  # only the vehicles in camp colours
        referee.panel.layer_boxes[layer].value = False
    everywhere = np.concatenate([enu_positions(live[0]), enu_positions(live[-1])])
    pose = cam.frame_points(everywhere)
    referee.server.initial_camera.position = tuple(pose.position)
    referee.server.initial_camera.look_at = tuple(pose.look_at)
    referee.director.set_targets(pose, pose)
    referee.director.go(cam.CameraPreset.OVERVIEW)
    try:
        with serving(settings, runtime) as base:
            with chromium_page(VIEWPORT, CHROMIUM_ARGS + WEBGL_ARGS) as (page, errors):
                page.set_default_timeout(SHOT_TIMEOUT_MS)
                page.goto(f"{base}/referee/")
                page.get_by_text("IMFlySim referee").first.wait_for()
                yield page, base, runtime, live, errors
    finally:
        runtime.close()


def _client_view(runtime):
    deadline = time.monotonic() + SETTLE_S
    while time.monotonic() < deadline:
        clients = list(runtime.referee.server.get_clients().values())
        view = cam.CameraView.of_client(clients[0].camera) if clients else None
        if view is not None:
            return view
        time.sleep(0.1)
    raise AssertionError("the browser never reported its camera")


def _scrub_in_browser(page, runtime, base: str, time_s: float, want) -> None:
    """Type ``time_s`` into the timeline slider's number field; wait for the replay, REST and the view to be there."""
    field = page.locator("xpath=//*[normalize-space(text())='Time (s)']/ancestor::*[.//input][1]//input").last
    field.fill(f"{time_s:g}")
    field.press("Enter")
    deadline = time.monotonic() + SETTLE_S
    while runtime.runner.latest.frame != want.frame or runtime.referee._shown.frame != want.frame:
        assert time.monotonic() < deadline, f"the scrub to {time_s} s never reached the replay"
        time.sleep(0.1)


def _drawn_where_recorded(page, runtime, snapshot) -> tuple[list[str], cam.CameraView]:
    """What is missing from a screenshot: each vehicle's camp colour where ``snapshot`` has it, projected with
    the camera the browser reports as the shot is taken (its first report can be viser's default pose, from
    before the page applied the initial camera)."""
    png = page.screenshot(timeout=SHOT_TIMEOUT_MS)
    view = _client_view(runtime)
    red, blue = _camp_masks(png)
    drawn = runtime.referee.vehicles.drawn_positions(snapshot)  # a vehicle on the ground stands on it at any size
    px, depth = view.project(drawn)
    if not ((depth > 0).all() and view.in_view(drawn).all()):
        return [f"the browser's camera {view.position.round(1)} does not see the recorded vehicles"], view
    out = []
    for info, p in zip(snapshot.nodes, px):
        mask = red if info.camp == "red" else blue
        patch = mask[int(p[1]) - 8 : int(p[1]) + 9, int(p[0]) - 8 : int(p[0]) + 9]
        if patch.sum() < 3:
            out.append(f"{info.node_id} not drawn at {p.round(1)} (t = {snapshot.time_s:.3f} s)")
    return out, view


def test_scrubbing_the_referee_timeline_seeks_the_replay(replay_page):
    page, base, runtime, live, errors = replay_page
    panel = runtime.referee.panel
    _client_view(runtime)  # the page is up
    # The timeline spans the whole recording, not what the referee has drawn so far.
    assert (panel.time_slider.min, panel.time_slider.max) == (0.0, pytest.approx(RECORD_S))
    assert httpx.get(f"{base}/api/sim", timeout=10).json()["state"] == "ready"
    by_time = {round(s.time_s, 6): s for s in live}
    shown = {}
    for time_s in (6.0, 1.5):
        want = by_time[round(float(runtime.replay.times_s[runtime.replay.index_at(time_s)]), 6)]
        _scrub_in_browser(page, runtime, base, time_s, want)
        status = httpx.get(f"{base}/api/sim", timeout=10).json()
        assert (status["time_s"], status["frame"]) == (want.time_s, want.frame)  # REST sees the moment scrubbed to
        node = httpx.get(f"{base}/api/nodes/{live[0].nodes[1].node_id}", timeout=10).json()
        assert node["state"]["lat_deg"] == want.node_state(1)["lat_deg"]
        deadline = time.monotonic() + SETTLE_S
        missing, view = _drawn_where_recorded(page, runtime, want)
        while missing and time.monotonic() < deadline:
            time.sleep(1.0)
            missing, view = _drawn_where_recorded(page, runtime, want)
        assert not missing, missing
        shown[time_s] = want
    moved = np.linalg.norm(
        view.project(enu_positions(shown[6.0]))[0] - view.project(enu_positions(shown[1.5]))[0], axis=1
    )
    assert np.median(moved) > 30  # 4.5 s of flight apart: the drawn vehicles moved on screen
    # Play and Hold on the timeline play and pause the replay itself.
    page.get_by_role("button", name="Play", exact=True).click()
    deadline = time.monotonic() + SETTLE_S
    while httpx.get(f"{base}/api/sim", timeout=10).json()["state"] != "running":
        assert time.monotonic() < deadline, "Play on the timeline did not play the replay"
        time.sleep(0.2)
    page.get_by_role("button", name="Hold", exact=True).click()
    while httpx.get(f"{base}/api/sim", timeout=10).json()["state"] != "paused":
        assert time.monotonic() < deadline, "Hold on the timeline did not pause the replay"
        time.sleep(0.2)
    assert not errors
