"""Sample MAVLink messages of every shape the framing must reproduce byte for byte."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mav

MESSAGES = [
    mav.MAVLink_heartbeat_message(2, 12, 81, 0x04040000, 3, 3),
    mav.MAVLink_attitude_message(123456, 0.1, -0.2, 3.0, 0.01, 0.0, 0.0),  # trailing zeros stripped
    mav.MAVLink_global_position_int_message(1000, 325680000, 1167850000, 145000, 120000, -120, 35, 0, 27000),
    mav.MAVLink_battery_status_message(
        0, 0, 1, 32767, [16400] + [65535] * 9, 250, 1200, -1, 87, 0, 1, [0, 0, 0, 0], 0, 0
    ),  # arrays, extension fields
    mav.MAVLink_statustext_message(6, b"Takeoff detected", 0, 0),
    mav.MAVLink_mission_item_reached_message(0),  # an all-zero payload keeps one byte
    mav.MAVLink_home_position_message(325680000, 1167850000, 25000, 0.0, 0.0, 0.0, [1.0, 0, 0, 0], 0, 0, 0, 99),
    mav.MAVLink_param_value_message(b"MPC_XY_CRUISE", 5.0, mav.MAV_PARAM_TYPE_REAL32, 1000, 17),
]
