"""The console shows each node's ground-link quality (real headless Chromium, real nodes, real MAVLink).

With the scenario's ground link modelled, each node's ground radio reports RADIO_STATUS (SiK's
system 51) on the console's link; the console keeps the last one per node
(``GET /api/console/nodes``: ``link.radio``) and the node list shows the weaker direction's
margin over the noise in its "radio" column, graded good / fair / poor. Without a model the
column says "–" (test_console_browser.py's scenario).
"""

from __future__ import annotations

import json
import os
import time
import urllib.request

import pytest

from console_helpers import CONSOLE_YAML, ensure_frontend_built, start_endpoints
from imflysim.settings import Settings
from live_server import chromium_page, free_port, serving

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium"),
]

VIEWPORT = {"width": 1400, "height": 850}
"""The operator's screen (test_console_browser.py's)."""
LINKED_YAML = (
    CONSOLE_YAML
    + """\
datalink:
  ground_stations:
    - {name: gcs, position: {north_m: -50, east_m: 150}}
"""
)


def test_each_nodes_ground_link_quality_is_in_the_node_list(tmp_path):
    from imflysim.runtime import Runtime

    ensure_frontend_built()
    (tmp_path / "linked.yaml").write_text(LINKED_YAML)
    settings = Settings(
        port=free_port(), scenario=tmp_path / "linked.yaml", scenarios_dir=tmp_path, referee_port=0, mavlink=False
    )
    runtime = Runtime(settings, speed=1.0)
    start_endpoints(runtime)
    runtime.start()
    try:
        with serving(settings, runtime) as base, chromium_page(VIEWPORT) as (page, errors):
            deadline = time.monotonic() + 60
            radios: dict = {}
            while time.monotonic() < deadline:
                with urllib.request.urlopen(f"{base}/api/console/nodes", timeout=10) as r:
                    nodes = json.load(r)
                radios = {n["node_id"]: n["link"]["radio"] for n in nodes}
                if all(radios.values()):
                    break
                time.sleep(0.5)
            assert all(radios.values()), radios
            for node_id, radio in radios.items():
                # a 20 dBm SiK pair a few hundred metres apart: far above the noise both ways
                assert radio["margin_db"] > 20 and radio["rssi_dbm"] < -20 and radio["age_s"] < 5, (node_id, radio)
            page.goto(f"{base}/console/")
            cells = page.locator("table.nodes td.radio")
            cells.first.wait_for(timeout=60_000)
            deadline = time.monotonic() + 30
            texts: list[str] = []
            while time.monotonic() < deadline:
                texts = cells.all_text_contents()
                if len(texts) == 3 and all(t.endswith(" dB") for t in texts):
                    break
                page.wait_for_timeout(300)
            assert len(texts) == 3 and all(t.endswith(" dB") and int(t.split()[0]) > 20 for t in texts), texts
            assert page.locator("table.nodes td.radio.radio-good").count() == 3
            title = page.locator("table.nodes td.radio").first.get_attribute("title") or ""
            assert "RSSI" in title and "dBm" in title and "txbuf" in title
            assert errors == []
    finally:
        runtime.close()
