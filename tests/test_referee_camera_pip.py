"""The referee's picture-in-picture of the selected node's camera (real headless Chromium, frames rendered with EGL).

The Camera folder is off by default (nothing streams, nothing is rendered). Chosen EO, it frames the console's
camera page (frontend/pip.html, the console pane's stream code) for the selected node: JPEG frames from
``WS /api/nodes/{id}/camera/stream`` with the labels' boxes; the frame follows a new selection; a node without
that camera says so and streams nothing.
"""

from __future__ import annotations

import os

import pytest

from console_helpers import ensure_frontend_built
from imflysim.referee.camera_pip import PIP_PAGE, CameraPip, PipChoice, pip_base_url
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from live_server import CHROMIUM_ARGS, WEBGL_ARGS, chromium_page, free_port, serving

SCENARIO = {
    "name": "referee-pip",
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "blue"}, {"name": "red"}],
    "groups": [
        {
            "name": "cam",
            "count": 2,
            "model": "imfly_quad",
            "camp": "blue",
            "altitude_m": 40,
            "estimator": "truth",
            "layout": {"type": "line", "spacing_m": 6},
            "cameras": [{"kind": "eo", "width_px": 320, "height_px": 240, "mount": {"gimbal_pitch_deg": 0}}],
        },
        {
            "name": "wing",
            "count": 2,
            "model": "imfly_fw",
            "camp": "red",
            "altitude_m": 40,
            "estimator": "truth",
            "layout": {"type": "line", "spacing_m": 10, "center": {"north_m": 25}},
        },
    ],
}
"""Two camera quadrotors side by side looking north at two wings 25 m ahead (the console camera test's picture)."""

PIXELS_JS = """async () => {
  const img = document.getElementById("camera-img");
  for (let tries = 0; ; tries += 1) {
    const src = img.src;
    try { await img.decode(); } catch (e) { if (img.src !== src && tries < 200) continue; throw e; }
    if (img.src !== src) continue;  // a newer frame replaced it (and revoked its URL) while it decoded
    const c = document.createElement("canvas");
    c.width = img.naturalWidth; c.height = img.naturalHeight;
    const g = c.getContext("2d");
    g.drawImage(img, 0, 0);
    window.__pipPixels = window.__pipPixels || [];
    window.__pipPixels.push(g.getImageData(0, 0, c.width, c.height).data);
    return [c.width, c.height, Number(img.dataset.cameraFrame)];
  }
}"""
"""The picture's pixels, kept in the page; (width, height, camera frame). Frames keep arriving while it decodes:
it takes the one that stayed on the page through its decode."""
CHANGED_JS = """() => {
  const [a, b] = window.__pipPixels;
  let changed = 0;
  for (let i = 0; i < a.length; i += 4) {
    if (Math.abs(a[i] - b[i]) + Math.abs(a[i + 1] - b[i + 1]) + Math.abs(a[i + 2] - b[i + 2]) > 60) changed += 1;
  }
  return changed;
}"""
"""Pixels that differ by more than 60 levels (summed over R, G, B) between the two frames kept."""
FRAMES_JS = """([node, n]) => {
  const img = document.getElementById("camera-img");
  return img.dataset.node === node && Number(img.dataset.frames || 0) >= n;
}"""
"""Whether the picture shows ``node``'s stream, ``n`` frames or more."""


def test_the_frames_address_follows_the_selection_and_a_node_without_the_camera_says_so(tmp_path):
    """No browser: what the folder shows for each choice and selection (and that off shows nothing)."""
    from imflysim.runtime import Runtime

    settings = Settings(port=free_port(), referee_port=0, scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO))
    try:
        import viser

        server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
        try:
            from imflysim.referee.focus import Focus

            focus = Focus()
            pip = CameraPip(server.gui, runtime, focus)
            snap = runtime.runner.latest
            assert pip.choice.value == PipChoice.OFF.value and pip.content == ""  # off by default
            focus.select(0)
            pip.refresh(snap)
            assert pip.content == ""  # still off: no frame, no stream
            pip.choice.value = PipChoice.EO.value
            pip.refresh(snap)
            base = f"http://127.0.0.1:{settings.port}{PIP_PAGE}"
            assert f'src="{base}?node=cam-1&amp;kind=eo&amp;hz=5"' in pip.content
            assert "height:329px" in pip.content  # 380 px wide at 320 × 240 (285 px), and 44 px for two text lines
            focus.select(1)
            pip.refresh(snap)
            assert 'data-node="cam-2"' in pip.content and "node=cam-2" in pip.content
            focus.select(2)
            pip.refresh(snap)
            assert "iframe" not in pip.content and "node &#x27;wing-1&#x27; has no eo camera" in pip.content
            pip.choice.value = PipChoice.IR.value
            focus.select(0)
            pip.refresh(snap)
            assert "iframe" not in pip.content and "has no ir camera" in pip.content
            focus.select(None)
            pip.refresh(snap)
            assert "select a node" in pip.content
            assert runtime.cameras.renders == 0  # the referee itself renders nothing
        finally:
            server.stop()
    finally:
        runtime.close()
    assert pip_base_url("0.0.0.0", 8000) == "" and pip_base_url("::1", 8000) == "http://[::1]:8000"


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium")
def test_the_picture_in_picture_streams_the_selected_nodes_camera_with_its_boxes(tmp_path):
    from playwright.sync_api import expect

    from imflysim.runtime import Runtime

    ensure_frontend_built()
    settings = Settings(port=free_port(), referee_port=free_port(), scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=1.0)
    referee = runtime.referee
    assert referee is not None
    pip = referee.camera_pip
    try:
        with (
            serving(settings, runtime) as base,
            chromium_page({"width": 1400, "height": 900}, CHROMIUM_ARGS + WEBGL_ARGS) as (page, errors),
        ):
            page.set_default_timeout(120_000)
            page.goto(f"{base}/referee/")
            page.get_by_text("Picture-in-picture").first.wait_for()
            referee.panel.node.value = "cam-1"  # as a click on the vehicle or View → Node does
            expect(page.locator("iframe.imflysim-pip")).to_have_count(0)  # off by default
            assert runtime.cameras.renders == 0
            pip.choice.value = PipChoice.EO.value
            frame = page.frame_locator("iframe.imflysim-pip[data-node=cam-1]")
            frame.locator("#camera-img").wait_for(state="attached")
            pip_page = next(f for f in page.frames if "node=cam-1" in f.url)
            pip_page.wait_for_function(FRAMES_JS, arg=["cam-1", 1], timeout=120_000)
            width, height, first = pip_page.evaluate(PIXELS_JS)
            assert (width, height) == (320, 240)
            boxes = frame.locator("#camera-boxes rect")
            ids = {boxes.nth(k).get_attribute("data-node") for k in range(boxes.count())}
            assert ids == {"wing-1", "wing-2"}, ids  # the two wings ahead, boxed
            assert frame.locator("#camera-labels").inner_text().count("(red)") == 2
            runtime.start()
            seen = int(frame.locator("#camera-img").get_attribute("data-frames") or 0)
            pip_page.wait_for_function(FRAMES_JS, arg=["cam-1", seen + 5], timeout=120_000)
            _, _, later = pip_page.evaluate(PIXELS_JS)
            assert later > first  # newer camera frames arrived
            assert pip_page.evaluate(CHANGED_JS) >= 100  # the wings flew on (~18 m/s): the picture changed
            # a new selection: the frame streams the other node's camera
            referee.panel.node.value = "cam-2"
            page.locator("iframe.imflysim-pip[data-node=cam-2]").wait_for(state="attached")
            expect(page.locator("iframe.imflysim-pip[data-node=cam-1]")).to_have_count(0)
            other = page.frame_locator("iframe.imflysim-pip[data-node=cam-2]")
            other.locator("#camera-img").wait_for(state="attached")
            cam2 = next(f for f in page.frames if "node=cam-2" in f.url)
            cam2.wait_for_function(FRAMES_JS, arg=["cam-2", 1], timeout=120_000)
            expect(other.locator("#camera-status")).to_contain_text("cam-2 eo")
            # a node without the camera: the folder says so, no frame
            referee.panel.node.value = "wing-1"
            expect(page.get_by_text("node 'wing-1' has no eo camera")).to_be_visible()
            expect(page.locator("iframe.imflysim-pip")).to_have_count(0)
            assert errors == []
    finally:
        runtime.close()
