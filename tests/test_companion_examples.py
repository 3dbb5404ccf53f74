"""The two shipped companion examples against a served simulation (issue 16): ``examples/companion_offboard.py``
(MAVSDK flies node pair-1 in Offboard over its real MAVLink endpoint while it exchanges messages over REST) and
``examples/companion_ws.mjs`` (Node.js on pair-2's companion WebSocket), at the same time, each hearing the other
through the data link. uvicorn serves the app; the runtime flies real JSBSim in real time.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
import urllib.request
from pathlib import Path

import pytest

from imflysim.runtime import Runtime
from imflysim.settings import Settings
from live_server import free_port, serving
from mavlink_client import free_offset

pytest.importorskip("mavsdk")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
NODE = shutil.which("node")
SCENARIO = textwrap.dedent(
    """
    name: companion-examples
    seed: 3
    origin: {lat_deg: 32.568, lon_deg: 116.785, alt_m: 25.0}
    camps: [{name: red, color: "#e03c31"}]
    groups:
      - name: pair
        count: 2
        model: imfly_quad
        camp: red
        altitude_m: 25
        estimator: truth
        layout: {type: line, spacing_m: 20}
    datalink: {}
    """
)


def _last_json(output: str) -> dict:
    return json.loads(output.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_the_mavsdk_and_node_examples_fly_and_talk_through_a_served_simulation(tmp_path):
    scenario = tmp_path / "companion.yaml"
    scenario.write_text(SCENARIO)
    settings = Settings(
        scenario=scenario, referee_port=0, port=free_port(), mavlink_port_offset=free_offset(), autostart=False
    )
    runtime = Runtime(settings, speed=1.0)
    try:
        with serving(settings, runtime) as url:
            start = json.loads(urllib.request.urlopen(f"{url}/api/nodes/pair-1", timeout=10).read())["state"]
            urllib.request.urlopen(urllib.request.Request(f"{url}/api/sim/start", method="POST"), timeout=10)
            node_proc = None
            if NODE is not None:
                node_proc = subprocess.Popen(
                    [NODE, "--experimental-websocket", str(EXAMPLES / "companion_ws.mjs"), "--server", url,
                     "--node", "pair-2", "--seconds", "12"],
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                )  # fmt: skip
            flown = subprocess.run(
                [sys.executable, str(EXAMPLES / "companion_offboard.py"), "--server", url, "--node", "pair-1",
                 "--seconds", "8", "--speed", "3", "--heading", "90"],
                capture_output=True, text=True, timeout=180,
            )  # fmt: skip
            assert flown.returncode == 0, flown.stdout + flown.stderr
            report = _last_json(flown.stdout)
            state = json.loads(urllib.request.urlopen(f"{url}/api/nodes/pair-1", timeout=10).read())
            if node_proc is not None:
                out, err = node_proc.communicate(timeout=60)
                assert node_proc.returncode == 0, out + err
                talked = _last_json(out)
    finally:
        runtime.close()
    # MAVSDK flew pair-1 in Offboard: east at 3 m/s for 8 s (the first second accelerating)
    assert report["flight_mode"] == "OFFBOARD", report
    assert report["moved_m"] > 12.0, report
    assert state["state"]["position_ned_m"][1] - start["position_ned_m"][1] > 12.0  # the server saw it too
    assert report["messages_sent"] >= 6
    if node_proc is None:
        pytest.skip("node is not on this machine: the Node.js example was not run")
    # the two companions heard each other through the data link (the radio model)
    assert talked["sent"] >= 10 and talked["acknowledged"] == talked["sent"] and talked["errors"] == [], talked
    assert talked["heard_from"] == ["pair-1"] and talked["heard"] >= 5, talked
    assert report["heard_from"] == ["pair-2"] and report["messages_heard"] >= 5, report
