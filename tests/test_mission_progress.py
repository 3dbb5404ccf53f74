"""The mission state machine, as PX4 reports it in MISSION_CURRENT, on a real simulated quadrotor.

The node flies JSBSim physics, stepped by the test; its MAVLink endpoint answers over
real UDP. What MAVSDK needs (``is_mission_finished``, progress ``total/total``) is
``mission_state`` COMPLETE once the last item is done, while still in mission mode;
the MAVSDK flights themselves are in test_mavsdk_mission.py. (With an endpoint
running, the endpoint drains the autopilot's events, so those tests read MAVLink.)
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mav

from autopilot_helpers import fly, node, one, wp
from imflysim.autopilot.interface import FlightMode, MissionItem, MissionState
from imflysim.autopilot.mission_state import TRANSITIONS, MissionEvent, MissionProgress
from imflysim.mavlink import MavlinkService
from imflysim.sim.runner import SimRunner
from mavlink_client import Client, free_offset

S, E = MissionState, MissionEvent
BOX = [(20, 0), (20, 20), (0, 20), (0, 0)]


@pytest.fixture
def quad():
    """A quadrotor on the ground, its endpoint, and a client on its offboard link."""
    runner = SimRunner(one("imfly_quad").scenario)  # not started: the test steps it (run_until); its thread answers
    svc = MavlinkService.for_runner(runner, port_offset=free_offset())
    c = Client(svc.ports(0).offboard_local)
    try:
        yield runner, node(runner, 0), c
    finally:
        c.close()
        svc.close()
        runner.close()


def reported(c: Client, **fields):
    """The MISSION_CURRENT the node sends (asked for with REQUEST_MESSAGE) once it reads ``fields``; None if not."""
    c.drain()  # the streams of the flight just flown, unread
    ack = c.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_MISSION_CURRENT)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    return c.wait("MISSION_CURRENT", 3.0, lambda m: all(getattr(m, k) == v for k, v in fields.items()))


def box(alt: float = 10.0) -> list[MissionItem]:
    return [wp(k, n, e, alt) for k, (n, e) in enumerate(BOX)]


def test_mission_current_follows_px4_through_a_flight(quad):
    sim, h, c = quad
    assert h.status().mission_state is S.NO_MISSION
    assert reported(c, total=65535, mission_state=mav.MISSION_STATE_NO_MISSION)  # UINT16_MAX: no mission (PX4)
    assert h.mission_upload(box()).ok
    assert reported(c, seq=0, total=4, mission_state=mav.MISSION_STATE_NOT_STARTED, mission_mode=2)
    assert h.set_mode(FlightMode.MISSION).ok and h.arm().ok
    fly(sim, sim.simulation.time_s + 3.0)
    assert h.status().mission_state is S.NOT_STARTED  # PX4: not started until an item is reached (climbing now)
    fly(sim, sim.simulation.time_s + 60.0, stop=lambda h: h.status().mission_state is S.ACTIVE)
    assert reported(c, seq=1, mission_state=mav.MISSION_STATE_ACTIVE, mission_mode=1)
    assert h.hold().ok
    assert reported(c, seq=1, mission_state=mav.MISSION_STATE_PAUSED, mission_mode=2)
    fly(sim, sim.simulation.time_s + 2.0)
    assert h.set_mode(FlightMode.MISSION).ok  # resume
    assert h.status().mission_state is S.ACTIVE and h.status().mission_current == 1
    fly(
        sim, sim.simulation.time_s + 90.0, stop=lambda h: h.mission_done
    )  # (the endpoint drains the events: not read here)
    st = h.status()
    assert st.mission_state is S.COMPLETE and st.mode is FlightMode.MISSION and st.mission_current == 3
    # PX4 after the last item: still in mission mode, the last item current, the mission COMPLETE
    assert reported(c, seq=3, total=4, mission_state=mav.MISSION_STATE_COMPLETE, mission_mode=1)
    assert h.return_to_launch().ok
    assert reported(c, seq=3, mission_state=mav.MISSION_STATE_COMPLETE, mission_mode=2)  # complete in any mode
    assert h.mission_upload(box(12.0)).ok
    assert reported(c, seq=0, total=4, mission_state=mav.MISSION_STATE_NOT_STARTED)
    c.send(mav.MAVLink_mission_clear_all_message(1, 1, mav.MAV_MISSION_TYPE_MISSION))
    assert c.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    assert reported(c, seq=0, total=65535, mission_state=mav.MISSION_STATE_NO_MISSION)


def test_set_current_after_completion_flies_on_and_reset_reopens_the_mission(quad):
    sim, h, c = quad
    assert h.mission_upload(box()).ok and h.set_mode(FlightMode.MISSION).ok and h.arm().ok
    fly(sim, sim.simulation.time_s + 120.0, stop=lambda h: h.mission_done)
    assert h.status().mission_state is S.COMPLETE
    # in mission mode, a new current item is flown (PX4): the mission runs again from there
    ack = c.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 1, 0)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert reported(c, seq=1, mission_state=mav.MISSION_STATE_NOT_STARTED)
    fly(sim, sim.simulation.time_s + 90.0, stop=lambda h: h.mission_done)
    assert h.mission_done  # flown to the end again
    assert h.hold().ok
    # out of mission mode, setting the current item leaves a complete mission complete; reset reopens it (MAVLink)
    assert c.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 2, 0).result == mav.MAV_RESULT_ACCEPTED
    assert reported(c, seq=2, mission_state=mav.MISSION_STATE_COMPLETE)
    assert c.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, -1, 1).result == mav.MAV_RESULT_ACCEPTED
    assert reported(c, seq=2, mission_state=mav.MISSION_STATE_PAUSED)
    assert c.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 7, 0).result == mav.MAV_RESULT_FAILED  # out of range
    assert c.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 1, 0.5).result == mav.MAV_RESULT_DENIED  # not a MAV_BOOL
    assert h.status().mission_current == 2


def test_a_mission_ending_in_return_is_complete_when_return_takes_over():
    sim = one("imfly_quad")
    h = node(sim, 0)
    items = box() + [MissionItem(4, 20, frame=2)]
    assert h.mission_upload(items).ok and h.set_mode(FlightMode.MISSION).ok and h.arm().ok
    f = fly(sim, 120.0, stop=lambda h: h.mode is FlightMode.RTL)
    assert [e.seq for e in f.events if e.kind == "mission_item_reached"] == [0, 1, 2, 3, 4]
    assert h.status().mission_state is S.COMPLETE


def test_a_finished_mission_restarts_from_the_first_item_after_landing():
    sim = one("imfly_quad")
    h = node(sim, 0)
    assert h.mission_upload(box()).ok and h.set_mode(FlightMode.MISSION).ok and h.arm().ok
    fly(sim, 120.0, stop=lambda h: h.mission_done)
    assert h.land().ok
    fly(sim, sim.time_s + 60.0, stop=lambda h: not h.armed)
    assert not h.armed and h.status().mission_state is S.COMPLETE
    assert h.set_mode(FlightMode.MISSION).ok and h.arm().ok  # PX4 checkMissionRestart: from item 0 again
    st = h.status()
    assert st.mission_state is S.NOT_STARTED and st.mission_current == 0


def test_the_transition_table():
    p = MissionProgress()
    assert p.state is S.NO_MISSION and not p.on(E.STARTED) and not p.on(E.ITEM_REACHED)
    steps = [
        (E.UPLOADED, S.NOT_STARTED),
        (E.STARTED, S.NOT_STARTED),
        (E.ITEM_REACHED, S.ACTIVE),
        (E.SUSPENDED, S.PAUSED),
        (E.STARTED, S.ACTIVE),
        (E.FINISHED, S.COMPLETE),
        (E.SUSPENDED, S.COMPLETE),
        (E.ITEM_REACHED, S.COMPLETE),
        (E.RESET, S.PAUSED),
        (E.STARTED, S.ACTIVE),
        (E.FINISHED, S.COMPLETE),
        (E.STARTED, S.NOT_STARTED),
        (E.CLEARED, S.NO_MISSION),
    ]
    for event, state in steps:
        p.on(event)
        assert p.state is state, (event, state)
    assert all(TRANSITIONS[(s, E.UPLOADED)] is S.NOT_STARTED and TRANSITIONS[(s, E.CLEARED)] is S.NO_MISSION for s in S)
