"""What a MAVProxy or QGroundControl user gets back from a real simulated node, compared with PX4.

Found with MAVProxy against PX4 SITL and this simulator: a mode PX4 cannot fly is
refused (not silently replaced), a downloaded mission marks the active item current,
a mission PX4's feasibility checker rejects is stored but not flown, with PX4's
messages, ``takeoff`` with an altitude below home climbs to PX4's minimum instead of
failing, and one refusal is one STATUSTEXT. The node is a real quadrotor (JSBSim, the
autopilot) stepped by the test; everything goes over real UDP with pymavlink.
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mav

from autopilot_helpers import ORIGIN, fly, node, one, wp
from imflysim.autopilot.interface import FlightMode
from imflysim.mavlink import MavlinkService, px4
from imflysim.sim.runner import SimRunner
from mavlink_client import Client, free_offset

ENABLED = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


@pytest.fixture
def quad():
    """A quadrotor on the ground at ORIGIN (home 25 m AMSL) and a ground station on its GCS link."""
    runner = SimRunner(one("imfly_quad").scenario)  # not started: the test steps it (run_until); its thread answers
    svc = MavlinkService.for_runner(runner, port_offset=free_offset())
    c = Client(svc.ports(0).gcs_local)
    try:
        yield runner, node(runner, 0), c
    finally:
        c.close()
        svc.close()
        runner.close()


def statustexts_until(c: Client, last: str, timeout: float = 5.0) -> list[str]:
    """Every STATUSTEXT (in arrival order, from what the client has not read yet) up to and including
    the first that starts with ``last``."""
    texts: list[str] = []
    while not (texts and texts[-1].startswith(last)):
        m = c.wait("STATUSTEXT", timeout)  # the oldest unread one; what came before it is dropped
        assert m is not None, texts
        texts.append(m.text)
    return texts


def upload(c: Client, items: list) -> object:
    c.send(mav.MAVLink_mission_count_message(1, 1, len(items), 0))
    while True:
        m = c.wait(("MISSION_REQUEST_INT", "MISSION_ACK"))
        assert m is not None
        if m.get_type() == "MISSION_ACK":
            return m
        c.send(items[m.seq])


def item_int(
    seq: int,
    lat: float,
    lon: float,
    alt: float,
    frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    command=mav.MAV_CMD_NAV_WAYPOINT,
    current: int = 0,
):
    return mav.MAVLink_mission_item_int_message(
        1,
        1,
        seq,
        frame,
        command,
        current,
        1,
        0,
        0,
        0,
        float("nan"),
        int(round(lat * 1e7)),
        int(round(lon * 1e7)),
        alt,
        0,
    )


def waypoints(n: int) -> list:
    return [
        item_int(k, it.lat_deg, it.lon_deg, 10.0, current=int(k == 0))
        for k, it in enumerate(wp(k, 10 * (k + 1), 0, 10.0) for k in range(n))
    ]


def test_do_set_mode_posctl_is_refused_as_px4_refuses_a_mode_it_cannot_fly(quad):
    sim, h, c = quad
    ack = c.command(mav.MAV_CMD_DO_SET_MODE, ENABLED, px4.MAIN_POSCTL, 0)
    assert ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED  # PX4: a mode whose requirements fail
    assert c.wait("STATUSTEXT").text.startswith("Switching to Position is currently not possible")
    assert h.mode is FlightMode.HOLD
    hb = c.wait("HEARTBEAT", cond=lambda m: True)
    assert px4.mode_from_custom(hb.custom_mode) is FlightMode.HOLD  # nothing entered
    c.send(mav.MAVLink_set_mode_message(1, ENABLED, px4.custom_mode(FlightMode.POSCTL)))  # MAVProxy's "mode POSCTL"
    ack = c.wait("COMMAND_ACK", cond=lambda m: m.command == mav.MAV_CMD_DO_SET_MODE)
    assert ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED and h.mode is FlightMode.HOLD


def test_a_downloaded_mission_marks_the_active_item_current(quad):
    sim, h, c = quad
    assert upload(c, waypoints(4)).type == mav.MAV_MISSION_ACCEPTED  # item 0 uploaded as current
    c.send(mav.MAVLink_mission_set_current_message(1, 1, 2))
    assert c.wait("MISSION_CURRENT", cond=lambda m: m.seq == 2) is not None
    c.send(mav.MAVLink_mission_request_list_message(1, 1, 0))
    assert c.wait("MISSION_COUNT").count == 4
    flags = []
    for k in range(4):
        c.send(mav.MAVLink_mission_request_int_message(1, 1, k, 0))
        flags.append(c.wait("MISSION_ITEM_INT", cond=lambda m, k=k: m.seq == k).current)
    c.send(mav.MAVLink_mission_ack_message(1, 1, mav.MAV_MISSION_ACCEPTED, 0))
    assert flags == [0, 0, 1, 0]


def test_a_mission_px4_would_not_fly_is_stored_but_refused_to_fly_with_px4s_messages(quad):
    sim, h, c = quad
    # 11,000 km away and 50 m below home: PX4 accepts the upload, rejects the mission (MIS_DIST_1WP) and says so
    far = [item_int(0, -40.0, 40.0, -50.0, current=1), item_int(1, -40.001, 40.0, -50.0)]
    assert upload(c, far).type == mav.MAV_MISSION_ACCEPTED
    st = c.wait("STATUSTEXT")
    assert st.severity == mav.MAV_SEVERITY_CRITICAL
    assert st.text.startswith("Mission rejected: First waypoint too far away: 11")
    assert len(h.mission_items()) == 2  # stored, as PX4 stores it (a GCS can read it back and fix it)
    ack = c.command(mav.MAV_CMD_MISSION_START, 0, 0)
    assert ack.result == mav.MAV_RESULT_DENIED
    assert c.wait("STATUSTEXT").text.startswith("No valid mission available: First waypoint too")
    assert (
        c.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4).result == mav.MAV_RESULT_DENIED
    )  # AUTO.MISSION
    assert h.mode is FlightMode.HOLD
    assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED
    f = fly(sim, 10.0)
    assert h.mode is FlightMode.HOLD and max(p[2] for p in f.pos) < 0.5  # nothing flown
    # next to home but under the ground (AMSL below the field): the same
    near_but_underground = waypoints(1) + [
        item_int(1, wp(1, 30, 0, 0).lat_deg, wp(1, 30, 0, 0).lon_deg, ORIGIN[2] - 10.0, frame=mav.MAV_FRAME_GLOBAL_INT)
    ]
    assert upload(c, near_but_underground).type == mav.MAV_MISSION_ACCEPTED
    assert c.wait("STATUSTEXT").text.startswith("Mission rejected: item 1 (NAV_WAYPOINT) is below")
    assert not h.mission_start().ok
    assert upload(c, waypoints(2)).type == mav.MAV_MISSION_ACCEPTED
    assert h.mission_start().ok and h.mode is FlightMode.MISSION  # a feasible mission flies


def test_takeoff_to_an_altitude_below_home_climbs_to_the_minimum_as_px4_does(quad):
    """MAVProxy's ``takeoff 20`` sends 20 in param7, which PX4 reads as AMSL: here home is 25 m AMSL."""
    sim, h, c = quad
    assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED
    ack = c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"), 20.0)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    texts = statustexts_until(c, "Using minimum takeoff altitude")
    assert texts[-1] == "Using minimum takeoff altitude: 2.50 m"
    assert h.mode is FlightMode.TAKEOFF
    f = fly(sim, 20.0)
    assert max(p[2] for p in f.pos) == pytest.approx(2.5, abs=0.8)  # MIS_TAKEOFF_ALT, within NAV_MC_ALT_RAD
    assert h.mode is FlightMode.HOLD and h.status().landed.value == "in_air"


def test_one_refusal_is_one_statustext(quad):
    sim, h, c = quad
    h.set_battery(10.0)
    arm = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    force_arm = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
    c.send(arm)
    texts = statustexts_until(c, "Arming denied")
    # what the autopilot says next ("armed (forced)") comes after anything it said about the refusal
    c.send(force_arm)
    texts += statustexts_until(c, "armed (forced)")
    assert texts[0].startswith("Arming denied: battery low") and texts[1:] == ["armed (forced)"], texts
    assert h.armed
