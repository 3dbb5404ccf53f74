"""Real PX4 SITL on JSBSim physics — runs only when ``PX4_SITL_BUILD`` names a PX4 SITL build folder.

``PX4_SITL_BUILD=~/PX4-Autopilot/build/px4_sitl_default``: the runtime starts the PX4
instances itself (``px4.build_dir``). Two quadrotors (airframe 10016) take off, fly a
MAVSDK Mission-plugin mission to the end, return and land, while the console pushes a
parameter set to both and reads it back; four quadrotors fly a mission the console pushes
to all four and land; two PX4 and two built-in quadrotors fly one console mission in one
swarm; a fixed wing (airframe 1030) flies a console mission from its runway takeoff to its
landing, from sea level and from a 500 m origin (after its wait on the ground for PX4's
TECS). PX4's MAVLink ports are its own (14540 + i, 18570 + i), so nothing else may run PX4
SITL on this machine meanwhile. Not run in CI (no PX4 build there); see docs/px4.md.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

from px4_flights import (
    HIGH_ORIGIN,
    MIXED_PARAMS,
    QUAD_SQUARE_NE_M,
    fly_mixed,
    fly_plane,
    fly_quads,
    plane_measures,
    quad_measures,
    runtime_for,
    tecs_ground_wait_s,
    until,
)

BUILD = os.environ.get("PX4_SITL_BUILD")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not BUILD, reason="PX4_SITL_BUILD names no PX4 SITL build"),
    pytest.mark.timeout(1800),  # a hang guard, not a figure: four PX4 at a load average of 20 took over 300 s
]


def test_every_airframe_of_the_table_is_an_airframe_file_of_the_build():
    """``PX4_SIM_MODEL`` is the airframe's name: PX4's rcS finds ``etc/init.d-posix/airframes/<id>_<name>``."""
    from imflysim.px4sim.airframes import load_airframes

    folder = Path(BUILD).expanduser() / "etc" / "init.d-posix" / "airframes"
    files = {p.name for p in folder.iterdir()}
    missing = [
        f"{a.airframe_id}_{a.name}" for a in load_airframes().values() if f"{a.airframe_id}_{a.name}" not in files
    ]
    assert not missing, f"not airframes of {folder}: {missing}"


def test_two_px4_quadrotors_fly_a_mavsdk_mission_rtl_and_land_with_a_console_param_push():
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    from mavsdk.plugins.telemetry import Telemetry

    from imflysim.console.process import ConsoleProcess

    assert mavsdk is not None
    build = str(Path(BUILD).expanduser())
    runtime = runtime_for(
        [
            {
                "name": "px4quad",
                "count": 2,
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 0,
                "layout": {"type": "line", "spacing_m": 5},
                "autopilot": "px4",
                "px4": {"build_dir": build, "airframe": 10016},
            }
        ]
    )
    sdks = []
    try:
        with ConsoleProcess() as console:
            for i in range(2):
                console.add_external(f"px4quad-{i + 1}", "127.0.0.1", 18570 + i, camp="blue", system_id=i + 1)
            assert console.wait_connected(timeout_s=60.0) == []  # the nodes still not connected
            pushed = console.push_params(["px4quad-1", "px4quad-2"], {"MPC_XY_CRUISE": 6.5, "NAV_ACC_RAD": 3.0})
            assert [r.status for r in pushed.results] == ["ok", "ok"]
            read = console.read_params(["px4quad-1", "px4quad-2"], ["MPC_XY_CRUISE", "NAV_ACC_RAD"])
            for result in read.results:
                assert result.status == "ok", result.message
                values = {name: p.value for name, p in result.values.items()}
                assert values == {"MPC_XY_CRUISE": pytest.approx(6.5), "NAV_ACC_RAD": pytest.approx(3.0)}
        systems = []
        for i in range(2):
            sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            sdks.append(sdk)
            assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{14540 + i}")) == 0
            system = sdk.first_autopilot(60.0)
            assert system is not None
            systems.append(system)
        for system in systems:
            tel, action, mission = Telemetry(system), Action(system), Mission(system)
            assert until(runtime, lambda tel=tel: (h := tel.health()).is_home_position_ok and h.is_armable, 120.0)
            home = tel.home()
            dlat = 20.0 / 111_320.0
            dlon = 20.0 / (111_320.0 * math.cos(math.radians(home.latitude_deg)))
            items = [
                MissionItem(
                    latitude_deg=home.latitude_deg + a, longitude_deg=home.longitude_deg + b, relative_altitude_m=10.0
                )
                for a, b in ((dlat, 0), (dlat, dlon), (0, dlon), (0, 0))
            ]
            mission.upload_mission(MissionPlan(items))
            action.arm()
            mission.start_mission()
            assert until(runtime, mission.is_mission_finished, 300.0)
            action.return_to_launch()
            assert until(runtime, lambda tel=tel: not tel.armed(), 300.0)
        alt = runtime.runner.latest.states[:, 3]
        assert (alt < 1.0).all()
    finally:
        for sdk in sdks:
            sdk.destroy()
        runtime.close()


def _assert_the_plane_flew_its_mission_and_landed(flight, measured: dict) -> None:
    """Done, not crashed, every waypoint within 40 m, the cruise legs (waypoints at 40 m, from PX4's first cruise
    item to its landing approach) between 25 and 60 m, on the ground at the end, and PX4's land detector said so."""
    assert flight.done, (flight.samples[-1][0], flight.messages, measured)
    assert flight.final_status[0] == 0, flight.crash_reasons
    assert max(measured["waypoint_miss_m"]) < 40.0, measured
    low, high = measured["cruise_height_m"]
    assert measured["cruise_samples"] > 100 and 25.0 < low and high < 60.0, measured
    assert measured["final_height_m"] < 1.0, measured
    assert any("Landing detected" in m or "Disarmed by landing" in m for m in flight.messages["px4wing-1"])


def test_a_px4_fixed_wing_flies_a_console_mission_and_lands():
    """Airframe 1030 on imfly_fw with a rangefinder (DISTANCE_SENSOR: PX4's terrain estimate for the landing): the
    console sets FW_THR_MIN and pushes the mission over MAVLink, arms and starts it; PX4 takes off from the
    runway, passes each waypoint, holds its height on the cruise legs, glides in, flares, lands and disarms (its
    land detector), not crashed, on the runway (tests/px4_flights.py says why a sea-level origin and FW_THR_MIN)."""
    flight = fly_plane(BUILD)
    measured = plane_measures(flight)
    _assert_the_plane_flew_its_mission_and_landed(flight, measured)
    rest_n, rest_e = measured["rest_ne_m"]
    assert -100.0 < rest_n < 600.0 and abs(rest_e) < 30.0, measured  # on the runway, north of the approach


def test_a_px4_fixed_wing_from_a_500_m_origin_flies_its_mission_after_waiting_for_tecs_on_the_ground():
    """PX4's TECS starts its altitude reference near 0 m AMSL at boot (before EKF2's GPS origin) and, on the ground,
    moves it towards the altitude at 3 m/s: PX4 waits there, disarmed, for 500 m / 3 m/s plus a margin (the user's
    workaround, docs/px4.md) before the console arms it; then the same mission as from sea level, to its landing.
    Without the wait PX4 flew the plane into the ground after its takeoff (docs/px4.md)."""
    wait_s = tecs_ground_wait_s(HIGH_ORIGIN["alt_m"])
    flight = fly_plane(BUILD, origin=HIGH_ORIGIN, ground_wait_s=wait_s, limit_s=wait_s + 500.0)
    measured = plane_measures(flight)
    _assert_the_plane_flew_its_mission_and_landed(flight, measured)


def test_four_px4_quadrotors_fly_a_console_mission_and_land():
    """The console pushes one mission (takeoff, a 20 m square at 10 m, RTL) to four PX4 nodes over MAVLink, with a
    per-node offset so each flies its own square, arms them and starts the mission with one command each; every
    node passes each of its waypoints, returns, lands and disarms (PX4's land detector), none crashed."""
    flight = fly_quads(BUILD, 4)
    measured = quad_measures(flight)
    assert flight.done, (flight.samples[-1][0], flight.messages, measured)
    assert (flight.final_status == 0).all(), flight.crash_reasons
    corners = set(range(1, len(QUAD_SQUARE_NE_M) + 1))  # items: the takeoff, the square's corners, RTL
    for node_id, m in measured.items():
        # PX4 went through every item of its mission (it reports the current one), and said it finished
        assert corners <= set(m["items_current"]), (node_id, m)
        assert any("Mission finished" in t for t in flight.messages[node_id]), flight.messages[node_id]
        # the truth went round the 20 m square: PX4 accepts a corner within NAV_ACC_RAD (2 m) of where it thinks it
        # is, and that is the GPS model's position (2.1 m 1 sigma per axis)
        assert max(m["waypoint_miss_m"]) < 10.0, (node_id, m)
        assert min(m["extent_ne_m"]) > 15.0, (node_id, m)
        assert m["max_height_m"] > 6.0, (node_id, m)  # the mission's 10 m, to PX4's height estimate (9.0 m seen)
        assert m["final_height_m"] < 1.0, (node_id, m)
        assert m["rest_from_home_m"] < 10.0, (node_id, m)  # RTL: back at its home, to the GPS model's error
        assert any("Landing detected" in t or "Disarmed by landing" in t for t in flight.messages[node_id])


def test_a_mixed_swarm_of_px4_and_builtin_quadrotors_flies_one_console_mission():
    """Two PX4 quadrotors (PX4's own MAVLink ports, 18570 + i) and two built-in ones (their endpoints) in one
    scenario, one console for all four over MAVLink: a parameter set pushed to every node and read back (a result
    per node), one mission (takeoff, the 20 m square at 10 m, RTL, each from its own home); every node flies it,
    returns, lands and disarms, none crashed; GET /api/nodes and the referee's SIL/HIL column say which is which."""
    flight = fly_mixed(BUILD, px4_count=2, builtin_count=2)
    measured = quad_measures(flight)
    px4_nodes, builtin_nodes = flight.node_ids[:2], flight.node_ids[2:]
    assert {n: flight.flown_by[n] for n in px4_nodes} == {n: ("px4", "sil", "PX4 SITL") for n in px4_nodes}
    assert {n: flight.flown_by[n] for n in builtin_nodes} == {n: ("builtin", "sil", "built-in") for n in builtin_nodes}
    assert flight.params_read == {n: {k: pytest.approx(v) for k, v in MIXED_PARAMS.items()} for n in flight.node_ids}
    assert flight.done, (flight.samples[-1][0], flight.messages, measured)
    assert (flight.final_status == 0).all(), flight.crash_reasons
    corners = set(range(1, len(QUAD_SQUARE_NE_M) + 1))
    for node_id, m in measured.items():
        assert corners <= set(m["items_current"]), (node_id, m)
        assert max(m["waypoint_miss_m"]) < 10.0, (node_id, m)  # PX4: GPS model's position, NAV_ACC_RAD 2.5 m
        assert min(m["extent_ne_m"]) > 15.0, (node_id, m)
        assert m["max_height_m"] > 6.0, (node_id, m)
        assert m["final_height_m"] < 1.0, (node_id, m)
        assert m["rest_from_home_m"] < 10.0, (node_id, m)
    for node_id in px4_nodes:
        assert any("Mission finished" in t for t in flight.messages[node_id]), flight.messages[node_id]
        assert any("Landing detected" in t or "Disarmed by landing" in t for t in flight.messages[node_id])
