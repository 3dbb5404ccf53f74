"""Full autopilot flights on real JSBSim physics: takeoff, a 4-waypoint mission, return, land, disarm."""

import math

import numpy as np
import pytest

from autopilot_helpers import fly, node, one, start_mission, wp
from imflysim.autopilot.interface import FlightMode, LandedState, MissionItem, Result
from imflysim.sim.simulation import Simulation

RTL = 20


def _check_full_flight(f, items, alt, acc, landed_xy_tol):
    # every waypoint reached, within its acceptance radius, in order
    nav = [it for it in items if it.command == 16]
    for it in nav:
        assert it.seq in f.reached_at, f"waypoint {it.seq} never reached"
        target = np.array(local_target(it))
        d = f.reached_at[it.seq][:2] - target[:2]
        assert math.hypot(*d) <= acc + 0.5, (it.seq, d)
    seqs = [e.seq for e in f.events if e.kind == "mission_item_reached"]
    assert seqs == sorted(seqs)
    # altitude floor: from the takeoff item's completion until the return starts
    t_up = next(e.time_s for e in f.events if e.kind == "mission_item_reached" and e.seq == 0)
    t_rtl = next(t for t, m in zip(f.times, f.modes) if m is FlightMode.RTL)
    for t, p in zip(f.times, f.pos):
        if t_up <= t < t_rtl:
            assert p[2] >= 0.8 * alt, (t, p)
    assert min(f.agl) > -0.3  # never below the terrain
    assert any(e.kind == "statustext" and "auto-disarm" in e.text for e in f.events)
    end = f.pos[-1]
    assert math.hypot(end[0], end[1]) < landed_xy_tol and abs(end[2]) < 1.0


def local_target(it: MissionItem):
    from autopilot_helpers import FRAME

    n, e, _ = FRAME.ned(it.lat_deg, it.lon_deg, FRAME.alt_m)
    return float(n), float(e), it.alt_m


@pytest.mark.slow
def test_quadrotor_full_flight_takeoff_mission_return_land_disarm():
    sim = one("imfly_quad")
    alt = 20.0
    items = (
        [MissionItem(0, 22, alt_m=alt)]
        + [wp(k + 1, n, e, alt) for k, (n, e) in enumerate([(60, 0), (60, 60), (0, 60), (-30, 20)])]
        + [MissionItem(5, RTL)]
    )
    h = start_mission(sim, items, RTL_RETURN_ALT=30.0)
    assert h.status().armed
    f = fly(sim, 160.0, stop=lambda h: not h.armed)
    assert not h.armed and h.status().landed is LandedState.ON_GROUND
    _check_full_flight(f, items, alt, acc=10.0, landed_xy_tol=2.0)
    assert max(p[2] for p in f.pos) == pytest.approx(30.0, abs=2.0)  # RTL climbed to RTL_RETURN_ALT


@pytest.mark.slow
def test_fixed_wing_full_flight_runway_takeoff_mission_return_land_disarm():
    sim = one("imfly_fw")
    alt = 60.0
    pts = [(500, 0), (500, 450), (0, 450), (-250, 250)]
    items = (
        [MissionItem(0, 22, alt_m=alt)] + [wp(k + 1, n, e, alt) for k, (n, e) in enumerate(pts)] + [MissionItem(5, RTL)]
    )
    h = start_mission(sim, items)
    f = fly(sim, 330.0, stop=lambda h: not h.armed)
    assert not h.armed and h.status().landed is LandedState.ON_GROUND
    _check_full_flight(f, items, alt, acc=h.param_get("NAV_ACC_RAD").value, landed_xy_tol=150.0)
    cruise = [a for t, a, m in zip(f.times, f.airspeed, f.modes) if m is FlightMode.MISSION and t > 40]
    assert np.median(cruise) == pytest.approx(17.0, abs=1.0)  # FW_AIRSPD_TRIM of the airframe


def _mission_time(cruise: float) -> float:
    sim = one("imfly_quad", altitude_m=20)
    items = [wp(k, n, e, 20.0) for k, (n, e) in enumerate([(80, 0), (80, 80), (0, 80), (0, 0)])]
    h = start_mission(sim, items, MPC_XY_CRUISE=cruise)
    f = fly(sim, 200.0, stop=lambda h: h.mission_done)
    assert h.mission_done
    return f.times[-1]


@pytest.mark.slow
def test_raising_mpc_xy_cruise_flies_the_mission_faster():
    slow, fast = _mission_time(4.0), _mission_time(10.0)
    assert fast < 0.7 * slow, (slow, fast)


def _cruise_airspeed(trim: float) -> float:
    sim = one("imfly_fw", altitude_m=80)
    items = [wp(0, 3000, 0, 80.0)]  # far out (past PX4's default MIS_DIST_1WP, 900 m): the check is off
    start_mission(sim, items, FW_AIRSPD_TRIM=trim, MIS_DIST_1WP=0)
    f = fly(sim, 45.0)
    return float(np.mean(f.airspeed[-150:]))


@pytest.mark.slow
def test_fw_airspd_trim_sets_the_cruise_airspeed():
    assert _cruise_airspeed(14.0) == pytest.approx(14.0, abs=0.8)
    assert _cruise_airspeed(21.0) == pytest.approx(21.0, abs=0.8)


def test_a_mission_flight_is_deterministic():
    def run():
        sim = one("imfly_quad")
        start_mission(sim, [MissionItem(0, 22, alt_m=10.0), wp(1, 30, 10, 10.0)])
        for _ in range(300):
            snap = sim.step()
        return snap.states.copy()

    assert np.array_equal(run(), run())


def test_airborne_start_without_mission_is_trimmed_free_flight_until_commanded():
    sim = one("imfly_quad", altitude_m=30)
    h = node(sim, 0)
    assert h.status().armed and h.mode is FlightMode.MANUAL
    assert h.set_mode(FlightMode.HOLD).ok
    f = fly(sim, 20.0)
    assert abs(f.pos[-1][2] - 30.0) < 1.0 and math.hypot(*f.pos[-1][:2]) < 1.0


def test_stock_models_have_no_autopilot():
    from scenario_factory import make_scenario

    sim = Simulation(make_scenario(groups=[{"name": "c", "model": "c172x", "camp": "red", "altitude_m": 300}]))
    assert not node(sim, 0).has_autopilot and sim.latest.autopilot_status(0) is None
    assert sim.latest.node_autopilot(0) is None
    assert node(sim, 0).arm().result is Result.UNSUPPORTED  # a command to it says so, and changes nothing
