"""The swarm layer in the referee: formation slots and slot errors drawn, the scoreboard fed, a node taken
out by an engagement (``on_hit: remove``) gone from the scene — on a real runtime (JSBSim) and a real viser
server; the scoreboard in a real headless Chromium."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator

import numpy as np
import pytest

from imflysim.referee.scene import HIDDEN_SCALE
from imflysim.referee.service import RefereeService
from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from live_server import CHROMIUM_ARGS, chromium_page, free_port, serving
from scenario_factory import scenario_dict


def _quad(name, camp, north, east):
    return {
        "name": name,
        "count": 1,
        "model": "imfly_quad",
        "camp": camp,
        "altitude_m": 30,
        "estimator": "truth",
        "positions": [{"north_m": north, "east_m": east}],
    }


SCENARIO = scenario_dict(
    groups=[
        _quad("red-a", "red", -50, 0),
        _quad("blue-a", "blue", 0, 0),
        {
            "name": "pair",
            "count": 3,
            "model": "imfly_quad",
            "camp": "red",
            "altitude_m": 30,
            "estimator": "truth",
            "layout": {"type": "line", "spacing_m": 10, "center": {"north_m": 0, "east_m": 300}},
            "formation": {"shape": "column", "spacing_m": 10},
        },
    ],
    engagement={
        "weapon": {"half_angle_deg": 10, "range_m": 100, "dwell_s": 1.0, "pk": 1.0, "ammunition": 2},
        "unarmed_camps": ["blue"],
        "on_hit": "remove",
        "end": "never",
    },
)


@pytest.fixture
def runtime(tmp_path) -> Iterator[Runtime]:
    settings = Settings(referee_port=0, scenarios_dir=tmp_path, mavlink=False, autostart=False)
    rt = Runtime(settings, validate_scenario(SCENARIO), speed=None)
    yield rt
    rt.close()


def test_formation_slots_scores_and_a_removed_node(runtime):
    referee = RefereeService(runtime, port=free_port(), start_thread=False)
    try:
        snap = runtime.runner.run_until(1.5)
        referee.frame()
        slots = {s.node_id: np.array(s.position_enu_m) for s in referee.overlays.slots}
        assert sorted(slots) == ["pair-2", "pair-3"]
        track = runtime.runner.simulation.swarm.formations["pair"]
        followers, ned = track.slot_positions_ned(snap)
        for node_id, (n, e, d) in zip(followers, ned):
            assert np.allclose(slots[node_id], (e, n, -d))
        layer = referee.layers["formation"]
        assert len(layer.handles) == 2  # the slot rings and the error lines
        errors = np.asarray(layer.handles[1].points)
        pos = {info.node_id: snap.ned_m[info.index] for info in snap.nodes}
        n, e, d = pos["pair-2"]
        assert np.allclose(errors[0, 0], (e, n, -d), atol=1e-3)  # a line from the vehicle to its slot
        rows = {r.camp: r for r in referee.overlays.scores}
        assert rows["red"].score == 1.0 and rows["red"].note.startswith("4/4 left, 1 shots")
        assert rows["blue"].note.startswith("0/1 left")
        board = referee.panel.scoreboard(snap)
        assert "1 shots" in board and "0/1 left" in board
        blue = snap.index_of("blue-a")
        assert snap.status[blue] == 3  # NodeStatus.OUT
        batches = referee.vehicles
        for key, idx in batches.members.items():
            if blue in idx:
                k = list(idx).index(blue)
                assert batches.handles[key].batched_scales[k] <= HIDDEN_SCALE  # removed from the scene
    finally:
        referee.close()


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium")
def test_the_scoreboard_in_the_browser(tmp_path):
    settings = Settings(port=free_port(), referee_port=free_port(), scenarios_dir=tmp_path, mavlink=False)
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=None)
    try:
        runtime.runner.run_until(1.5)
        with (
            serving(settings, runtime) as base,
            chromium_page({"width": 1280, "height": 800}, CHROMIUM_ARGS) as (
                page,
                _,
            ),
        ):
            page.set_default_timeout(180_000)
            page.goto(f"{base}/referee/")
            deadline = time.monotonic() + 240.0
            while not runtime.referee.server.get_clients():
                assert time.monotonic() < deadline, "the page never connected to the referee"
                time.sleep(0.1)
            page.get_by_text("IMFlySim referee").first.wait_for()
            page.get_by_text("0/1 left", exact=False).first.wait_for()
            page.get_by_text("4/4 left, 1 shots", exact=False).first.wait_for()
            assert math.isfinite(runtime.runner.latest.time_s)
    finally:
        runtime.close()
