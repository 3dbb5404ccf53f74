"""The autopilot's parts: the mode machine's phases, the arming checks, the failsafes, declared state.

The mode machine names where it stands with enums (``phases.py``), the arming checks and the
landed state are computed for every vehicle at once from arrays (the same code answers an ARM
command and fills the snapshot's status table), and a vehicle declares all of its state when it
is made (no attribute appears later).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from autopilot_helpers import fly, node, one, vehicle, wp
from imflysim.autopilot import arming
from imflysim.autopilot.failsafe import BatteryFailsafe, BatteryLevel, battery_action, battery_level
from imflysim.autopilot.interface import FLIGHT_MODES, MODE_CODES, FlightMode, LandedState, MissionItem
from imflysim.autopilot.phases import ITEM_PHASE_CODES, LANDED_STATES, PHASE_CODES, ItemPhase, Phase, landed_states


def _landed_state_one(mode: FlightMode, phase: Phase, item_phase: ItemPhase, landed: bool, armed: bool) -> LandedState:
    """MAV_LANDED_STATE of one vehicle, as the autopilot said it before the split (the reference)."""
    if landed:
        return LandedState.TAKEOFF if armed and mode is FlightMode.TAKEOFF else LandedState.ON_GROUND
    if mode is FlightMode.LAND or phase is Phase.LAND or item_phase is ItemPhase.LAND:
        return LandedState.LANDING
    if mode is FlightMode.TAKEOFF and phase is Phase.CLIMB:
        return LandedState.TAKEOFF
    return LandedState.IN_AIR


def test_the_landed_state_of_every_vehicle_at_once_is_the_one_vehicle_rule():
    combos = list(itertools.product(FLIGHT_MODES, Phase, ItemPhase, (False, True), (False, True)))
    cols = [
        np.array(c)
        for c in zip(
            *[(MODE_CODES[m], PHASE_CODES[p], ITEM_PHASE_CODES[i], landed, armed) for m, p, i, landed, armed in combos]
        )
    ]
    got = landed_states(
        cols[0].astype(np.int8),
        cols[1].astype(np.int8),
        cols[2].astype(np.int8),
        cols[3].astype(bool),
        cols[4].astype(bool),
    )
    assert [LANDED_STATES[c] for c in got] == [_landed_state_one(*c) for c in combos]


def test_arming_checks_run_in_order_and_the_first_failing_one_is_the_reason():
    n = 9
    ok = dict(
        mode=np.full(n, MODE_CODES[FlightMode.HOLD], np.int8),
        alive=np.ones(n, bool),
        direct=np.zeros(n, bool),
        home_set=np.ones(n, bool),
        estimate_valid=np.ones(n, bool),
        arm_without_gps=np.zeros(n),
        battery_remaining=np.full(n, 0.9),
        battery_low=np.full(n, 0.15),
        mission_count=np.zeros(n, np.int32),
        mission_infeasible=np.zeros(n, bool),
        landed=np.ones(n, bool),
    )
    a = {k: v.copy() for k, v in ok.items()}
    a["alive"][1] = False
    a["direct"][2] = a["direct"][1] = True
    a["home_set"][3] = False
    a["battery_remaining"][4] = a["battery_remaining"][3] = 0.1
    a["mode"][5] = MODE_CODES[FlightMode.RTL]
    a["mode"][6] = a["mode"][7] = MODE_CODES[FlightMode.MISSION]
    a["mission_count"][7] = 3
    a["mission_infeasible"][7] = True
    a["landed"][8] = a["landed"][5] = False
    got = [arming.ArmCheck(c) for c in arming.checks(**a)]
    A = arming.ArmCheck
    assert got == [
        A.READY,
        A.CRASHED,
        A.DIRECT,
        A.NO_POSITION,
        A.BATTERY_LOW,
        A.MODE,
        A.NO_MISSION,
        A.MISSION_INVALID,
        A.IN_AIR,
    ]
    a["arm_without_gps"][3] = 1.0  # COM_ARM_WO_GPS: the position check no longer holds it back
    assert arming.ArmCheck(arming.checks(**a)[3]) is A.BATTERY_LOW
    assert arming.reason(A.BATTERY_LOW, 0.1, FlightMode.HOLD) == "battery low (10 % ≤ BAT_LOW_THR)"
    assert arming.reason(A.MODE, 1.0, FlightMode.RTL) == "mode rtl is not armable"
    assert arming.reason(A.MISSION_INVALID, 1.0, FlightMode.MISSION, "too far") == "mission not valid: too far"
    b = {k: v.copy() for k, v in ok.items()}
    b["estimate_valid"][0] = False  # home set, the estimate not (yet) valid: the EKF aligning
    b["estimate_valid"][1] = b["home_set"][1] = False  # no home either: that is said first
    got = [arming.ArmCheck(c) for c in arming.checks(**b)]
    assert got[:3] == [A.NOT_CONVERGED, A.NO_POSITION, A.READY]
    assert arming.reason(A.NOT_CONVERGED, 1.0, FlightMode.HOLD).startswith("estimate not converged")


def test_the_status_table_says_what_an_arm_command_answers():
    sim = one("imfly_quad")
    h = node(sim, 0)
    table = sim.latest.autopilot
    assert table.arm_check[0] == arming.ArmCheck.READY and h.status().ready_to_arm
    assert h.set_battery(10.0).ok
    st = h.status()
    assert not st.ready_to_arm and st.not_ready_reason == "battery low (10 % ≤ BAT_LOW_THR)"
    refused = h.arm()
    assert not refused.ok and refused.reason == f"Arming denied: {st.not_ready_reason}"
    assert h.set_battery(None).ok and h.set_mode(FlightMode.RTL).result.value == "denied"  # landed: no Return
    assert h.arm().ok and h.status().armed and sim.latest.autopilot.system_status[0] == 1  # active


def test_battery_failsafe_levels_and_what_each_action_does():
    params = {"BAT_LOW_THR": 0.15, "BAT_CRIT_THR": 0.07, "BAT_EMERGEN_THR": 0.05}
    assert [battery_level(r, params) for r in (0.5, 0.15, 0.07, 0.05, 0.0)] == [
        BatteryLevel.OK,
        BatteryLevel.LOW,
        BatteryLevel.CRITICAL,
        BatteryLevel.EMERGENCY,
        BatteryLevel.EMERGENCY,
    ]
    f = BatteryFailsafe()
    assert f.next_threshold(params) == 0.15
    assert f.rise(0.5, params) is None and f.rise(0.1, params) is BatteryLevel.LOW and f.rise(0.12, params) is None
    assert f.next_threshold(params) == 0.07
    f.recharge(0.9, params)
    assert f.level is BatteryLevel.OK
    L, M = BatteryLevel, FlightMode
    assert battery_action(L.LOW, 3, M.MISSION) is None and battery_action(L.CRITICAL, 0, M.MISSION) is None
    assert battery_action(L.CRITICAL, 2, M.MISSION) is M.LAND and battery_action(L.CRITICAL, 2, M.LAND) is None
    assert battery_action(L.CRITICAL, 3, M.MISSION) is M.RTL and battery_action(L.CRITICAL, 3, M.RTL) is None
    assert battery_action(L.EMERGENCY, 3, M.RTL) is M.LAND


@pytest.mark.parametrize("model, side_m", [("imfly_quad", 60.0), ("imfly_fw", 300.0)])
def test_phases_are_enums_and_a_vehicle_declares_all_its_state_when_made(model, side_m):
    sim = one(model)
    ap = vehicle(sim, 0)
    declared = set(vars(ap))
    h = node(sim, 0)
    alt = 30.0 if model == "imfly_fw" else 10.0
    items = [
        MissionItem(0, 22, alt_m=alt),
        wp(1, side_m, 0, alt),
        wp(2, side_m, side_m, alt, command=19, param1=2.0),
        MissionItem(3, 20, frame=2),
    ]
    assert h.mission_upload(items).ok and h.set_mode(FlightMode.MISSION).ok and h.arm().ok
    phases, item_phases = set(), set()

    def watch(client):
        phases.add(ap.phase)
        item_phases.add(ap.item_phase)
        return False

    fly(sim, 150.0, stop=watch)
    assert all(isinstance(p, Phase) for p in phases) and all(isinstance(p, ItemPhase) for p in item_phases)
    assert {Phase.CLIMB, Phase.RETURN} <= phases and ItemPhase.GO in item_phases  # took off, flew items, returned
    assert set(vars(ap)) == declared
