"""Commands, parameters, offboard and refusals, through the shard boundary (``NodeClient``)."""

import math

import pytest

from autopilot_helpers import fly, local, node, one, vehicle, wp
from imflysim.autopilot.interface import FlightMode, MissionItem, OffboardSetpoint, Result


def test_arming_is_refused_with_a_reason_and_force_bypasses():
    sim = one("imfly_quad")
    h = node(sim, 0)
    h.set_battery(10.0)
    r = h.arm()
    assert r.result is Result.DENIED and "battery low" in r.reason
    st = h.status()
    assert not st.armed and not st.ready_to_arm and "battery" in st.not_ready_reason
    assert h.arm(force=True).ok and h.status().armed
    assert h.disarm().ok
    h.set_battery(None)
    assert h.set_mode(FlightMode.MISSION).result is Result.DENIED  # no mission
    assert h.set_mode(FlightMode.MANUAL).result is Result.TEMPORARILY_REJECTED  # no RC (PX4: a mode it cannot fly)
    assert h.arm().ok


def test_in_air_checks_refuse_landed_only_commands():
    sim = one("imfly_quad", altitude_m=30)
    h = node(sim, 0)
    assert h.set_mode(FlightMode.HOLD).ok
    sim.step()
    assert h.takeoff(10).result is Result.DENIED
    r = h.disarm()
    assert r.result is Result.DENIED and "in the air" in r.reason
    assert h.disarm(force=True).ok


def test_parameters_have_px4_metadata_and_bad_values_are_refused():
    sim = one("imfly_quad")
    h = node(sim, 0)
    names = [p.name for p in h.param_list()]
    assert names == sorted(names) and "MPC_XY_CRUISE" in names and "FW_AIRSPD_TRIM" not in names
    info = h.param_get("MPC_XY_CRUISE")
    assert (info.type, info.default, info.min, info.max) == ("float", 5.0, 3.0, 20.0)
    assert h.param_get(info.index).name == "MPC_XY_CRUISE"
    ok, cur, why = h.param_set("MPC_XY_CRUISE", 99.0)
    assert not ok and cur.value == 5.0 and "maximum" in why
    ok, cur, why = h.param_set("NO_SUCH_PARAM", 1.0)
    assert not ok and cur is None and "unknown" in why
    ok, _, why = h.param_set("COM_LOW_BAT_ACT", 1.5)
    assert not ok and "integer" in why
    ok, cur, _ = h.param_set("MPC_XY_CRUISE", 8.0)
    assert ok and cur.value == 8.0 and h.param_get("MPC_XY_CRUISE").value == 8.0
    fw = node(one("imfly_fw"), 0)
    assert fw.param_get("FW_AIRSPD_TRIM").value == 17.0 and fw.param_get("MPC_XY_CRUISE") is None


def test_bad_missions_are_refused_and_change_nothing():
    sim = one("imfly_quad")
    h = node(sim, 0)
    good = [wp(0, 10, 0, 10.0), wp(1, 10, 10, 10.0)]
    assert h.mission_upload(good).ok
    bad_jump = good + [MissionItem(2, 177, param1=7, param2=1)]
    r = h.mission_upload(bad_jump)
    assert r.result is Result.DENIED and "jump target" in r.reason
    assert h.mission_upload([MissionItem(0, 31337)]).result is Result.DENIED
    assert h.mission_upload([wp(1, 0, 0, 10)]).result is Result.DENIED  # seq must start at 0
    assert h.mission_items() == good
    assert h.mission_set_current(5).result is Result.FAILED  # MAVLink: FAILED when out of range


def test_nan_parameters_mean_px4_defaults():
    # QGroundControl and MAVSDK send NaN yaw (param4) on every waypoint
    import dataclasses

    sim = one("imfly_quad")
    h = node(sim, 0)
    items = [dataclasses.replace(wp(k, 10 * k, 0, 10.0), param4=float("nan"), param2=float("nan")) for k in range(3)]
    assert h.mission_upload(items).ok
    flown = vehicle(sim, 0).missions.items  # what the executor flies (white box): the defaults
    assert [it.param4 for it in flown] == [0.0] * 3 and [it.param2 for it in flown] == [0.0] * 3
    stored = h.mission_items()  # what a download gives back: NaN, as uploaded (PX4 keeps it too)
    assert all(math.isnan(it.param4) and math.isnan(it.param2) for it in stored)
    assert [(it.lat_deg, it.lon_deg) for it in stored] == [(it.lat_deg, it.lon_deg) for it in items]


def test_offboard_needs_a_stream_follows_setpoints_and_falls_back_to_hold():
    sim = one("imfly_quad", altitude_m=20)
    h = node(sim, 0)
    assert h.set_mode(FlightMode.HOLD).ok
    r = h.set_mode(FlightMode.OFFBOARD)
    assert r.result is Result.DENIED and "setpoint" in r.reason
    home = local(sim)
    target = (20.0, 10.0, -25.0)  # local NED about home: 25 m above home
    for _ in range(3):
        h.offboard_setpoint(OffboardSetpoint(position_ned_m=target, yaw_rad=0.0))
        sim.step()
    assert h.set_mode(FlightMode.OFFBOARD).ok
    while sim.time_s < 25.0:
        h.offboard_setpoint(OffboardSetpoint(position_ned_m=target, yaw_rad=0.0))
        sim.step()
    p = local(sim)
    assert math.hypot(p[0] - home[0] - 20, p[1] - home[1] - 10) < 1.0 and abs(p[2] - 25.0) < 1.0
    # velocity setpoints
    t0 = sim.time_s
    while sim.time_s < t0 + 5.0:
        h.offboard_setpoint(OffboardSetpoint(velocity_ned_mps=(2.0, 0.0, 0.0)))
        sim.step()
    assert sim.latest.node_state(0)["vel_ned_mps"][0] == pytest.approx(2.0, abs=0.3)
    # the stream stops: after COM_OF_LOSS_T the vehicle holds
    f = fly(sim, sim.time_s + 3.0)
    assert h.mode is FlightMode.HOLD
    assert any("offboard" in e.text for e in f.events if e.kind == "statustext")
    assert f.speed[-1] < 0.5


def test_return_and_land_commands_and_low_battery_return():
    sim = one("imfly_quad", altitude_m=25, layout={"center": {"north_m": 40}})
    h = node(sim, 0)
    assert h.set_mode(FlightMode.HOLD).ok
    assert h.param_set("COM_LOW_BAT_ACT", 3)[0]
    h.set_battery(6.0)  # below BAT_CRIT_THR: return
    f = fly(sim, 3.0)
    assert h.mode is FlightMode.RTL
    assert any("battery critical" in e.text for e in f.events)
    assert h.land().ok and h.mode is FlightMode.LAND
    f = fly(sim, 60.0, stop=lambda h: not h.armed)
    assert not h.armed and f.pos[-1][2] < 0.5


def test_reposition_and_change_speed():
    sim = one("imfly_quad", altitude_m=20)
    h = node(sim, 0)
    from autopilot_helpers import FRAME, ORIGIN

    lat, lon, _ = FRAME.geodetic(30.0, 0.0, 0.0)
    assert h.reposition(float(lat), float(lon), ORIGIN[2] + 20.0, speed_mps=3.0).ok
    f = fly(sim, 25.0)
    assert max(f.speed) < 3.5
    assert abs(f.pos[-1][0] - 30.0) < 1.0
    assert h.change_speed(6.0).ok


@pytest.mark.slow
def test_fixed_wing_hold_orbits_at_nav_loiter_rad():
    sim = one("imfly_fw", altitude_m=100)
    h = node(sim, 0)
    assert h.param_set("NAV_LOITER_RAD", 60.0)[0]
    start = local(sim)
    assert h.set_mode(FlightMode.HOLD).ok
    f = fly(sim, 70.0)
    radii = [math.hypot(p[0] - start[0], p[1] - start[1]) for t, p in zip(f.times, f.pos) if t > 40]
    assert 50.0 < min(radii) and max(radii) < 70.0
    assert min(p[2] for p in f.pos) > 90.0


def test_a_disarmed_vehicle_is_landed_so_it_can_be_armed_while_it_settles_on_its_gear():
    from imflysim.autopilot.interface import LandedState

    for model in ("imfly_quad", "imfly_fw"):
        sim = one(model)
        h = node(sim, 0)
        for _ in range(9):  # 0.3 s: a node spawned on the ground is still settling on its gear
            sim.step()
            assert h.status().landed is LandedState.ON_GROUND and h.status().ready_to_arm, (model, sim.time_s)
        assert h.arm().ok, model
