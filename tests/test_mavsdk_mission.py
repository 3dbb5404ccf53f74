"""The test a PX4 user writes: MAVSDK's Mission plugin flies a mission to the end on a real node.

MAVSDK 4 (``mavsdk.plugins.mission``, not MissionRaw) against a simulated quadrotor and
fixed wing that start on the ground (the fixed wing on its runway, as PX4 SITL's plane
does): upload four waypoints, arm, start the mission, wait until
``subscribe_mission_progress`` reports ``total/total`` and ``is_mission_finished()``,
then Return and wait for the disarm after landing. The simulation (JSBSim and the
autopilot, in a SimRunner) runs faster than real time; every wait is bounded by
simulated time, not by the wall clock.
"""

from __future__ import annotations

import math
import os
import textwrap
import time

import pytest

from imflysim.mavlink import MavlinkService
from imflysim.sim.runner import SimRunner
from imflysim.sim.scenarios import parse_scenario
from imflysim.sim.simulation import Simulation
from mavlink_client import free_offset

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

pytestmark = pytest.mark.slow

SPEED = 20.0
"""Times real time: MAVSDK talks in wall-clock time (heartbeats, retries), the flight needs minutes of sim time."""

ORIGIN = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)


def scenario_yaml(model: str, others: int = 0) -> str:
    """One ``model`` on the ground (node ``others``), after ``others`` quads in a group of their own."""
    before = (
        f"  - {{name: a, count: {others}, model: imfly_quad, camp: blue, altitude_m: 0, "
        "layout: {type: line, spacing_m: 10, center: {north_m: -60}}}\n"
        if others
        else ""
    )
    return (
        textwrap.dedent(f"""\
        name: mavsdk-mission
        origin: {{lat_deg: {ORIGIN[0]}, lon_deg: {ORIGIN[1]}, alt_m: {ORIGIN[2]}}}
        camps: [{{name: blue}}]
        groups:
        """)
        + before
        + f"  - {{name: v, model: {model}, camp: blue, altitude_m: 0, heading_deg: 0}}\n"
    )


def box(home, side_m: float, alt_m: float, **item) -> list[MissionItem]:
    """Four waypoints: a square of ``side_m`` north-east of home, flown clockwise, ending over home."""
    dlat = side_m / 111_320.0
    dlon = side_m / (111_320.0 * math.cos(math.radians(home.latitude_deg)))
    corners = [(dlat, 0.0), (dlat, dlon), (0.0, dlon), (0.0, 0.0)]
    return [
        MissionItem(
            latitude_deg=home.latitude_deg + a, longitude_deg=home.longitude_deg + b, relative_altitude_m=alt_m, **item
        )
        for a, b in corners
    ]


def until(runner: SimRunner, done, sim_s: float) -> bool:
    """Wait until ``done()``, for at most ``sim_s`` more seconds of *simulated* time."""
    end = runner.simulation.time_s + sim_s
    while not done():
        if runner.simulation.time_s > end or runner.step_error:
            return bool(done())
        time.sleep(0.02)
    return True


@pytest.fixture
def px4_sitl_like():
    """(runner, system) for one model: a node on the ground and MAVSDK on udpin 14540 (+offset)."""
    made = []

    def make(model: str, workers: int = 1, node: int = 0):
        scenario = parse_scenario(scenario_yaml(model, others=node), "mavsdk-mission")
        runner = SimRunner(scenario, factory=lambda s: Simulation(s, workers=workers), speed=SPEED)
        svc = MavlinkService.for_runner(runner, port_offset=free_offset())
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        made.append((runner, svc, sdk))
        runner.start()
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{svc.ports(node).offboard_remote}")) == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK saw no autopilot"
        return runner, system

    yield make
    for runner, svc, sdk in made:
        sdk.destroy()
        svc.close()
        runner.close()


@pytest.mark.parametrize(
    "model, side_m, alt_m, flight_s, item",
    [
        ("imfly_quad", 30.0, 10.0, 200.0, {}),
        ("imfly_fw", 400.0, 40.0, 400.0, {"is_fly_through": True}),
    ],
)
def test_mavsdk_mission_plugin_reaches_total_of_total_then_return_and_disarm(
    px4_sitl_like, model, side_m, alt_m, flight_s, item
):
    runner, system = px4_sitl_like(model)
    tel, action, mission = Telemetry(system), Action(system), Mission(system)
    # what a careful script waits for: a position, a home and the autopilot's ready-to-arm (SYS_STATUS prearm bit)
    assert until(
        runner, lambda: (h := tel.health()).is_home_position_ok and h.is_global_position_ok and h.is_armable, 30.0
    )
    progress: list[tuple[int, int]] = []
    mission.subscribe_mission_progress(lambda p, _: progress.append((p.current, p.total)))
    mission.upload_mission(MissionPlan(box(tel.home(), side_m, alt_m, **item)))
    action.arm()
    mission.start_mission()
    finished = until(runner, lambda: (4, 4) in progress, flight_s)
    st = runner.latest.autopilot_status(0)
    assert finished, (progress, runner.simulation.time_s, st)
    assert mission.is_mission_finished()
    assert [c for c, _ in progress] == sorted(c for c, _ in progress) and progress[-1] == (4, 4)
    action.return_to_launch()
    landed = until(runner, lambda: not tel.armed() and tel.landed_state().name == "ON_GROUND", flight_s)
    assert landed, (tel.armed(), tel.landed_state(), runner.latest.autopilot_status(0))
    assert runner.simulation.latest.node_state(0)["alt_agl_m"] < 1.0


def test_mavsdk_flies_a_mission_on_a_node_whose_shard_lives_in_a_worker_process(px4_sitl_like):
    """Two worker processes; node 1 (system id 2, MAVSDK on 14541+offset) flies in the second one, its
    MAVLink endpoint in this process talking to it through the shard boundary."""
    runner, system = px4_sitl_like("imfly_quad", workers=2, node=1)
    host = next(h for h in runner.simulation.host_infos() if 1 in h.nodes)
    assert host.kind == "worker" and host.nodes == (1,) and host.pid != os.getpid()
    tel, action, mission = Telemetry(system), Action(system), Mission(system)
    assert until(
        runner, lambda: (h := tel.health()).is_home_position_ok and h.is_global_position_ok and h.is_armable, 30.0
    )
    progress: list[tuple[int, int]] = []
    mission.subscribe_mission_progress(lambda p, _: progress.append((p.current, p.total)))
    mission.upload_mission(MissionPlan(box(tel.home(), 30.0, 10.0)))
    action.arm()
    mission.start_mission()
    assert until(runner, lambda: (4, 4) in progress, 200.0), (progress, runner.latest.autopilot_status(1))
    assert mission.is_mission_finished()
    assert runner.latest.autopilot_status(0).armed is False, "the node in the other worker was not touched"
    action.return_to_launch()
    assert until(runner, lambda: not tel.armed() and tel.landed_state().name == "ON_GROUND", 200.0)
    assert runner.latest.node_state(1)["alt_agl_m"] < 1.0
