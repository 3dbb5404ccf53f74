"""A restarted shard host's nodes resume where its last live sample had them (sim/restore.py): JSBSim at the
recorded state, the autopilot in its mode with its mission, home, parameters and offboard setpoint, and the
flight goes on; a node that had crashed stays down; a record JSBSim cannot take is a clear error."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from imflysim.autopilot.commands import (
    ArmWhenReady,
    ChangeSpeed,
    MissionItems,
    Offboard,
    ParamGet,
    ParamSet,
    SetMode,
    Takeoff,
)
from imflysim.autopilot.interface import FlightMode, MissionState, OffboardSetpoint
from imflysim.autopilot.mission_state import MISSION_STATES
from imflysim.errors import ModelError
from imflysim.physics.fdm import FIELD_INDEX
from imflysim.sim.boundary import SetActuators
from imflysim.sim.hosting import FaultKind, ShardSetup
from imflysim.sim.node import NodeStatus
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario

_F = FIELD_INDEX
MISSION = {
    "items": [
        {"command": "takeoff", "alt_m": 15},
        {"command": "waypoint", "north_m": 40, "east_m": 0, "alt_m": 15},
        {"command": "waypoint", "north_m": 40, "east_m": 40, "alt_m": 15},
        {"command": "land", "north_m": 0, "east_m": 40, "alt_m": 0},
    ]
}
LAND_NORTH_M, LAND_EAST_M = 0.0, 40.0


def _distance_m(a: np.ndarray, b: np.ndarray) -> float:
    dn = (a[_F["lat_deg"]] - b[_F["lat_deg"]]) * 111_320.0
    de = (a[_F["lon_deg"]] - b[_F["lon_deg"]]) * 111_320.0 * math.cos(math.radians(a[_F["lat_deg"]]))
    return math.sqrt(dn * dn + de * de + (a[_F["alt_amsl_m"]] - b[_F["alt_amsl_m"]]) ** 2)


def _mission_scenario():
    """Quadrotor ``m`` flies MISSION from the ground (EKF on its sensors); ``h`` hovers in another shard."""
    return make_scenario(
        groups=[
            {"name": "m", "count": 1, "model": "imfly_quad", "camp": "red", "altitude_m": 0, "mission": MISSION},
            {
                "name": "h",
                "count": 1,
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 30,
                "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": 300}},
            },
        ]
    )


def _step_until(sim: Simulation, done, limit_s: float):
    while not done(sim.latest):
        assert sim.time_s < limit_s, f"not reached by t = {limit_s} s"
        sim.step()
    return sim.latest


@pytest.mark.slow
def test_a_killed_worker_s_node_resumes_its_mission_in_the_air_and_completes_it():
    """kill -9 the worker of a quadrotor flying its mission; restarted, the node is back in the air where it was,
    in Mission on the same item, and flies the mission to its end (lands on the land item)."""
    sim = Simulation(_mission_scenario(), workers=2)
    seen = threading.Event()
    sim.on_fault = lambda fault: seen.set() if fault.kind is FaultKind.DIED else None
    try:
        q = next(n.index for n in sim.nodes if n.group == "m")
        host = next(h for h in sim.hosts if q in h.indices.tolist())
        other = next(h for h in sim.hosts if h is not host)
        assert host.kind == "worker" and other.kind == "worker"
        snap = _step_until(
            sim, lambda s: s.autopilot.mission_current[q] >= 2 and s.states[q, _F["alt_agl_m"]] > 12, 60.0
        )
        before = snap.states[q].copy()
        current = int(snap.autopilot.mission_current[q])
        assert snap.autopilot.mode[q] == list(FlightMode).index(FlightMode.MISSION)

        host.kill()
        assert seen.wait(5.0), "the death was seen"
        for _ in range(3):
            snap = sim.step()
        assert snap.status[q] == NodeStatus.LOST

        snap = sim.restart_host(host.id)
        after = snap.states[q]
        assert snap.status[q] == NodeStatus.ACTIVE
        assert _distance_m(after, before) < 0.5, "back where the last live sample had it"
        assert after[_F["alt_agl_m"]] > 12 and after[_F["on_ground"]] < 0.5, "in the air"
        assert np.linalg.norm(after[_F["vel_n_mps"] : _F["vel_d_mps"] + 1] - before[4:7]) < 0.2
        table = snap.autopilot
        assert table.mode[q] == list(FlightMode).index(FlightMode.MISSION) and table.armed[q]
        assert (
            int(table.mission_current[q]) == current and MISSION_STATES[table.mission_state[q]] is MissionState.ACTIVE
        )
        assert table.mission_count[q] == len(MISSION["items"])

        t_restart = sim.time_s
        snap = _step_until(sim, lambda s: s.time_s >= t_restart + 3.0, t_restart + 4.0)
        assert abs(snap.states[q, _F["alt_agl_m"]] - before[_F["alt_agl_m"]]) < 1.5, "it holds its altitude on"

        snap = _step_until(sim, lambda s: MISSION_STATES[s.autopilot.mission_state[q]] is MissionState.COMPLETE, 150.0)
        snap = _step_until(sim, lambda s: not s.autopilot.armed[q], sim.time_s + 10.0)
        land = sim.scenario.origin
        from imflysim.frames import LocalFrame

        north, east, _ = LocalFrame(land.lat_deg, land.lon_deg, land.alt_m).ned(
            snap.states[q, _F["lat_deg"]], snap.states[q, _F["lon_deg"]], land.alt_m
        )
        assert math.hypot(north - LAND_NORTH_M, east - LAND_EAST_M) < 5.0, (north, east)
        assert snap.states[q, _F["on_ground"]] > 0.5 and snap.status[q] == NodeStatus.ACTIVE
    finally:
        sim.close()


def test_a_restarted_shard_flies_on_as_the_uninterrupted_run():
    """The same scenario twice; one simulation restarts its (in-process) shard mid-flight. A fixed wing on its
    mission and a quadrotor climbing in Takeoff fly on as in the run without a restart: the restored state
    is the recorded one, and the paths stay close (what is not restored: integrators, sensor errors)."""
    far = {
        "items": [
            {"command": "waypoint", "north_m": 1500, "east_m": 0, "alt_m": 100},
            {"command": "waypoint", "north_m": 1500, "east_m": 1500, "alt_m": 100},
        ]
    }
    scenario = make_scenario(
        groups=[
            {"name": "wing", "count": 1, "model": "imfly_fw", "camp": "red", "altitude_m": 100, "mission": far},
            {
                "name": "quad",
                "count": 1,
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 0,
                "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": 200}},
            },
        ]
    )
    plain, restarted = Simulation(scenario), Simulation(scenario)
    try:
        for sim in (plain, restarted):
            sim.submit(1, ArmWhenReady())
            sim.submit(1, Takeoff(25.0))
            while sim.time_s < 8.0:
                sim.step()
        assert plain.latest.states[1, _F["alt_agl_m"]] > 2.0, "the quadrotor is climbing"
        snap = restarted.restart_host(0)
        for i in (0, 1):
            assert _distance_m(snap.states[i], plain.latest.states[i]) < 0.5
        for sim in (plain, restarted):
            while sim.time_s < 12.0:
                sim.step()
        a, b = plain.latest, restarted.latest
        for i in (0, 1):
            assert _distance_m(a.states[i], b.states[i]) < 2.0, (i, _distance_m(a.states[i], b.states[i]))
            assert np.array_equal(a.autopilot.mode, b.autopilot.mode)
            assert a.autopilot.mission_current[i] == b.autopilot.mission_current[i]
        assert b.autopilot.mode[1] == list(FlightMode).index(FlightMode.TAKEOFF)
        assert np.allclose(a.autopilot.home[1, :2], b.autopilot.home[1, :2], atol=1e-7), "home where it was"
    finally:
        plain.close()
        restarted.close()


def test_what_was_routed_to_a_node_comes_back_with_it_and_a_crashed_node_stays_down():
    """Parameters set, a changed speed, the mission uploaded and an offboard setpoint live only in the shard; the
    coordinator's journal brings them back. A node that crashed before the restart is frozen with its reason."""
    scenario = make_scenario(
        groups=[
            {"name": "a", "count": 2, "model": "imfly_quad", "camp": "red", "altitude_m": 30, "estimator": "truth"},
        ]
    )
    sim = Simulation(scenario)
    try:
        sim.step()
        assert sim.command(0, ParamSet("MPC_XY_CRUISE", 7.5)).accepted
        assert sim.command(0, ChangeSpeed(4.0)).ok
        target = (10.0, 0.0, -30.0)
        for _ in range(3):
            sim.submit(0, Offboard(OffboardSetpoint(position_ned_m=target, yaw_rad=0.0)))
            sim.step()
        assert sim.command(0, SetMode(FlightMode.OFFBOARD)).ok
        sim.command(1, SetActuators((0.0, 0.0, 0.0, 0.0)))  # motors off at 30 m: it falls and crashes
        snap = sim.latest
        while snap.status[1] != NodeStatus.CRASHED:
            assert sim.time_s < 20.0, "the unpowered quadrotor crashed"
            sim.submit(0, Offboard(OffboardSetpoint(position_ned_m=target, yaw_rad=0.0)))  # the stream goes on
            snap = sim.step()
        reason = snap.crash_reasons[1]
        crashed_state = snap.states[1].copy()
        assert snap.autopilot.mode[0] == list(FlightMode).index(FlightMode.OFFBOARD)
        before = snap.states[0].copy()

        snap = sim.restart_host(0)
        assert snap.status[1] == NodeStatus.CRASHED and snap.crash_reasons[1] == reason
        assert np.array_equal(snap.states[1], crashed_state)
        assert _distance_m(snap.states[0], before) < 0.5
        assert snap.autopilot.mode[0] == list(FlightMode).index(FlightMode.OFFBOARD)
        assert sim.command(0, ParamGet("MPC_XY_CRUISE")).value == pytest.approx(7.5)
        for _ in range(30):
            sim.submit(0, Offboard(OffboardSetpoint(position_ned_m=target, yaw_rad=0.0)))
            snap = sim.step()
        assert snap.autopilot.mode[0] == list(FlightMode).index(FlightMode.OFFBOARD), "the setpoint stream goes on"
        assert snap.status[1] == NodeStatus.CRASHED
    finally:
        sim.close()


def test_a_mission_uploaded_before_the_restart_is_the_node_s_after_it():
    sim = Simulation(_mission_scenario())
    try:
        _step_until(sim, lambda s: s.autopilot.mission_current[0] >= 1, 40.0)
        uploaded = sim.command(0, MissionItems())
        snap = sim.restart_host(0)
        assert sim.command(0, MissionItems()) == uploaded and len(uploaded) == len(MISSION["items"])
        assert snap.autopilot.mission_current[0] >= 1
    finally:
        sim.close()


def test_a_restore_record_the_shard_cannot_take_is_a_clear_error():
    from imflysim.sim.restore import NodeRestore

    sim = Simulation(make_scenario())
    try:
        sim.step()
        setup = sim.hosts[0].setup
        state = tuple(float(v) for v in sim.latest.states[0])
        with pytest.raises(ValueError, match="restore record for node 99: the node is not in this shard"):
            ShardSetup(setup.specs, setup.dt_s, setup.origin, restore=(NodeRestore(99, state),)).build()
        with pytest.raises(ValueError, match="restore record for node 0: 3 state values"):
            ShardSetup(setup.specs, setup.dt_s, setup.origin, restore=(NodeRestore(0, state[:3]),)).build()
        broken = list(state)
        broken[_F["vel_n_mps"]] = math.nan
        with pytest.raises(
            ModelError, match="node wing-1: JSBSim did not settle at the restored state: a non-finite state"
        ):
            ShardSetup(setup.specs, setup.dt_s, setup.origin, restore=(NodeRestore(0, tuple(broken)),)).build()
    finally:
        sim.close()
