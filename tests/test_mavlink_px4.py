"""PX4 dialect quirks (mavlink/px4.py): modes, base_mode, bytewise params, capabilities, rates."""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.interface import FlightMode
from imflysim.mavlink import px4, telemetry


@pytest.mark.parametrize(
    "mode, main, sub",
    [
        (FlightMode.MANUAL, 1, 0),
        (FlightMode.ALTCTL, 2, 0),
        (FlightMode.POSCTL, 3, 0),
        (FlightMode.HOLD, 4, 3),
        (FlightMode.TAKEOFF, 4, 2),
        (FlightMode.MISSION, 4, 4),
        (FlightMode.RTL, 4, 5),
        (FlightMode.LAND, 4, 6),
        (FlightMode.OFFBOARD, 6, 0),
        (FlightMode.STABILIZED, 7, 0),
    ],
)
def test_px4_custom_modes_round_trip(mode, main, sub):
    cm = px4.custom_mode(mode)
    assert cm == (main << 16) | (sub << 24)
    assert px4.split_custom_mode(cm) == (main, sub)
    assert px4.mode_from_custom(cm) is mode


def test_modes_we_do_not_fly_and_auto_ready():
    assert px4.mode_from_px4(px4.MAIN_ACRO) is None
    assert px4.mode_from_px4(42) is None
    assert px4.mode_from_px4(4, 1) is FlightMode.HOLD  # AUTO.READY
    assert px4.mode_from_px4(4, 0) is FlightMode.HOLD
    assert px4.mode_from_px4(4, 9) is None
    assert px4.mode_from_px4(3, 5) is FlightMode.POSCTL  # sub ignored outside AUTO


def test_base_mode_flags():
    bm = px4.base_mode(FlightMode.MISSION, armed=True)
    assert bm & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and bm & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert bm & mav.MAV_MODE_FLAG_AUTO_ENABLED and bm & mav.MAV_MODE_FLAG_GUIDED_ENABLED
    bm = px4.base_mode(FlightMode.POSCTL, armed=False)
    assert not bm & mav.MAV_MODE_FLAG_SAFETY_ARMED and bm & mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    assert not bm & mav.MAV_MODE_FLAG_AUTO_ENABLED
    assert px4.base_mode(FlightMode.MANUAL, False, multicopter=False) & mav.MAV_MODE_FLAG_STABILIZE_ENABLED == 0


@pytest.mark.parametrize("value", [0, 1, -1, 7, 21196, 2**31 - 1, -(2**31)])
def test_int_params_are_encoded_bytewise(value):
    wire = px4.encode_param(value, "int32")
    assert struct.pack("<f", wire) == struct.pack("<i", value)
    assert px4.decode_param(wire, mav.MAV_PARAM_TYPE_INT32) == value


def test_float_params_are_plain():
    assert px4.encode_param(5.5, "float") == 5.5
    assert px4.decode_param(5.5, mav.MAV_PARAM_TYPE_REAL32) == 5.5
    assert px4.param_type("int32") == mav.MAV_PARAM_TYPE_INT32 and px4.param_type("float") == mav.MAV_PARAM_TYPE_REAL32
    assert px4.param_name(b"MPC_XY_CRUISE\x00\x00\x00") == "MPC_XY_CRUISE"
    assert px4.param_id("A" * 20) == b"A" * 16


def test_identity_and_capabilities():
    assert px4.AUTOPILOT == mav.MAV_AUTOPILOT_PX4 and px4.COMPONENT_ID == 1
    assert px4.mav_type("multicopter") == mav.MAV_TYPE_QUADROTOR
    assert px4.mav_type("fixed_wing") == mav.MAV_TYPE_FIXED_WING
    for cap in (
        "MISSION_INT",
        "COMMAND_INT",
        "PARAM_ENCODE_BYTEWISE",
        "SET_POSITION_TARGET_LOCAL_NED",
        "SET_POSITION_TARGET_GLOBAL_INT",
        "SET_ATTITUDE_TARGET",
        "MAVLINK2",
    ):
        assert px4.CAPABILITIES & getattr(mav, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    assert not px4.CAPABILITIES & mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    assert not px4.CAPABILITIES & mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    assert not px4.CAPABILITIES & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert px4.flight_sw_version((1, 15, 0)) == 0x010F00FF


def test_default_rates_are_px4s_and_streamable():
    assert px4.NORMAL_RATES_HZ["HEARTBEAT"] == 1.0 and px4.NORMAL_RATES_HZ["ATTITUDE"] == 15.0
    assert px4.NORMAL_RATES_HZ["GLOBAL_POSITION_INT"] == 5.0 and px4.NORMAL_RATES_HZ["VFR_HUD"] == 4.0
    assert px4.ONBOARD_RATES_HZ["ATTITUDE"] == 100.0 and px4.ONBOARD_RATES_HZ["LOCAL_POSITION_NED"] == 30.0
    assert set(px4.NORMAL_RATES_HZ) <= set(telemetry.BUILDERS) and set(px4.ONBOARD_RATES_HZ) <= set(telemetry.BUILDERS)
