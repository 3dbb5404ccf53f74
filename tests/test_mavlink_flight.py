"""Fly a real simulated quadrotor through MAVLink only: arm, take off, mission, reached.

The simulation (JSBSim + the PX4-style autopilot) runs in a SimRunner at ×8 real time; the test talks to node 0's
offboard port with pymavlink like a script
written for PX4 SITL would, and watches MISSION_ITEM_REACHED for every waypoint.
"""

from __future__ import annotations

import textwrap
import time

import pytest
from pymavlink.dialects.v20 import common as mav

from imflysim.mavlink import MavlinkService
from imflysim.sim.runner import SimRunner
from imflysim.sim.scenarios import parse_scenario
from mavlink_client import Client, free_offset

QUAD_YAML = textwrap.dedent(
    """\
    name: mavlink-flight
    origin: {lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}
    camps: [{name: blue}]
    groups:
      - {name: quad, model: imfly_quad, camp: blue, altitude_m: 0}
    """
)


@pytest.fixture
def flying():
    # paced (×8), not flat out: a script talks in wall-clock time, and at full speed the
    # vehicle would auto-disarm (COM_DISARM_PRFLT) between ARM and MISSION_START on a busy machine
    runner = SimRunner(parse_scenario(QUAD_YAML, "mavlink-flight"), speed=8.0)
    svc = MavlinkService.for_runner(runner, port_offset=free_offset())
    c = Client(svc.ports(0).offboard_local, target=1)
    try:
        yield runner, svc, c
    finally:
        c.close()
        svc.close()
        runner.close()


@pytest.mark.slow
def test_arm_takeoff_mission_and_every_waypoint_reached(flying):
    runner, svc, c = flying
    runner.start()
    c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    hb = c.wait("HEARTBEAT", timeout=5)
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR
    home = c.wait("HOME_POSITION", timeout=10)
    assert home is not None
    lat0, lon0 = home.latitude * 1e-7, home.longitude * 1e-7
    d = 0.0004  # ≈ 45 m
    pts = [(lat0 + d, lon0), (lat0 + d, lon0 + d * 1.4), (lat0, lon0 + d * 1.4), (lat0, lon0)]
    items = [
        mav.MAVLink_mission_item_int_message(
            1,
            1,
            0,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            mav.MAV_CMD_NAV_TAKEOFF,
            1,
            1,
            0,
            0,
            0,
            0.0,
            int(lat0 * 1e7),
            int(lon0 * 1e7),
            20.0,
            0,
        )
    ]
    for k, (lat, lon) in enumerate(pts, start=1):
        items.append(
            mav.MAVLink_mission_item_int_message(
                1,
                1,
                k,
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                mav.MAV_CMD_NAV_WAYPOINT,
                0,
                1,
                0,
                2.0,
                0,
                0.0,
                int(lat * 1e7),
                int(lon * 1e7),
                20.0,
                0,
            )
        )
    c.send(mav.MAVLink_mission_count_message(1, 1, len(items), 0))
    while True:
        m = c.wait(("MISSION_REQUEST_INT", "MISSION_ACK"), timeout=5)
        assert m is not None
        if m.get_type() == "MISSION_ACK":
            break
        c.send(items[m.seq])
    assert m.type == mav.MAV_MISSION_ACCEPTED, c.wait("STATUSTEXT", timeout=1).text

    ready = c.wait(
        "SYS_STATUS", timeout=10, cond=lambda m: m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
    )
    assert ready is not None, "never ready to arm"  # what QGC shows as "Ready To Fly"
    ack = c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=5)
    assert ack.result == mav.MAV_RESULT_ACCEPTED, c.wait("STATUSTEXT", timeout=1).text
    ack = c.command(mav.MAV_CMD_MISSION_START, 0, 0, timeout=5)
    assert ack.result == mav.MAV_RESULT_ACCEPTED, ack
    reached: set[int] = set()
    max_alt = 0.0
    deadline = time.monotonic() + 120
    while len(reached) < len(items) and time.monotonic() < deadline:
        m = c.wait(("MISSION_ITEM_REACHED", "GLOBAL_POSITION_INT"), timeout=1)
        if m is None:
            continue
        if m.get_type() == "MISSION_ITEM_REACHED":
            reached.add(m.seq)
        else:
            max_alt = max(max_alt, m.relative_alt / 1000)
    assert reached == set(range(len(items))), (
        reached,
        runner.simulation.time_s,
        runner.latest.autopilot_status(0),
        svc.stats()[0],
    )
    assert 3.0 < max_alt < 30.0  # it climbed (telemetry is wall-clock paced, the sim runs ×8)
    assert svc.handler_errors == 0
