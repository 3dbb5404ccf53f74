"""One local frame, end to end: a client that commands the local position it reads gets there.

A real simulated quadrotor (JSBSim + the autopilot, in a SimRunner faster than real time)
behind a real MavlinkService; the test is a pymavlink script on the offboard port, as
written for PX4 SITL: take off, stream SET_POSITION_TARGET_LOCAL_NED to a point 600 m
from the local origin, switch to Offboard, wait. It then holds LOCAL_POSITION_NED and
GLOBAL_POSITION_INT against the target, the global one through an independent WGS-84
conversion (``wgs84.py``) about the origin the vehicle announces (GPS_GLOBAL_ORIGIN).

The vehicle starts away from the scenario origin, so its local origin (its home) and the
autopilot's reference (the scenario origin) differ: the conversion between them is part
of what is tested.
"""

from __future__ import annotations

import math
import textwrap
import time

import pytest
from pymavlink.dialects.v20 import common as mav

import wgs84
from imflysim.mavlink import MavlinkService
from imflysim.sim.runner import SimRunner
from imflysim.sim.scenarios import parse_scenario
from mavlink_client import Client, free_offset

SCENARIO = textwrap.dedent(
    """\
    name: local-frame
    origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488}
    camps: [{name: blue}]
    groups:
      - {name: quad, model: imfly_quad, camp: blue, altitude_m: 0, positions: [{north_m: 250, east_m: -400}],
         estimator: truth}
    """
)
# the frames are checked to centimetres: the autopilot flies on truth here (the EKF's metres are
# tests/test_estimator.py's)
TARGET = (200.0, 400.0 * math.sqrt(2.0), -20.0)
"""600 m from the local origin horizontally (mostly east, where the old projections
disagreed by 0.3 %), 20 m up."""
POS_ONLY = 0b110111111000  # position used; velocity, acceleration, yaw and yaw rate ignored
OFFBOARD = 6  # PX4 custom main mode


def _send_setpoint(c: Client) -> None:
    c.send(
        mav.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, POS_ONLY, *TARGET, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )


def _dist(a, b) -> float:
    return math.dist(a, b)


@pytest.mark.slow
def test_offboard_local_target_600_m_away_is_where_local_and_global_position_say():
    runner = SimRunner(parse_scenario(SCENARIO, "local-frame"), speed=16.0)
    svc = MavlinkService.for_runner(runner, port_offset=free_offset())
    c = Client(svc.ports(0).offboard_local, target=1)
    try:
        runner.start()
        c.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        origin_msg = c.wait("GPS_GLOBAL_ORIGIN", timeout=10)
        assert origin_msg is not None, "no GPS_GLOBAL_ORIGIN"
        origin = (origin_msg.latitude * 1e-7, origin_msg.longitude * 1e-7, origin_msg.altitude * 1e-3)
        home = c.wait("HOME_POSITION", timeout=10)
        for h, o in zip(
            (home.latitude, home.longitude, home.altitude),
            (origin_msg.latitude, origin_msg.longitude, origin_msg.altitude),
        ):
            assert abs(h - o) <= 1, (home, origin_msg)  # the local origin is home (HOME_POSITION truncates)
        # setpoints are checked in simulated time: at ×16 a hiccup of the test's loop must not read as a loss
        c.send(mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 20.0, mav.MAV_PARAM_TYPE_REAL32))
        assert c.wait("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T").param_value == 20.0
        ready = c.wait(
            "SYS_STATUS", timeout=10, cond=lambda m: m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
        )
        assert ready is not None, "never ready to arm"  # (it settles on its gear first)
        ack = c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        assert ack.result == mav.MAV_RESULT_ACCEPTED, c.wait("STATUSTEXT", timeout=1).text
        ack = c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=5)
        assert ack.result == mav.MAV_RESULT_ACCEPTED, c.wait("STATUSTEXT", timeout=1).text
        assert c.wait("LOCAL_POSITION_NED", timeout=30, cond=lambda m: m.z < -1.0) is not None, "never took off"
        for _ in range(3):
            _send_setpoint(c)
        ack = c.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD)
        assert ack.result == mav.MAV_RESULT_ACCEPTED, c.wait("STATUSTEXT", timeout=1).text
        settled, last = None, None
        deadline = time.monotonic() + 150
        while settled is None and time.monotonic() < deadline:
            _send_setpoint(c)
            m = c.wait("LOCAL_POSITION_NED", timeout=0.1)
            if m is None:
                continue
            last = m
            if _dist((m.x, m.y, m.z), TARGET) < 0.2 and math.hypot(m.vx, m.vy, m.vz) < 0.1:
                settled = m
        assert settled is not None, ("never settled at the target", last, runner.simulation.time_s)
        # a local and a global position of the same instant (same time_boot_ms)
        locals_by_t: dict[int, tuple] = {}
        pair = None
        while pair is None and time.monotonic() < deadline:
            _send_setpoint(c)
            m = c.wait(("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"), timeout=0.1)
            if m is None:
                continue
            if m.get_type() == "LOCAL_POSITION_NED":
                locals_by_t[m.time_boot_ms] = (m.x, m.y, m.z)
            elif m.time_boot_ms in locals_by_t:
                pair = (locals_by_t[m.time_boot_ms], m)
        assert pair is not None, "no LOCAL_POSITION_NED and GLOBAL_POSITION_INT of the same instant"
        local, glob = pair
        global_ned = wgs84.geodetic_to_ned(glob.lat * 1e-7, glob.lon * 1e-7, glob.alt * 1e-3, origin)
        assert _dist(local, TARGET) <= 0.5, local
        assert _dist(global_ned, TARGET) <= 0.5, (global_ned, glob)
        assert _dist(local, global_ned) <= 0.05, (local, global_ned)  # one frame: E7 degrees, mm
        assert svc.handler_errors == 0
    finally:
        c.close()
        svc.close()
        runner.close()
