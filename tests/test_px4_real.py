"""Real PX4 SITL on JSBSim physics — runs only when ``PX4_SITL_BUILD`` names a PX4 SITL build folder.

``PX4_SITL_BUILD=~/PX4-Autopilot/build/px4_sitl_default``: the runtime starts the PX4
instances itself (``px4.build_dir``). Two quadrotors (airframe 10016) take off, fly a
MAVSDK Mission-plugin mission to the end, return and land, while the console pushes a
parameter set to both and reads it back; a fixed wing (airframe 1030) takes off and
loiters. PX4's MAVLink ports are its own (14540 + i, 18570 + i), so nothing else may run
PX4 SITL on this machine meanwhile. Not run in CI (no PX4 build there); see docs/px4.md.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import pytest

BUILD = os.environ.get("PX4_SITL_BUILD")
pytestmark = [pytest.mark.slow, pytest.mark.skipif(not BUILD, reason="PX4_SITL_BUILD names no PX4 SITL build")]

ORIGIN = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0}  # PX4 SITL's default home
SPEED = 4.0


def test_every_airframe_of_the_table_is_an_airframe_file_of_the_build():
    """``PX4_SIM_MODEL`` is the airframe's name: PX4's rcS finds ``etc/init.d-posix/airframes/<id>_<name>``."""
    from imflysim.px4sim.airframes import load_airframes

    folder = Path(BUILD).expanduser() / "etc" / "init.d-posix" / "airframes"
    files = {p.name for p in folder.iterdir()}
    missing = [
        f"{a.airframe_id}_{a.name}" for a in load_airframes().values() if f"{a.airframe_id}_{a.name}" not in files
    ]
    assert not missing, f"not airframes of {folder}: {missing}"


def _runtime(groups: list[dict]):
    from imflysim.runtime import Runtime
    from imflysim.settings import Settings
    from imflysim.sim.scenarios import validate_scenario

    scenario = validate_scenario(
        {
            "name": "px4-real",
            "origin": ORIGIN,
            "physics": {"rate_hz": 250, "snapshot_hz": 50},
            "camps": [{"name": "blue"}],
            "groups": groups,
        },
        "<px4-real>",
    )
    runtime = Runtime(Settings(mavlink=False, referee_port=0, autostart=False), scenario=scenario, speed=SPEED)
    runtime.start()
    return runtime


def _until(runtime, done, sim_s: float) -> bool:
    end = runtime.runner.simulation.time_s + sim_s
    while not done():
        if runtime.runner.simulation.time_s > end or runtime.runner.step_error:
            return bool(done())
        time.sleep(0.05)
    return True


def test_two_px4_quadrotors_fly_a_mavsdk_mission_rtl_and_land_with_a_console_param_push():
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    from mavsdk.plugins.telemetry import Telemetry

    from imflysim.console.process import ConsoleProcess

    assert mavsdk is not None
    build = str(Path(BUILD).expanduser())
    runtime = _runtime(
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
            assert _until(runtime, lambda tel=tel: (h := tel.health()).is_home_position_ok and h.is_armable, 120.0)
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
            assert _until(runtime, mission.is_mission_finished, 300.0)
            action.return_to_launch()
            assert _until(runtime, lambda tel=tel: not tel.armed(), 300.0)
        alt = runtime.runner.latest.states[:, 3]
        assert (alt < 1.0).all()
    finally:
        for sdk in sdks:
            sdk.destroy()
        runtime.close()


def test_a_px4_fixed_wing_takes_off_and_loiters():
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    assert mavsdk is not None
    runtime = _runtime(
        [
            {
                "name": "px4wing",
                "model": "imfly_fw",
                "camp": "blue",
                "altitude_m": 0,
                "autopilot": "px4",
                "px4": {"build_dir": str(Path(BUILD).expanduser()), "airframe": 1030},
            }
        ]
    )
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(sdk.add_any_connection("udpin://127.0.0.1:14540")) == 0
        system = sdk.first_autopilot(60.0)
        assert system is not None
        tel, action = Telemetry(system), Action(system)
        assert _until(runtime, lambda: tel.health().is_armable, 120.0)
        action.arm()
        action.takeoff()
        assert _until(runtime, lambda: runtime.runner.latest.states[0][3] > 25.0, 120.0)
        t0 = runtime.runner.simulation.time_s
        assert _until(runtime, lambda: runtime.runner.simulation.time_s > t0 + 60.0, 120.0)
        assert runtime.runner.latest.states[0][3] > 20.0 and runtime.runner.latest.status[0] == 0
    finally:
        sdk.destroy()
        runtime.close()
