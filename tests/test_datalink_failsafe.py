"""PX4's data-link-loss failsafe (``NAV_DLL_ACT`` after ``COM_DL_LOSS_T``), through the shard boundary.

The autopilot counts from the latest ground-station HEARTBEAT its MAVLink endpoint hands it
(``GcsHeartbeat``); PX4's defaults (``commander_params.yaml``): COM_DL_LOSS_T 10 s, NAV_DLL_ACT 0
(disabled), COM_FAIL_ACT_T 5 s (Hold before the action), COM_DLL_EXCEPT 0 (no mode excepted). A
vehicle that never heard a ground station takes no action (PX4 reports a loss only after a first
heartbeat). The end-to-end cases (a node flown out of ground range) are
tests/test_ground_link_mavlink.py's.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot_helpers import fly, local, node, one, wp
from imflysim.autopilot.commands import GcsHeartbeat
from imflysim.autopilot.failsafe import DatalinkFailsafe, DatalinkPhase, DllAction, DllException, dll_ignored
from imflysim.autopilot.interface import FlightMode


def _texts(flight) -> list[str]:
    return [e.text for e in flight.events if e.kind == "statustext"]


def _hovering():
    sim = one("imfly_quad", altitude_m=25)
    h = node(sim, 0)
    assert h.set_mode(FlightMode.HOLD).ok
    return sim, h


def test_px4_defaults():
    _, h = _hovering()
    assert h.param_get("COM_DL_LOSS_T").value == 10 and h.param_get("NAV_DLL_ACT").value == 0
    assert h.param_get("NAV_DLL_ACT").type == "int32"
    assert h.param_get("COM_FAIL_ACT_T").value == 5.0 and h.param_get("COM_FAIL_ACT_T").type == "float"
    assert h.param_get("COM_DLL_EXCEPT").value == 0 and h.param_get("COM_DLL_EXCEPT").type == "int32"
    ok, _, why = h.param_set("COM_DLL_EXCEPT", 32)
    assert not ok and "COM_DLL_EXCEPT" in why and h.param_get("COM_DLL_EXCEPT").value == 0


def test_no_heartbeat_for_com_dl_loss_t_takes_nav_dll_act_and_a_heartbeat_regains_it():
    sim, h = _hovering()
    assert h.param_set("NAV_DLL_ACT", 2)[0] and h.param_set("COM_DL_LOSS_T", 5)[0]
    sim.command(0, GcsHeartbeat())
    heard_at = sim.time_s
    f = fly(sim, heard_at + 4.5)
    assert h.mode is FlightMode.HOLD and "Connection to ground station lost" not in _texts(f)
    f = fly(sim, heard_at + 6.0)
    assert "Connection to ground station lost" in _texts(f)
    assert "Failsafe activated: entering Hold for 5 seconds" in _texts(f)
    assert h.mode is FlightMode.HOLD  # COM_FAIL_ACT_T (5 s): Hold first
    fly(sim, heard_at + 9.8)
    assert h.mode is FlightMode.HOLD
    fly(sim, heard_at + 10.3)
    assert h.mode is FlightMode.RTL
    sim.command(0, GcsHeartbeat())  # applied at once: its events are in that boundary's snapshot
    assert "Data link regained" in [e.event.text for e in sim.latest.events]
    assert h.mode is FlightMode.RTL  # PX4 does not go back by itself: the operator takes over


def test_heartbeats_keep_the_link_and_nothing_happens_before_the_first():
    sim, h = _hovering()
    assert h.param_set("NAV_DLL_ACT", 3)[0] and h.param_set("COM_DL_LOSS_T", 5)[0]
    f = fly(sim, 12.0)  # never heard a ground station: no loss
    assert h.mode is FlightMode.HOLD and not any("ground station" in t for t in _texts(f))
    texts = []
    for _ in range(12):
        sim.command(0, GcsHeartbeat())
        texts += _texts(fly(sim, sim.time_s + 1.0))
    assert h.mode is FlightMode.HOLD and not any("ground station" in t for t in texts)
    assert h.param_set("COM_FAIL_ACT_T", 0)[0]  # no delay: the action at once
    f = fly(sim, sim.time_s + 5.5)
    assert h.mode is FlightMode.LAND and "Connection to ground station lost" in _texts(f)
    assert not any(t.startswith("Failsafe activated") for t in _texts(f))


def test_disabled_by_default_it_only_warns():
    sim, h = _hovering()
    assert h.param_set("COM_DL_LOSS_T", 5)[0]
    sim.command(0, GcsHeartbeat())
    f = fly(sim, sim.time_s + 6.0)
    assert "Connection to ground station lost" in _texts(f) and h.mode is FlightMode.HOLD


def _in_mission(**params):
    """A multicopter hovering at 25 m, flying a mission north, its link to a ground station just heard."""
    sim, h = _hovering()
    for name, value in {"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 5, **params}.items():
        ok, _, why = h.param_set(name, value)
        assert ok, why
    assert h.mission_upload([wp(0, 80, 0, 25), wp(1, 600, 0, 25)]).ok
    assert h.set_mode(FlightMode.MISSION).ok
    sim.command(0, GcsHeartbeat())
    return sim, h, sim.time_s


def test_in_a_mission_the_loss_holds_for_com_fail_act_t_then_returns():
    sim, h, heard_at = _in_mission()
    fly(sim, heard_at + 4.8)
    assert h.mode is FlightMode.MISSION  # COM_DL_LOSS_T not over yet
    f = fly(sim, heard_at + 9.8)
    assert "Failsafe activated: entering Hold for 5 seconds" in _texts(f)
    assert h.mode is FlightMode.HOLD
    held_at = local(sim)
    fly(sim, heard_at + 10.3)
    assert h.mode is FlightMode.RTL
    assert np.hypot(*(local(sim) - held_at)[:2]) < 10.0  # it held where it was, short of the mission's end


def test_with_the_mission_exception_bit_the_mission_goes_on_out_of_contact():
    sim, h, heard_at = _in_mission(COM_DLL_EXCEPT=int(DllException.MISSION))
    f = fly(sim, heard_at + 30.0, stop=lambda n: n.mode is not FlightMode.MISSION)
    texts = _texts(f)
    assert "Connection to ground station lost" in texts
    assert not any(t.startswith("Failsafe activated") for t in texts)
    assert h.mode is FlightMode.MISSION and 0 in f.reached_at  # flying its mission, past its first waypoint
    # leaving the excepted mode with the link still lost: the failsafe acts then (Hold is not excepted)
    assert h.set_mode(FlightMode.HOLD).ok
    f = fly(sim, sim.time_s + 0.5)
    assert "Failsafe activated: entering Hold for 5 seconds" in _texts(f)
    fly(sim, sim.time_s + 5.0)
    assert h.mode is FlightMode.RTL


def test_the_auto_modes_bit_does_not_except_a_mission():
    sim, h, heard_at = _in_mission(COM_DLL_EXCEPT=int(DllException.AUTO_MODES | DllException.OFFBOARD))
    fly(sim, heard_at + 10.3)
    assert h.mode is FlightMode.RTL


def test_a_mode_switch_during_the_hold_takes_over_and_no_action_follows():
    sim, h, heard_at = _in_mission()
    fly(sim, heard_at + 6.0)
    assert h.mode is FlightMode.HOLD
    assert h.set_mode(FlightMode.MISSION).ok  # the user takes over (PX4: a mode switch during the delay)
    f = fly(sim, heard_at + 14.0)
    assert h.mode is FlightMode.MISSION and not any(t.startswith("Failsafe") for t in _texts(f))


def test_terminate_and_disarm_do_not_wait():
    sim, h = _hovering()
    assert h.param_set("NAV_DLL_ACT", 6)[0] and h.param_set("COM_DL_LOSS_T", 5)[0]
    sim.command(0, GcsHeartbeat())
    heard_at = sim.time_s
    fly(sim, heard_at + 5.3)
    assert not h.armed


def test_the_delay_pot_refills_at_a_quarter_of_the_time_since():
    """PX4's ``updateStartDelay``: the delay drains while it runs and refills at dt/4, up to COM_FAIL_ACT_T."""
    dll = DatalinkFailsafe(5.0)
    assert dll.start(100.0, DllAction.RETURN, 5.0) == 5.0 and dll.phase is DatalinkPhase.DELAY
    assert dll.action_at_s == 105.0
    dll.end_delay(103.0)  # taken over after 3 s of the 5: 2 s left in the pot
    dll.reset(103.0)
    assert dll.phase is DatalinkPhase.IDLE and math.isclose(dll.delay_for(103.0, 5.0), 2.0)
    assert math.isclose(dll.delay_for(107.0, 5.0), 3.0)  # + 4 s / 4
    assert dll.delay_for(200.0, 5.0) == 5.0  # full again, never past COM_FAIL_ACT_T
    assert dll.delay_for(200.0, 0.1) == 0.0  # 0.1 s and less: no delay
    assert dll.start(110.0, DllAction.DISARM, 5.0) == 0.0 and dll.phase is DatalinkPhase.DONE


def test_the_exception_bits_cover_px4s_modes():
    assert dll_ignored(FlightMode.MISSION, DllException.MISSION)
    assert not dll_ignored(FlightMode.MISSION, DllException.AUTO_MODES | DllException.OFFBOARD)
    for mode in (FlightMode.HOLD, FlightMode.RTL, FlightMode.TAKEOFF, FlightMode.DESCEND):
        assert dll_ignored(mode, DllException.AUTO_MODES) and not dll_ignored(mode, DllException.MISSION)
    assert dll_ignored(FlightMode.OFFBOARD, DllException.OFFBOARD)
    assert not dll_ignored(FlightMode.OFFBOARD, 0)
    assert dll_ignored(FlightMode.LAND, 0)  # PX4 ignores a loss while landing
