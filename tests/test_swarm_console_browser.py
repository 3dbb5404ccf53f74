"""The console's formation panel in a real headless Chromium: it lists the formations with their RMS slot
error, and changing one reaches the running simulation's onboard computers (``POST /api/swarm/formation``).
The API app serves the built page (frontend/dist) in uvicorn; behind it a real runtime (JSBSim, the autopilot,
the formation follower in the shards)."""

from __future__ import annotations

import os
import re

import pytest

from console_helpers import ensure_frontend_built
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from live_server import chromium_page, free_port, serving
from scenario_factory import scenario_dict

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,  # a real Chromium
    pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium"),
]

SCENARIO = scenario_dict(
    groups=[
        {
            "name": "pair",
            "count": 3,
            "model": "imfly_quad",
            "camp": "red",
            "altitude_m": 30,
            "estimator": "truth",
            "layout": {"type": "line", "spacing_m": 10},
            "formation": {"shape": "line_abreast", "spacing_m": 10},
        }
    ]
)


def test_the_formation_panel_shows_the_error_and_changes_the_shape(tmp_path):
    from playwright.sync_api import expect

    ensure_frontend_built()
    settings = Settings(port=free_port(), referee_port=0, scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=1.0)
    runtime.start()
    try:
        with serving(settings, runtime) as base, chromium_page({"width": 1400, "height": 850}) as (page, errors):
            page.goto(f"{base}/console/")
            row = page.locator("#fm-table tr[data-group=pair]")
            expect(row).to_contain_text("line_abreast", timeout=60_000)
            expect(row.locator(".fm-rms")).to_have_text(re.compile(r"^\d+\.\d\d$"), timeout=60_000)
            page.select_option("#fm-shape", "column")
            page.fill("#fm-spacing", "12")
            page.click("#fm-apply")
            expect(page.locator("#results")).to_contain_text("column, 12 m", timeout=30_000)
            expect(row).to_contain_text("column", timeout=30_000)
            track = runtime.runner.simulation.swarm.formations["pair"]
            assert (track.shape.value, track.spacing_m) == ("column", 12.0)
            assert errors == []
    finally:
        runtime.close()
