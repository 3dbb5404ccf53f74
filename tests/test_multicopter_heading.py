"""A multicopter that turns to face its next waypoint tilts towards the waypoint while it turns."""

import numpy as np

from autopilot_helpers import local, one


def test_a_quadrotor_facing_north_heads_east_to_an_east_waypoint_while_it_yaws():
    """The inner loops hold roll and pitch angles and a yaw rate: the tilt must be taken about the heading the vehicle
    has. Taken about the heading it turns to (east), a forward tilt while it still faces north flies it north."""
    mission = {"items": [{"command": "waypoint", "north_m": 0.0, "east_m": 80.0, "alt_m": 30.0}]}
    sim = one("imfly_quad", altitude_m=30.0, heading_deg=0.0, mission=mission)
    start = local(sim)
    moved = start
    while sim.time_s < 30.0:  # a bound, not a threshold: a vehicle that never turns fails below
        snap = sim.step()
        if abs(np.degrees(snap.node_state(0)["euler_rad"]["yaw"])) > 45.0:
            break  # the first half of the turn
        moved = local(sim)
    north, east = (moved - start)[:2]
    assert abs(np.degrees(snap.node_state(0)["euler_rad"]["yaw"])) > 45.0, "it never turned to face the waypoint"
    assert sim.time_s > 0.5
    assert east > 0.3 and abs(north) < 0.3 * east
