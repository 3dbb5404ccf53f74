"""The referee draws the running data link: ground stations, jamming zones and links coloured by quality.

Server side: the feed (``referee/datalink_feed.py``) turns the coordinator's data link into
the overlays (a ground link per node to its station, the inter-UAV links that carried
traffic, the jammers with their state). In the browser (real headless Chromium): the links
show as quality-coloured lines and the panel's "Data links" box hides them.
"""

from __future__ import annotations

import io
import time
from collections.abc import Iterator

import numpy as np
import pytest

from imflysim.datalink.messages import MessageKind
from imflysim.referee.service import RefereeService
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.boundary import SendMessage
from imflysim.sim.scenarios import validate_scenario
from live_server import CHROMIUM_ARGS as BASE_CHROMIUM_ARGS
from live_server import WEBGL_ARGS, chromium_page, free_port, serving

SCENARIO = {
    "name": "linked",
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "red", "color": "#e03c31"}, {"name": "blue", "color": "#2f6fdf"}],
    "groups": [
        {
            "name": "wing",
            "count": 3,
            "model": "imfly_fw",
            "camp": "red",
            "altitude_m": 120,
            "estimator": "truth",
            "layout": {"type": "line", "spacing_m": 80},
        },
        {
            "name": "quad",
            "count": 1,
            "model": "imfly_quad",
            "camp": "blue",
            "altitude_m": 0,
            "estimator": "truth",
            "layout": {"center": {"north_m": -150}},
        },
    ],
    "datalink": {
        "inter_uav": {"radio": {"preset": "wifi_mesh_2g4"}},
        "ground_stations": [
            {"name": "red-gcs", "position": {"north_m": 0, "east_m": 200}, "camps": ["red"]},
            {"name": "blue-gcs", "position": {"north_m": -150, "east_m": 200}, "camps": ["blue"]},
        ],
        "jammers": [
            {"name": "zone", "position": {"north_m": 600, "east_m": 0}, "radius_m": 200, "noise_rise_db": 30},
            {"name": "beam", "position": {"north_m": -600, "east_m": 0}, "eirp_dbm": 30, "start_s": 1000},
        ],
    },
}


@pytest.fixture
def runtime(tmp_path) -> Iterator[Runtime]:
    rt = Runtime(
        Settings(scenarios_dir=tmp_path, referee_port=0, mavlink=False), validate_scenario(SCENARIO), speed=None
    )
    yield rt
    rt.close()


def _beacons(runtime: Runtime, until_s: float) -> None:
    """Every wing broadcasts at 5 Hz (to its camp's channel) until ``until_s``."""
    sim = runtime.runner.simulation
    while sim.time_s < until_s:
        for i in range(3):
            sim.submit(i, SendMessage(b"beacon" * 10, MessageKind.BROADCAST))
        runtime.runner.run_until(sim.time_s + 0.2)


def test_the_feed_draws_stations_jammers_and_links_by_quality(runtime):
    referee = RefereeService(runtime, port=free_port(), start_thread=False)
    try:
        _beacons(runtime, 1.2)
        referee.frame()
        ov = referee.overlays
        assert {(s.name, s.camp) for s in ov.stations} == {("red-gcs", "red"), ("blue-gcs", "blue")}
        red = next(s for s in ov.stations if s.name == "red-gcs")
        assert np.allclose(red.position_enu_m[:2], (200.0, 0.0), atol=0.5)  # east, north
        zones = {z.name: z for z in ov.jamming}
        assert zones["zone"].radius_m == 200 and zones["zone"].strength == 1.0  # on from the start
        assert zones["beam"].strength < 0.1 and 1_000 < zones["beam"].radius_m < 1e6  # off until 1000 s
        links = {(e.a, e.b): e.quality for e in ov.links}
        for node in ("wing-1", "wing-2", "wing-3"):
            assert links[(node, "red-gcs")] > 0.9  # a few hundred metres from a SiK station
        assert links[("quad", "blue-gcs")] > 0.9
        inter = {k: q for k, q in links.items() if not k[1].endswith("gcs")}
        assert ("wing-1", "wing-2") in inter and all(0.0 <= q <= 1.0 for q in inter.values())
        assert not any("quad" in k for k in inter)  # the camps are on their own channels
        drawn = referee.layers["links"]
        assert drawn.unresolved == [] and len(drawn.handles[0].points) == len(ov.links)
        assert referee.layers["stations"].handles and len(referee.layers["jamming"].handles) == 2
        runtime.switch_jammer("beam", True)
        runtime.runner.run_until(runtime.runner.latest.time_s + 0.6)
        referee.frame()
        assert {z.name: z.strength for z in referee.overlays.jamming}["beam"] == 1.0
    finally:
        referee.close()


# -- in the browser -------------------------------------------------------------------------------

CHROMIUM_ARGS = BASE_CHROMIUM_ARGS + WEBGL_ARGS
VIEWPORT = {"width": 1280, "height": 800}
SHOT_TIMEOUT_MS = 180_000
"""A software-rendered frame on a loaded machine can take minutes (test_referee_browser.py's figure)."""
SETTLE_S = 120.0


def _green(png: bytes) -> int:
    """Pixels of a good link's colour in the 3D view (quality 1 is rgb 40, 200, 80; drawn over the
    ground it shows pale, ≈ 156, 212, 171 under software WebGL; the ground imagery is below g 160)."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    mask = (g > 190) & (g - r > 40) & (g - b > 20)
    mask[:160] = False  # not the panel, the notice or the gizmo
    mask[:, :80] = False
    mask[:, 860:] = False
    return int(mask.sum())


@pytest.mark.slow
@pytest.mark.browser
def test_links_show_in_the_browser_and_the_data_links_box_hides_them(tmp_path):
    settings = Settings(port=free_port(), referee_port=free_port(), scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=None)
    try:
        _beacons(runtime, 1.2)
        with serving(settings, runtime) as base, chromium_page(VIEWPORT, CHROMIUM_ARGS) as (page, errors):
            page.goto(f"{base}/referee/")
            page.set_default_timeout(SHOT_TIMEOUT_MS)
            page.get_by_text("IMFlySim referee").first.wait_for()
            shown = 0
            deadline = time.monotonic() + SETTLE_S
            while time.monotonic() < deadline and shown < 200:
                time.sleep(0.5)
                shown = _green(page.screenshot(timeout=SHOT_TIMEOUT_MS))
            assert shown >= 200, f"the ground links never showed green ({shown} px)"
            page.get_by_text("Layers", exact=True).first.click()  # open the panel's (collapsed) Layers folder
            page.get_by_text("Data links", exact=True).click()
            deadline = time.monotonic() + SETTLE_S
            while runtime.referee.layers["links"].visible and time.monotonic() < deadline:
                time.sleep(0.2)
            hidden = shown
            deadline = time.monotonic() + SETTLE_S
            while time.monotonic() < deadline and hidden > shown // 10:
                time.sleep(0.5)
                hidden = _green(page.screenshot(timeout=SHOT_TIMEOUT_MS))
            assert hidden <= shown // 10, (shown, hidden)
            assert not runtime.referee.layers["links"].visible
    finally:
        runtime.close()
