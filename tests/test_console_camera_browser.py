"""The console's camera pane (real headless Chromium, real nodes, real MAVLink, frames rendered with EGL).

The operator focuses a node in the node list and picks a camera kind; the pane opens
``WS /api/nodes/{id}/camera/stream`` and shows its JPEG frames with the labels' boxes over
them. A node without that camera says why (the REST route's 404 text); "off" streams nothing.
"""

from __future__ import annotations

import os

import pytest

from console_helpers import ensure_frontend_built, start_endpoints
from imflysim.settings import Settings
from live_server import chromium_page, free_port, serving

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium"),
]

VIEWPORT = {"width": 1400, "height": 850}
"""The operator's screen (test_console_browser.py's)."""
CAMERA_YAML = """\
name: console-camera
origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
camps: [{name: blue}, {name: red}]
groups:
  - name: cam
    model: imfly_quad
    camp: blue
    altitude_m: 40
    estimator: truth
    cameras: [{kind: eo, width_px: 320, height_px: 240, mount: {gimbal_pitch_deg: 0}}]
  - {name: wing, count: 2, model: imfly_fw, camp: red, altitude_m: 40, estimator: truth,
     layout: {type: line, spacing_m: 10, center: {north_m: 20}}}
"""

SNAPSHOT_JS = """async () => {
  const img = document.getElementById("camera-img");
  await img.decode();
  const c = document.createElement("canvas");
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext("2d");
  g.drawImage(img, 0, 0);
  window.__cameraPixels = window.__cameraPixels || [];
  window.__cameraPixels.push(g.getImageData(0, 0, c.width, c.height).data);
  return [c.width, c.height, Number(img.dataset.cameraFrame)];
}"""
CHANGED_JS = """() => {
  const [a, b] = window.__cameraPixels;
  let changed = 0;
  for (let i = 0; i < a.length; i += 4) {
    if (Math.abs(a[i] - b[i]) + Math.abs(a[i + 1] - b[i + 1]) + Math.abs(a[i + 2] - b[i + 2]) > 60) changed += 1;
  }
  return changed;
}"""
"""How many pixels differ by more than 60 levels (summed over R, G, B) between the two frames kept."""


def test_the_camera_pane_streams_the_focused_nodes_frames_with_their_boxes(tmp_path):
    from playwright.sync_api import expect

    from imflysim.runtime import Runtime

    ensure_frontend_built()
    (tmp_path / "camera.yaml").write_text(CAMERA_YAML)
    settings = Settings(
        port=free_port(), scenario=tmp_path / "camera.yaml", scenarios_dir=tmp_path, referee_port=0, mavlink=False
    )
    runtime = Runtime(settings, speed=1.0)
    start_endpoints(runtime)  # the simulation waits at t = 0 until the first frame is on the page
    try:
        with serving(settings, runtime) as base, chromium_page(VIEWPORT) as (page, errors):
            page.goto(f"{base}/console/")
            page.locator("tr.node[data-node=cam] td").nth(1).click()
            expect(page.locator("#camera-status")).to_have_text("off", timeout=15_000)
            assert runtime.cameras.renders == 0  # nothing is drawn while the pane is off
            page.select_option("#camera-kind", "eo")
            image = page.locator("#camera-img")
            frames_js = "n => Number(document.getElementById('camera-img').dataset.frames || 0) >= n"
            page.wait_for_function(frames_js, arg=1, timeout=60_000)
            width, height, first = page.evaluate(SNAPSHOT_JS)
            assert (width, height) == (320, 240)
            # the labels' boxes over the picture: the two wings 20 m ahead, at the camera's height
            boxes = page.locator("#camera-boxes rect")
            ids = {boxes.nth(k).get_attribute("data-node") for k in range(boxes.count())}
            assert ids == {"wing-1", "wing-2"}, ids
            assert page.locator("#camera-labels").inner_text().count("(red)") == 2
            runtime.start()
            page.wait_for_function(frames_js, arg=int(image.get_attribute("data-frames") or 0) + 5, timeout=60_000)
            _, _, later = page.evaluate(SNAPSHOT_JS)
            assert later > first  # newer camera frames arrived
            changed = page.evaluate(CHANGED_JS)
            assert changed >= 100, changed  # the wings flew on (at ~18 m/s): the picture changed
            # a node without that camera: the pane says why, from the server's own words
            page.locator("tr.node[data-node=wing-1] td").nth(1).click()
            expect(page.locator("#camera-status")).to_contain_text("has no eo camera", timeout=30_000)
            expect(page.locator("#camera-view")).to_be_hidden()
            assert errors == []
    finally:
        runtime.close()
