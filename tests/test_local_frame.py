"""One local frame across the simulator: the snapshot, the autopilot and scenario missions agree.

Every check holds a local position against an independent WGS-84 conversion
(``wgs84.py``), 600 m and more from the origin, where a spherical projection and the
WGS-84 tangent plane differ by 0.2–0.3 % of the distance (≈ 1.5 m at this latitude).
"""

from __future__ import annotations

import math

import numpy as np

import wgs84
from autopilot_helpers import node, vehicle
from imflysim.autopilot.interface import FlightMode, MissionItem, OffboardSetpoint
from imflysim.schema.scenario import MissionItemSpec
from imflysim.sim import missions
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario

ORIGIN = (32.568, 116.785, 25.0)  # scenario_factory's origin
START = (150.0, 600.0)
"""Where the vehicle starts, north/east of the scenario origin: its home (and local
origin) is not the autopilot's reference."""


def _airborne_quad() -> Simulation:
    g = {
        "name": "q",
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 30,
        "estimator": "truth",
        "positions": [{"north_m": START[0], "east_m": START[1]}],
    }
    return Simulation(make_scenario(groups=[g]))


def test_the_autopilot_flies_on_the_snapshot_frame():
    sim = _airborne_quad()
    snap = sim.step()
    est = vehicle(sim, 0).group.est  # white box: what the controllers see
    st = snap.node_state(0)
    expected = wgs84.geodetic_to_ned(st["lat_deg"], st["lon_deg"], st["alt_amsl_m"], ORIGIN)
    assert np.allclose(snap.ned_m[0], expected, rtol=0, atol=1e-6)
    assert np.allclose(est.pos[0], expected, rtol=0, atol=1e-6)
    assert math.hypot(*expected[:2]) > 600


def test_an_offboard_local_setpoint_is_the_point_about_the_nodes_origin():
    sim = _airborne_quad()
    sim.step()
    h = node(sim, 0)
    origin = h.status().local_origin
    assert origin is not None and origin.frame.origin == (h.home.lat_deg, h.home.lon_deg, h.home.alt_amsl_m)
    target_local = (200.0, 565.685, -20.0)
    for _ in range(3):
        h.offboard_setpoint(OffboardSetpoint(position_ned_m=target_local))
        sim.step()
    assert h.set_mode(FlightMode.OFFBOARD).ok
    geodetic = wgs84.ned_to_geodetic(*target_local, origin.frame.origin)
    expected = wgs84.geodetic_to_ned(*geodetic, ORIGIN)  # the same point in the autopilot's frame
    ap = vehicle(sim, 0)  # white box: the controller's setpoint
    assert np.allclose(ap.group.pos_sp[ap.k], expected, rtol=0, atol=1e-6)


def test_a_mission_waypoint_is_its_geodetic_point_in_the_autopilots_frame():
    sim = _airborne_quad()
    sim.step()
    h = node(sim, 0)
    lat, lon, _ = wgs84.ned_to_geodetic(START[0] + 100.0, START[1] + 600.0, 0.0, ORIGIN)
    item = MissionItem(seq=0, command=16, frame=0, lat_deg=lat, lon_deg=lon, alt_m=80.0)  # AMSL
    assert h.mission_upload([item]).ok and h.set_mode(FlightMode.MISSION).ok
    sim.step()
    ap = vehicle(sim, 0)  # white box: the controller's setpoint
    assert np.allclose(ap.group.pos_sp[ap.k], wgs84.geodetic_to_ned(lat, lon, 80.0, ORIGIN), rtol=0, atol=1e-6)


def test_scenario_mission_metres_are_the_scenario_frame():
    spec = MissionItemSpec(command="waypoint", north_m=-250.0, east_m=650.0, alt_m=30.0)
    item = missions.spec_to_item(0, spec, ORIGIN)
    lat, lon, _ = wgs84.ned_to_geodetic(-250.0, 650.0, 0.0, ORIGIN)  # on the plane through the origin
    assert abs(item.lat_deg - lat) < 1e-10 and abs(item.lon_deg - lon) < 1e-10  # 1e-10° ≈ 11 µm
    (moved,) = missions.shift_items([item], 40.0, -700.0, ORIGIN)  # a formation slot's offset
    lat, lon, _ = wgs84.ned_to_geodetic(-210.0, -50.0, 0.0, ORIGIN)
    assert abs(moved.lat_deg - lat) < 1e-9 and abs(moved.lon_deg - lon) < 1e-9
