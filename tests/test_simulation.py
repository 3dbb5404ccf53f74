"""The simulation core: snapshots in SI, lockstep, determinism, crash isolation."""

import math
import time

import numpy as np
import pytest

from autopilot_helpers import node
from imflysim.physics.fdm import STATE_SCALE
from imflysim.sim.node import NodeStatus
from imflysim.sim.runner import RunState, SimRunner
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario, scenario_dict


def _fly(sim: Simulation, seconds: float):
    snap = sim.latest
    while sim.time_s < seconds - 1e-9:
        snap = sim.step()
    return snap


def test_snapshot_fields_are_si_and_sane():
    sim = Simulation(make_scenario())
    snap = _fly(sim, 3.0)
    assert snap.time_s == pytest.approx(3.0)
    assert snap.frame == round(3.0 * 120)
    wing, quad = snap.node_state(0), snap.node_state(2)
    assert wing["alt_agl_m"] == pytest.approx(120, abs=10)
    assert wing["alt_amsl_m"] == pytest.approx(wing["alt_agl_m"] + 25.0, abs=0.5)
    assert 12 < wing["airspeed_mps"] < 25
    assert wing["groundspeed_mps"] == pytest.approx(math.hypot(*wing["vel_ned_mps"][:2]), rel=1e-6)
    assert np.linalg.norm(wing["quat_wxyz"]) == pytest.approx(1.0)
    assert quad["alt_agl_m"] == pytest.approx(30, abs=2)
    assert quad["status"] == "active" and not quad["on_ground"]
    # local NED positions agree with the layout (line, 60 m apart, across heading 0)
    ned = snap.ned_m
    assert ned[1, 1] - ned[0, 1] == pytest.approx(60, abs=1.0)
    assert ned[2, 0] == pytest.approx(200, abs=2.0)
    assert snap.nodes[0].camp == "red" and snap.nodes[2].color == "#2f6fdf"


def test_snapshots_are_immutable():
    snap = Simulation(make_scenario()).step()
    with pytest.raises(ValueError):
        snap.states[0, 0] = 1.0
    with pytest.raises(ValueError):
        snap.quat_wxyz[0, 0] = 0.0


def test_same_scenario_and_seed_fly_identical_trajectories():
    a, b = Simulation(make_scenario()), Simulation(make_scenario())
    for _ in range(60):
        sa, sb = a.step(), b.step()
        assert np.array_equal(sa.states, sb.states)
        assert np.array_equal(sa.sensor_rows, sb.sensor_rows, equal_nan=True)  # samples and estimates too
    assert not np.all(np.isnan(sa.sensor_rows))


def test_turbulence_is_seeded():
    env = {"wind": {"speed_mps": 8, "from_deg": 200}, "turbulence": {"type": "milspec", "severity": "moderate"}}
    a = _fly(Simulation(make_scenario(environment=env)), 4.0)
    b = _fly(Simulation(make_scenario(environment=env)), 4.0)
    c = _fly(Simulation(make_scenario(environment=env, seed=8)), 4.0)
    calm = _fly(Simulation(make_scenario()), 4.0)
    assert np.array_equal(a.states, b.states)
    assert not np.array_equal(a.states, c.states)
    assert not np.array_equal(a.states, calm.states)


def _wait(predicate, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


@pytest.mark.slow
def test_pause_resume_is_bit_for_bit_the_same_trajectory():
    runner = SimRunner(make_scenario(), speed=None)
    try:
        runner.start()
        for _ in range(3):  # pause at arbitrary wall-clock moments
            time.sleep(0.01)
            runner.pause()
            assert runner.state is RunState.PAUSED
            t = runner.latest.time_s
            time.sleep(0.02)
            assert runner.latest.time_s == t  # paused: time stands still
            runner.resume()
        assert _wait(lambda: runner.latest.time_s >= 6.0)
        runner.pause()
        # replay the reference to the same frame and compare
        sim = Simulation(make_scenario())
        while sim.frame < runner.latest.frame:
            sim.step()
        assert sim.frame == runner.latest.frame
        assert np.array_equal(sim.latest.states, runner.latest.states)
        assert np.array_equal(sim.latest.sensor_rows, runner.latest.sensor_rows, equal_nan=True)
    finally:
        runner.close()


def test_reset_rebuilds_the_same_initial_state():
    runner = SimRunner(make_scenario(), speed=None)
    try:
        initial = runner.latest.states.copy()
        runner.run_until(2.0)
        assert runner.latest.time_s == pytest.approx(2.0)
        runner.reset()
        assert runner.state is RunState.READY and runner.latest.time_s == 0.0
        assert np.array_equal(runner.latest.states, initial)
    finally:
        runner.close()


def test_real_time_pacing_never_runs_ahead_of_the_clock():
    runner = SimRunner(make_scenario(), speed=4.0)
    try:
        t0 = time.perf_counter()
        runner.start()
        assert _wait(lambda: runner.latest.time_s >= 1.0)
        runner.pause()
        elapsed = time.perf_counter() - t0
        # at ×4 one simulated second needs at least 0.25 s of wall time (less one snapshot period)
        assert runner.latest.time_s <= 4.0 * elapsed + runner.simulation.snapshot_period_s + 1e-9
    finally:
        runner.close()


def test_control_actions_are_checked():
    from imflysim.errors import SimStateError

    runner = SimRunner(make_scenario(), speed=None)
    try:
        with pytest.raises(SimStateError):
            runner.pause()
        with pytest.raises(SimStateError):
            runner.resume()
        runner.start()
        with pytest.raises(SimStateError):
            runner.start()
        with pytest.raises(SimStateError):
            runner.set_speed(0.0)
        runner.set_speed(2.0)
        assert runner.speed == 2.0
    finally:
        runner.close()


def test_a_diverging_vehicle_crashes_alone_and_is_frozen():
    sim = Simulation(make_scenario())
    _fly(sim, 1.0)
    victim = sim.shards[0].nodes[2]
    victim.fdm["ic/u-fps"] = float("nan")  # poke the FDM into divergence
    victim.fdm.fdm.run_ic()
    snap = _fly(sim, 2.0)
    assert snap.status[2] == NodeStatus.CRASHED
    assert "diverged" in snap.crash_reasons[2]
    frozen = snap.states[2].copy()
    assert np.all(np.isfinite(frozen))
    later = _fly(sim, 4.0)
    assert np.array_equal(later.states[2], frozen)
    others = [i for i in range(4) if i != 2]
    assert (later.status[others] == NodeStatus.ACTIVE).all()
    assert later.states[0, 0] != snap.states[0, 0]  # the others fly on


def test_ground_impact_crashes_a_falling_quadrotor_only():
    sim = Simulation(make_scenario())
    sim.set_actuators(3, [0.0, 0.0, 0.0, 0.0])  # cut quad-2's motors at 30 m
    snap = _fly(sim, 8.0)
    assert snap.status[3] == NodeStatus.CRASHED
    assert "ground impact" in snap.crash_reasons[3]
    assert (snap.status[[0, 1, 2]] == NodeStatus.ACTIVE).all()
    assert snap.node_state(2)["alt_agl_m"] == pytest.approx(30, abs=3)


def test_mean_wind_drifts_the_ground_track():
    # wind from the west (270°) at 6 m/s pushes a north-bound wing east; airspeed stays trimmed
    env = {"wind": {"speed_mps": 6.0, "from_deg": 270.0}}
    snap = _fly(Simulation(make_scenario(environment=env)), 5.0)
    wing = snap.node_state(0)
    assert wing["vel_ned_mps"][1] == pytest.approx(6.0, abs=0.5)
    assert wing["airspeed_mps"] == pytest.approx(17.0, abs=1.5)
    quad = snap.node_state(2)  # the hovering quadrotor drifts downwind too
    assert quad["vel_ned_mps"][1] > 0.5


def test_terrain_is_at_field_elevation():
    snap = Simulation(make_scenario(origin={"lat_deg": 32.568, "lon_deg": 116.785, "alt_m": 812.0})).latest
    st = snap.node_state(2)
    assert st["alt_amsl_m"] - st["alt_agl_m"] == pytest.approx(812.0, abs=0.01)


def test_a_group_can_fly_without_the_autopilot():
    data_groups = [
        {"name": "wing", "count": 1, "model": "imfly_fw", "camp": "red", "altitude_m": 120, "autopilot": False},
        {"name": "quad", "count": 1, "model": "imfly_quad", "camp": "blue", "altitude_m": 30},
    ]
    sim = Simulation(make_scenario(groups=data_groups))
    assert not node(sim, 0).has_autopilot and node(sim, 1).has_autopilot
    snap = _fly(sim, 5.0)
    assert snap.node_autopilot(0) is None and snap.node_autopilot(1) is not None
    assert snap.node_state(0)["alt_agl_m"] == pytest.approx(120, abs=5)  # bare JSBSim, trimmed


def test_a_mission_needs_the_autopilot():
    from imflysim.errors import ScenarioError
    from imflysim.sim.scenarios import validate_scenario
    from scenario_factory import scenario_dict

    data = scenario_dict()
    data["groups"][0].update(autopilot=False, mission={"items": [{"command": "takeoff", "alt_m": 20}]})
    with pytest.raises(ScenarioError, match="needs the autopilot"):
        validate_scenario(data, "s.yaml")


def test_the_shard_sweep_order_changes_no_result():
    """Frames sweep the nodes back and forth (for the caches); nodes are independent
    within a frame, so this is bit for bit the plain one-direction loop."""
    groups = [dict(g, autopilot=False) for g in scenario_dict()["groups"]]
    sim, plain = Simulation(make_scenario(groups=groups)), Simulation(make_scenario(groups=groups))
    fdms = [n.fdm for n in plain.shards[0].nodes]
    for _ in range(30):
        snap = sim.step()
        for _ in range(plain.frames_per_snapshot):
            for fdm in fdms:
                fdm.run()
        assert np.array_equal(snap.states, np.array([fdm.read_raw() for fdm in fdms]) * STATE_SCALE)
