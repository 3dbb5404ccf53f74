"""Terrain: a heightmap under every node's ground contact, AGL over a hill, landing on a slope (JSBSim)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imflysim.errors import ScenarioError
from imflysim.frames import LocalFrame
from imflysim.physics.terrain import Heightmap
from imflysim.sim.client import NodeClient
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.simulation import Simulation
from scenario_factory import BASE, scenario_dict

ORIGIN = tuple(BASE["origin"].values())
HILL_N, HILL_HEIGHT_M, HILL_SIGMA_M = 250.0, 40.0, 70.0
RES_M = 10.0


def _hill_grid() -> list[list[float]]:
    """A Gaussian hill on a 600 m × 200 m grid whose south-west post is at (−100, −100)."""
    north = -100.0 + RES_M * np.arange(61)
    east = -100.0 + RES_M * np.arange(21)
    nn, ee = np.meshgrid(north, east, indexing="ij")
    return (HILL_HEIGHT_M * np.exp(-((nn - HILL_N) ** 2 + ee**2) / (2 * HILL_SIGMA_M**2))).round(3).tolist()


def _terrain() -> dict:
    return {"grid": _hill_grid(), "resolution_m": RES_M, "south_west": {"north_m": -100, "east_m": -100}}


def _hill_height(north: float, east: float = 0.0) -> float:
    return HILL_HEIGHT_M * math.exp(-((north - HILL_N) ** 2 + east**2) / (2 * HILL_SIGMA_M**2))


def test_heightmap_interpolates_bilinearly_and_holds_its_edges():
    h = Heightmap(np.array([[0.0, 10.0], [20.0, 30.0]]), 0.0, 0.0, 100.0, 5.0)
    assert h.elevation_m(0.0, 0.0) == 5.0 and h.elevation_m(100.0, 100.0) == 35.0
    assert h.elevation_m(50.0, 50.0) == pytest.approx(20.0)
    assert h.elevation_m(-500.0, 50.0) == pytest.approx(10.0)  # south of the grid: the southern edge
    with pytest.raises(ScenarioError, match="exactly one of file or grid"):
        validate_scenario(scenario_dict(environment={"terrain": {"resolution_m": 10}}))
    with pytest.raises(ScenarioError, match="environment.terrain.file"):
        validate_scenario(scenario_dict(environment={"terrain": {"file": "/nonexistent/hill.npy", "resolution_m": 10}}))


def test_heightmap_files_npy_and_png(tmp_path):
    from PIL import Image

    grid = np.array([[0, 50], [100, 200]], dtype=np.uint8)
    np.save(tmp_path / "hill.npy", grid.astype(float))
    Image.fromarray(grid[::-1]).save(tmp_path / "hill.png")  # image row 0 is the north edge
    for name, scale in (("hill.npy", 1.0), ("hill.png", 0.5)):
        s = validate_scenario(
            scenario_dict(environment={"terrain": {"file": name, "resolution_m": 50, "scale_m": scale}}),
            base_dir=tmp_path,
        )
        sim = Simulation(s)
        assert sim.terrain.elevation_m(25.0, 25.0) == pytest.approx(ORIGIN[2] + 87.5 * scale)  # mid-cell


@pytest.mark.slow
def test_a_quadrotor_mission_over_a_hill_keeps_its_agl_and_lands_on_the_slope():
    legs = [{"command": "takeoff", "alt_m": 20}]
    legs += [
        {"command": "waypoint", "north_m": n, "east_m": 0, "alt_m": 20, "alt_frame": "terrain"}
        for n in range(50, 401, 50)
    ]
    slope_n = HILL_N + HILL_SIGMA_M  # the steepest part of the hill's northern flank: back up to it, land there
    legs += [
        {"command": "waypoint", "north_m": slope_n, "east_m": 0, "alt_m": 20, "alt_frame": "terrain"},
        {"command": "land", "north_m": slope_n, "east_m": 0},
    ]
    # estimator: truth — the landing point is checked within 3 m of truth, and the default GPS's own slow error
    # (τ = 60 s) is about that; the EKF's accuracy is tests/test_estimator.py's
    group = {
        "name": "q",
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 0,
        "mission": {"items": legs},
        "estimator": "truth",
    }
    sim = Simulation(validate_scenario(scenario_dict(groups=[group], environment={"terrain": _terrain()})))
    h = NodeClient(sim, 0)
    frame = LocalFrame(*ORIGIN)
    reached_agl, agl_in_cruise = [], []
    while sim.time_s < 300 and not (h.mission_done and h.landed):
        snap = sim.step()
        assert snap.status[0] == 0, snap.crash_reasons
        st = snap.states[0]
        n, e, _ = (float(c) for c in frame.ned(st[0], st[1], st[2]))
        # JSBSim's AGL is over the heightmap under the node
        assert st[2] - st[3] == pytest.approx(ORIGIN[2] + _hill_height(n, e), abs=0.6)
        if 1 <= h.mission_cur <= 9:
            agl_in_cruise.append(float(st[3]))
        for ev in h.drain_events():
            if ev.kind == "mission_item_reached" and 1 <= ev.seq <= 9:
                reached_agl.append(float(st[3]))
    assert h.mission_done and h.landed
    assert len(reached_agl) == 9 and all(abs(a - 20.0) < 4.0 for a in reached_agl), reached_agl
    assert min(agl_in_cruise) > 10.0  # straight legs between posts 50 m apart over a 40 m hill
    st = sim.latest.states[0]
    n, e, _ = (float(c) for c in frame.ned(st[0], st[1], st[2]))
    assert n == pytest.approx(slope_n, abs=3.0)
    assert st[3] < 0.5 and st[2] == pytest.approx(ORIGIN[2] + _hill_height(n, e), abs=0.6)  # on the slope
