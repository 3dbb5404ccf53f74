"""The swarm layer in the running simulation (issue 16, phase B): JSBSim nodes, the real autopilot and EKF.

Onboard runners built in the shards from picklable node specs; containment of a raising algorithm
while the simulation flies on; engagements judged from the snapshots (a target in the cone for the
dwell is out, one just outside is not); camp isolation of data-link messages; the 14-node diamond
(multirotors and fixed wings) converging, at 20 % message loss, and changing to a diagonal.

The formation flights use RTK-grade GPS (0.02 m per axis): with the default single-point GPS every
node's EKF carries its own ~2 m error, and the slot error between two of them is that difference
(docs/swarm.md, "In the running simulation", has the figures).
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from imflysim.autopilot.interface import FlightMode
from imflysim.physics.fdm import FIELD_INDEX
from imflysim.sim.node import NodeStatus
from imflysim.sim.shard import Shard
from imflysim.sim.simulation import Simulation, build_node_specs
from imflysim.swarm.engagement import NodeOut, Shot
from imflysim.swarm.runner import FaultKind, OnboardFault, RunnerState
from scenario_factory import make_scenario

RTK = {"gps": {"horizontal_sigma_m": 0.02, "vertical_sigma_m": 0.03}}
BOX = [
    {"command": "waypoint", "north_m": 250, "east_m": 0, "alt_m": 30},
    {"command": "waypoint", "north_m": 250, "east_m": 150, "alt_m": 30},
    {"command": "waypoint", "north_m": 0, "east_m": 150, "alt_m": 30},
    {"command": "waypoint", "north_m": 0, "east_m": 0, "alt_m": 30},
    {"command": "jump", "to": 0, "repeat": -1},
]


def _quad(name, camp, north, east, heading=0.0, **extra):
    return {
        "name": name,
        "count": 1,
        "model": "imfly_quad",
        "camp": camp,
        "altitude_m": 30,
        "heading_deg": heading,
        "estimator": "truth",
        "positions": [{"north_m": north, "east_m": east}],
        **extra,
    }


def _diamond_quads(formation: dict, onboard: dict | None = None) -> dict:
    group = {
        "name": "d",
        "count": 14,
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 30,
        "heading_deg": 0,
        "sensors": RTK,
        "layout": {"type": "diamond", "spacing_m": 10},
        "formation": {"shape": "diamond", "spacing_m": 10, **formation},
        "mission": {"items": BOX, "formation": False},
    }
    if onboard is not None:
        group["onboard"] = onboard
    return group


def _fly(sim: Simulation, until_s: float) -> list:
    events = []
    while sim.time_s < until_s - 1e-9:
        events += sim.step().swarm_events
    return events


def _rms_between(sim: Simulation, group: str, t0: float, t1: float) -> float:
    m = sim.swarm.formations[group].metrics
    rows = [e for t, e in zip(m.times_s, m.errors_m) if t0 <= t < t1]
    a = np.array(rows)
    return float(np.sqrt(np.nanmean(a * a)))


def test_node_specs_carry_picklable_onboard_setups_and_the_shard_builds_the_runners():
    scenario = make_scenario(
        groups=[
            {
                "name": "f",
                "count": 3,
                "model": "imfly_quad",
                "camp": "red",
                "altitude_m": 30,
                "estimator": "truth",
                "formation": {"shape": "column", "spacing_m": 8},
            },
            _quad("solo", "blue", 200, 0),
        ]
    )
    specs = build_node_specs(scenario)
    assert [s.onboard is not None for s in specs] == [True, True, True, False]
    assert specs[1].onboard.class_path.endswith("formation_follower:FormationFollower")
    assert specs[1].onboard.group_node_ids == ("f-1", "f-2", "f-3")
    copies = pickle.loads(pickle.dumps(specs))  # what a worker process is handed
    origin = (scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
    shard = Shard(copies, 1 / 120, origin)
    assert shard.onboard is not None and len(shard.onboard) == 3
    sample = pickle.loads(pickle.dumps(shard.step(4)))
    assert [s.node_index for s in sample.onboard] == [0, 1, 2]
    assert all(s.stats.state is RunnerState.RUNNING and s.stats.steps == 1 for s in sample.onboard)
    # every member beacons from its first step; the beacons leave in the shard's outbox
    assert sorted(m.sender for m in sample.outbox) == ["f-1", "f-2", "f-3"]


def test_a_raising_algorithm_is_contained_and_its_node_goes_to_its_safe_mode(caplog):
    scenario = make_scenario(
        groups=[
            _quad("bad", "red", 0, 0, onboard={"class": "swarm_algorithms:RaisesAt", "rate_hz": 10}),
            _quad("good", "red", 0, 50, onboard={"class": "swarm_algorithms:Echo", "rate_hz": 10}),
        ]
    )
    sim = Simulation(scenario)
    events = _fly(sim, 1.0)
    faults = [e for e in events if isinstance(e, OnboardFault)]
    assert len(faults) == 1
    fault = faults[0]
    assert fault.node_id == "bad" and fault.kind is FaultKind.EXCEPTION and "ZeroDivisionError" in fault.message
    first_step_s = sim.snapshot_period_s  # the first boundary after the start
    assert "_divide" in fault.traceback and math.isclose(fault.time_s, first_step_s + 0.2)  # its third step
    snap = sim.latest
    assert snap.autopilot_status(0).mode is FlightMode.HOLD  # the safe mode, commanded once
    assert sim.swarm.faults[0] is fault and sim.swarm.onboard_state[0].state is RunnerState.FAULTED
    good = sim.swarm.onboard_state[1]
    assert good.state is RunnerState.RUNNING and good.steps == 10  # 10 Hz: the other node flies on
    assert snap.status.tolist() == [NodeStatus.ACTIVE, NodeStatus.ACTIVE]
    logged = [r for r in caplog.records if r.name == "imflysim.sim.swarm" and "bad: onboard algorithm" in r.message]
    assert len(logged) == 1 and "_divide" in logged[0].message  # the log has the traceback too


def test_offboard_asked_for_before_the_estimator_aligned_flies_once_it_has():
    """An airborne node is passive (trimmed free flight) until its EKF converges; an onboard computer's
    Offboard, asked for before that, must engage the controllers then (they stayed out of the loop)."""
    goto = {"class": "swarm_algorithms:GoTo", "config": {"point_ned_m": [0.0, 0.0, -30.0]}}
    node = {**_quad("q", "red", 25, 0, onboard=goto), "estimator": "ekf"}
    sim = Simulation(make_scenario(groups=[node]))
    _fly(sim, 0.5)
    assert sim.latest.autopilot_status(0).mode is FlightMode.OFFBOARD and not sim.latest.estimates.valid[0]
    _fly(sim, 12.0)
    north, east, _ = sim.latest.ned_m[0]
    assert math.hypot(north, east) < 5.0  # it flew the 25 m to the setpoint (without the fix: still at 25 m)


def _duel(on_hit: str) -> Simulation:
    """red-a has blue-a 50 m ahead on its nose; red-b has blue-b 50 m ahead, 12° off a 10° cone."""
    off = 50 * math.tan(math.radians(12.0))
    return Simulation(
        make_scenario(
            groups=[
                _quad("red-a", "red", -50, 0),
                _quad("blue-a", "blue", 0, 0),
                _quad("red-b", "red", -50, 300),
                _quad("blue-b", "blue", 0, 300 + off),
            ],
            engagement={
                "weapon": {"half_angle_deg": 10, "range_m": 100, "dwell_s": 1.0, "pk": 1.0, "ammunition": 2},
                "unarmed_camps": ["blue"],
                "on_hit": on_hit,
                "end": "never",
            },
        )
    )


@pytest.mark.parametrize("on_hit", ["land", "remove"])
def test_a_target_in_the_cone_for_the_dwell_is_out_and_one_just_outside_is_not(on_hit):
    sim = _duel(on_hit)
    before = _fly(sim, 0.9)
    assert not [e for e in before if isinstance(e, Shot)]  # not before the dwell
    events = before + _fly(sim, 3.0)
    shots = [e for e in events if isinstance(e, Shot)]
    assert [(s.shooter, s.target, s.killed) for s in shots] == [("red-a", "blue-a", True)]
    assert 1.0 <= shots[0].time_s <= 1.1 and shots[0].off_axis_deg < 10.0
    outs = [e for e in events if isinstance(e, NodeOut)]
    assert [o.node for o in outs] == ["blue-a"]
    snap = sim.latest
    if on_hit == "land":
        assert snap.autopilot_status(1).mode is FlightMode.LAND
        assert snap.status[1] == NodeStatus.ACTIVE
    else:
        assert snap.status[1] == NodeStatus.OUT and "red-a" in snap.crash_reasons[1]
    assert snap.status[3] == NodeStatus.ACTIVE and snap.autopilot_status(3).mode is not FlightMode.LAND
    score = sim.swarm.score()
    red = next(c for c in score["camps"] if c["camp"] == "red")
    assert (red["shots"], red["kills"], red["rounds_left"]) == (1, 1, 3)
    assert score["survivors"]["blue"] == ["blue-b"]


def test_camps_do_not_hear_each_others_messages():
    listener = {"class": "swarm_algorithms:Listener", "rate_hz": 10}
    scenario = make_scenario(
        groups=[
            {**_quad("r", "red", 0, 0, onboard=listener), "count": 2, "positions": None},
            {**_quad("b", "blue", 60, 0, onboard=listener), "count": 2, "positions": None},
        ],
        datalink={},  # the radio model: every camp on its own channel
    )
    sim = Simulation(scenario)
    _fly(sim, 2.0)
    heard = {}
    for shard in sim.shards:
        for row, runner in shard.onboard.runners.items():
            heard[shard.onboard.node_ids[row]] = runner.instance.heard_from
    assert heard["r-1"] == {"r-2"} and heard["r-2"] == {"r-1"}
    assert heard["b-1"] == {"b-2"} and heard["b-2"] == {"b-1"}


@pytest.mark.slow
def test_the_quadrotor_diamond_converges_and_changes_to_a_diagonal():
    sim = Simulation(make_scenario(groups=[_diamond_quads({"changes": [{"at_s": 25.0, "shape": "echelon_right"}]})]))
    _fly(sim, 45.0)
    diamond = _rms_between(sim, "d", 12.0, 25.0)
    diagonal = _rms_between(sim, "d", 35.0, 45.0)
    print(f"quadrotor diamond {diamond:.2f} m, diagonal {diagonal:.2f} m")
    assert diamond < 2.0 and diagonal < 2.0
    track = sim.swarm.formations["d"]
    assert track.shape.value == "echelon_right"
    assert _rms_between(sim, "d", 25.0, 27.0) > diagonal  # it re-formed: the slots moved at the change


@pytest.mark.slow
def test_the_quadrotor_diamond_holds_at_20_percent_message_loss():
    lossy = {"class": "swarm_algorithms:LossyFollower", "config": {"loss": 0.2}}
    sim = Simulation(make_scenario(groups=[_diamond_quads({}, lossy)]))
    _fly(sim, 25.0)
    rms = _rms_between(sim, "d", 12.0, 25.0)
    dropped = sum(r.instance.dropped for r in sim.shards[0].onboard.runners.values())
    print(f"quadrotor diamond at 20 % loss {rms:.2f} m ({dropped} deliveries dropped)")
    assert dropped > 0 and rms < 2 * 2.0


@pytest.mark.slow
def test_the_fixed_wing_diamond_converges():
    scenario = make_scenario(
        groups=[
            {
                "name": "w",
                "count": 14,
                "model": "imfly_fw",
                "camp": "red",
                "altitude_m": 120,
                "heading_deg": 0,
                "sensors": RTK,
                "layout": {"type": "diamond", "spacing_m": 30},
                "formation": {"shape": "diamond", "spacing_m": 30},
                "mission": {
                    "items": [
                        {"command": "waypoint", "north_m": 3000, "east_m": 0, "alt_m": 120},
                        {"command": "waypoint", "north_m": 0, "east_m": 0, "alt_m": 120},
                        {"command": "jump", "to": 0, "repeat": -1},
                    ],
                    "formation": False,
                },
            }
        ],
        environment={"wind": {"speed_mps": 3.0, "from_deg": 270}},
    )
    sim = Simulation(scenario)
    _fly(sim, 75.0)
    rms = _rms_between(sim, "w", 55.0, 75.0)
    print(f"fixed-wing diamond {rms:.2f} m")
    assert rms < 10.0


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_a_fixed_wing_echelon_keeps_its_shape_through_a_90_degree_corner():
    """14 fixed wings in echelon right (30 m spacing: the last slot 390 m from the leader), the leader turning 90°
    left at a mission corner, so every follower is outside the turn. Slots that turned with the leader at once
    swung the outer ones at ~7x a follower's top speed: over 300 m RMS after the corner, 85 s to come back under
    10 m (docs/swarm.md). The formation's heading now turns at the rate its farthest slot can fly."""
    scenario = make_scenario(
        groups=[
            {
                "name": "w",
                "count": 14,
                "model": "imfly_fw",
                "camp": "red",
                "altitude_m": 120,
                "heading_deg": 0,
                "estimator": "truth",  # the guidance is the subject here, not the EKF (and it halves the cost)
                "layout": {"type": "echelon", "spacing_m": 30, "center": {"north_m": 200, "east_m": 0}},
                "formation": {"shape": "echelon_right", "spacing_m": 30},
                "mission": {
                    "items": [  # the first waypoint within MIS_DIST_1WP (900 m) of every node
                        {"command": "waypoint", "north_m": 800, "east_m": 0, "alt_m": 120},
                        {"command": "waypoint", "north_m": 1050, "east_m": 0, "alt_m": 120},
                        {"command": "waypoint", "north_m": 1050, "east_m": -3000, "alt_m": 120},
                    ],
                    "formation": False,
                },
            }
        ],
        environment={"wind": {"speed_mps": 3.0, "from_deg": 270}},
    )
    sim = Simulation(scenario)
    track = sim.swarm.formations["w"]
    leader = track.leader
    corner_s = heading_at_corner = None
    while corner_s is None or sim.time_s < corner_s + 35.0 - 1e-9:
        snap = sim.step()
        vn, ve = snap.states[leader][[FIELD_INDEX["vel_n_mps"], FIELD_INDEX["vel_e_mps"]]]
        if corner_s is None and math.atan2(ve, vn) < -math.radians(45):  # the leader is half way round
            corner_s = sim.time_s
            heading_at_corner = track.heading.heading_rad
        assert sim.time_s < 90.0, "the leader never turned"
    before = _rms_between(sim, "w", corner_s - 10.0, corner_s - 3.0)
    worst = max(r for t, r in track.metrics.rms_series() if t >= corner_s - 3.0)
    after = _rms_between(sim, "w", corner_s + 20.0, corner_s + 35.0)
    print(
        f"echelon through a corner at {corner_s:.1f} s: {before:.2f} m before, worst {worst:.1f} m, {after:.2f} m after"
    )
    assert worst < 60.0  # rigid slots: 359 m
    assert after < 10.0  # rigid slots: 133 m
    assert before < 10.0
    # and the shape does turn towards the new heading, at the farthest slot's rotation speed (3 m/s over 390 m)
    limit = track.heading.max_rate_radps
    assert limit == pytest.approx(3.0 / 390.0, rel=1e-6)
    turned = heading_at_corner - track.heading.heading_rad
    assert turned == pytest.approx(limit * 35.0, abs=limit * 1.0)


def test_shots_nodes_out_and_formation_samples_are_in_the_recording(tmp_path):
    from imflysim.recording.recorder import Recorder
    from imflysim.recording.segments import read_table
    from recording_helpers import fly

    scenario = _duel("land").scenario
    scenario = scenario.model_copy(
        update={"groups": [*scenario.groups[:2], *make_scenario(groups=[_formation_pair()]).groups]}
    )
    recorder = Recorder(tmp_path)
    fly(scenario, 1.5, recorder)
    (run_dir,) = recorder.close()
    table = read_table(run_dir, "events").to_pylist()
    engagement = [(e["name"], e["node_id"]) for e in table if e["kind"] == "engagement"]
    assert engagement == [("Shot", "red-a"), ("NodeOut", "blue-a")]
    samples = [e for e in table if e["kind"] == "swarm" and e["name"] == "FormationSample"]
    assert samples and all('"group": "pair"' in e["detail"] for e in samples)


def _formation_pair() -> dict:
    return {
        "name": "pair",
        "count": 2,
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 30,
        "estimator": "truth",
        "layout": {"type": "line", "spacing_m": 10, "center": {"north_m": 0, "east_m": 600}},
        "formation": {"shape": "column", "spacing_m": 10},
    }


def test_imflysim_run_ends_with_the_formation_error_and_the_engagement(capsys):
    from pathlib import Path

    from imflysim.cli import main

    scenario = Path(__file__).parents[1] / "scenarios" / "red-vs-blue.yaml"
    assert main(["run", str(scenario), "--duration", "2", "--quiet", "--no-record"]) == 0
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if line.startswith("formation RMS slot error: ")]
    assert len(lines) == 2 and "group red, diamond, 4 followers" in lines[0]
    assert float(lines[0].split(": ")[1].split(" m")[0]) >= 0.0
    assert "engagement: winner draw; survivors red 5/5, blue 5/5; 0 shots, 0 kills; at 2.0 s (end of the run)" in out
    assert "onboard algorithms: 10 nodes, 0 faulted" in out
