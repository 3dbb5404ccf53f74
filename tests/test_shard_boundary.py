"""The shard boundary: commands in as plain data, applied at fixed frames, results and status out.

Nothing outside a shard holds an object inside it; what crosses is picklable (it will cross
process and machine boundaries in worker processes and Ray actors); the same scenario, seed
and command schedule give the same run bit for bit, whoever applied the commands and when
(a headless loop, a paused runner answering at once, a running one between steps).
"""

from __future__ import annotations

import pickle
import threading
import time

import numpy as np
import pytest

from autopilot_helpers import node, wp
from imflysim.autopilot import commands as C
from imflysim.autopilot.interface import CommandResult, FlightMode, OffboardSetpoint, Result
from imflysim.datalink.messages import MessageKind
from imflysim.sim.boundary import COMMANDS, Freeze, NodeEvent, Reply, Request, SendMessage, SetActuators, SetRcChannels
from imflysim.sim.onboard import HaltOnboard, RestartOnboard, ToOnboard
from imflysim.sim.runner import SimRunner
from imflysim.sim.simulation import Simulation
from imflysim.swarm.observation import SetFormation
from scenario_factory import make_scenario


def _scenario():
    """On ground truth: the commands act from frame 0 (on the EKF they would wait for its alignment;
    the sensors' determinism is tests/test_estimator.py's and test_simulation.py's)."""
    return make_scenario(
        groups=[
            {
                "name": "wing",
                "count": 2,
                "model": "imfly_fw",
                "camp": "red",
                "altitude_m": 120,
                "layout": {"type": "line", "spacing_m": 60},
                "estimator": "truth",
            },
            {
                "name": "quad",
                "count": 2,
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 0,
                "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": 200}},
                "estimator": "truth",
            },
        ]
    )


def _schedule():
    """(frame, node, command): take-offs, a return, offboard setpoints and a mode switch, a battery fault."""
    sp = OffboardSetpoint(velocity_ned_mps=(1.0, 0.5, -0.3), yaw_rad=0.2)
    out = [
        (8, 2, C.Takeoff(15.0)),
        (8, 2, C.Arm()),
        (8, 3, C.Takeoff(None)),
        (12, 3, C.Arm()),
        (40, 0, C.SetMode(FlightMode.HOLD)),
        (60, 1, C.ReturnToLaunch()),
        (80, 0, C.SetBattery(9.0)),
    ]
    out += [(f, 3, C.Offboard(sp)) for f in range(200, 260, 8)]
    out += [(216, 3, C.SetMode(FlightMode.OFFBOARD)), (240, 2, C.Land())]
    return sorted(out, key=lambda e: e[0])


def _fly_headless(scenario, schedule, until_frame: int):
    sim = Simulation(scenario)
    sim.commands.log = []
    pending = list(schedule)
    states = []
    while sim.frame < until_frame:
        while pending and pending[0][0] <= sim.frame:
            _, i, cmd = pending.pop(0)
            sim.submit(i, cmd)
        states.append(sim.step().states.copy())
    return sim, np.array(states)


def test_every_command_and_what_answers_it_is_plain_picklable_data():
    items = (wp(0, 10, 0, 10.0), wp(1, 20, 0, 10.0))
    sp = OffboardSetpoint(position_ned_m=(1.0, 2.0, -3.0), yaw_rad=0.5)
    examples = [
        C.Arm(True),
        C.ArmWhenReady(),
        C.Disarm(),
        C.SetMode(FlightMode.MISSION),
        C.Takeoff(12.0),
        C.Land(),
        C.ReturnToLaunch(),
        C.Hold(),
        C.MissionStart(1),
        C.Reposition(47.0, 8.0, 420.0, 5.0),
        C.ChangeSpeed(3.0),
        C.MissionUpload(items),
        C.MissionClear(),
        C.MissionSetCurrent(-1, True),
        C.ParamSet("NAV_ACC_RAD", 3.0),
        C.Offboard(sp),
        C.SetBattery(None),
        C.GcsHeartbeat(),
        C.ParamList(),
        C.ParamGet(4),
        C.MissionItems(),
        SendMessage(b"beacon", MessageKind.CAMP, "red"),
        ToOnboard(SetFormation("column", 12.0)),
        RestartOnboard(),
        HaltOnboard(),
        Freeze("hit by blue-1"),
        SetActuators((0.1, 0.2, 0.3, 0.4)),
        SetRcChannels((1500, 1500, 1000, 1500)),
    ]
    assert {type(c) for c in examples} == set(COMMANDS)
    for c in examples:
        assert pickle.loads(pickle.dumps(c)) == c
    sim = Simulation(_scenario())
    requests = [Request(k + 1, 2, c) for k, c in enumerate(examples[:-1])]
    sample = sim.shards[0].step(sim.frames_per_snapshot, requests)  # what a worker would send back
    back = pickle.loads(pickle.dumps(sample))
    assert [r.request_id for r in back.replies] == [r.request_id for r in requests]
    assert all(isinstance(r, Reply) and r.frame == 0 for r in back.replies)
    assert isinstance(back.replies[0].result, CommandResult)
    assert all(isinstance(e, NodeEvent) for e in back.events) and back.events
    assert np.array_equal(back.states, sample.states) and np.array_equal(back.autopilot.mode, sample.autopilot.mode)
    assert back.autopilot.status(2, 1.0) == sample.autopilot.status(2, 1.0)
    assert back.outbox == sample.outbox and [m.payload for m in back.outbox] == [b"beacon"]
    onboard = [
        r.result
        for r in back.replies
        if isinstance(requests[r.request_id - 1].command, (ToOnboard, RestartOnboard, HaltOnboard))
    ]
    assert [r.result for r in onboard] == [Result.DENIED] * 3  # this node runs no onboard algorithm
    assert back.status[2] == 3 and "blue-1" in back.crash_reasons[2]  # frozen: NodeStatus.OUT


def test_the_same_command_schedule_gives_the_same_run_bit_for_bit():
    sim_a, a = _fly_headless(_scenario(), _schedule(), 300)
    sim_b, b = _fly_headless(_scenario(), _schedule(), 300)
    assert np.array_equal(a, b) and sim_a.commands.log == sim_b.commands.log
    assert [f for f, _, _ in sim_a.commands.log] == [f for f, _, _ in _schedule()]  # applied where scheduled
    _, c = _fly_headless(_scenario(), [(f + 4, i, cmd) for f, i, cmd in _schedule()], 300)
    assert not np.array_equal(a, c)  # one snapshot period later is another run


def test_a_paused_runner_answers_at_once_and_the_run_replays_bit_for_bit():
    """Commands sent to a running, paced runner land at whatever boundary comes; the log says which,
    and a headless replay of that schedule flies the same trajectories."""
    scenario = _scenario()
    runner = SimRunner(scenario, speed=20.0)
    runner.simulation.commands.log = []
    try:
        t0 = time.perf_counter()
        result = runner.command(2, C.Takeoff(15.0))  # READY: the runner's thread applies it at once
        assert result.ok and time.perf_counter() - t0 < 5.0
        assert runner.command(2, C.Arm()).ok
        assert runner.latest.autopilot_status(2).armed  # the status that came with the answer
        runner.start()
        for i, cmd in ((3, C.Takeoff(None)), (3, C.Arm()), (0, C.SetMode(FlightMode.HOLD)), (1, C.ReturnToLaunch())):
            time.sleep(0.05)
            assert runner.command(i, cmd).ok, cmd
        deadline = time.monotonic() + 30
        while runner.latest.frame < 240 and time.monotonic() < deadline:
            time.sleep(0.02)
        runner.pause()
        assert runner.command(2, C.Land()).ok  # paused: answered without stepping
        end = runner.latest.frame + 40
        runner.resume()
        while runner.latest.frame < end and time.monotonic() < deadline:
            time.sleep(0.02)
        runner.pause()
        log = list(runner.simulation.commands.log)
        frame = runner.simulation.frame
        live = runner.latest.states.copy()
    finally:
        runner.close()
    assert len(log) == 7 and log == sorted(log, key=lambda e: e[0])
    replay, states = _fly_headless(scenario, log, frame)
    assert replay.commands.log == log
    assert np.array_equal(states[-1], live)


def test_bad_commands_are_refused_at_the_door_and_change_nothing():
    sim = Simulation(_scenario())
    with pytest.raises(IndexError, match="node index 9 outside 0..3"):
        sim.submit(9, C.Arm())
    with pytest.raises(TypeError, match="is not a node command"):
        sim.submit(0, "arm")
    assert len(sim.commands) == 0
    # a command whose values break it inside is answered FAILED; the next one still applies
    got = []
    sim.submit(2, C.Reposition("north", 8.0), got.append)
    sim.submit(2, C.Arm(), got.append)
    sim.apply_pending()
    assert got[0].result is Result.FAILED and "TypeError" in got[0].reason and got[1].ok


def test_a_node_without_an_autopilot_says_so():
    sim = Simulation(make_scenario(groups=[{"name": "c", "model": "c172x", "camp": "red", "altitude_m": 300}]))
    assert sim.command(0, C.Arm()) == C.NO_AUTOPILOT
    assert sim.command(0, C.ParamList()) == () and sim.command(0, C.ParamGet("NAV_ACC_RAD")) is None
    assert sim.command(0, SetActuators((0.5, 0.0, 0.0, 0.6))) is None  # direct control works without one


def test_status_and_events_travel_in_the_snapshot():
    sim = Simulation(_scenario())
    seen: list = []
    sim.add_listener(lambda snap: seen.extend(snap.events))
    assert sim.command(2, C.MissionUpload((wp(0, 200, 0, 10.0), wp(1, 220, 0, 10.0)))).ok
    table = sim.latest.autopilot
    assert table.mission_count[2] == 2 and table.mission_version[2] == 1 and table.mission_count[3] == 0
    assert [e.event.kind for e in seen if e.node_index == 2] == ["mission_current"]
    assert sim.command(2, C.SetMode(FlightMode.MISSION)).ok and sim.command(2, C.Arm()).ok
    st = sim.latest.autopilot_status(2)
    assert st.armed and st.mode is FlightMode.MISSION and st.home is not None and st.local_origin is not None
    assert "armed" in [e.event.text for e in seen if e.node_index == 2]
    assert sim.latest.frame == 0  # all at frame 0: nothing was stepped


def test_a_reply_comes_back_on_the_stepping_thread_of_a_running_runner():
    runner = SimRunner(_scenario(), speed=None)
    try:
        runner.start()
        threads: list = []
        done = threading.Event()

        def reply(result):
            threads.append(threading.current_thread().name)
            done.set()

        runner.simulation.submit(0, C.ParamGet("NAV_ACC_RAD"), reply)
        assert done.wait(10) and threads == ["imflysim-sim"]
    finally:
        runner.close()


def test_node_clients_hold_nothing_of_the_shard():
    sim = Simulation(_scenario())
    client = node(sim, 2)
    assert vars(client).keys() == {"target", "simulation", "index", "_events"}
    assert client.param_set("MIS_TAKEOFF_ALT", 4.0)[0] and client.param_get("MIS_TAKEOFF_ALT").value == 4.0
    assert client.param_set("NOPE", 1.0) == (False, None, "unknown parameter 'NOPE'")


def test_the_status_table_a_snapshot_carries_is_the_autopilots_status_at_every_step():
    """The shard copies the columns written only through the command surface when they change, and
    shares the copies between snapshots; at every step the table must equal one built afresh."""
    from imflysim.autopilot.status import COLUMNS, AutopilotTable

    scenario = make_scenario(
        groups=[
            {
                "name": "quad",
                "count": 3,
                "model": "imfly_quad",
                "camp": "blue",
                "altitude_m": 0,
                "layout": {"type": "line", "spacing_m": 20},
            }
        ]
    )
    sim, _ = _fly_headless(scenario, [], 0)
    fleet = sim.shards[0].fleet
    pending = [
        (8, 0, C.Takeoff(12.0)),
        (8, 0, C.Arm()),
        (12, 1, C.MissionUpload((wp(0, 20, 0, 10.0),))),
        (12, 1, C.SetMode(FlightMode.MISSION)),
        (16, 1, C.Arm()),
        (40, 2, C.SetBattery(9.0)),
        (60, 2, C.ParamSet("COM_ARM_WO_GPS", 1.0)),
        (120, 0, C.ReturnToLaunch()),
        (160, 2, SetActuators((0.2,) * 4)),
    ]
    earlier = []
    while sim.frame < 400:
        while pending and pending[0][0] <= sim.frame:
            _, i, cmd = pending.pop(0)
            sim.submit(i, cmd)
        snap = sim.step()
        g = fleet.groups[0]
        fresh = AutopilotTable.assemble(3, [(g.rows, g.status_columns(), g.infeasible_reasons())])
        for name in COLUMNS:
            assert np.array_equal(getattr(snap.autopilot, name), getattr(fresh, name), equal_nan=True), (
                sim.frame,
                name,
            )
        earlier.append((snap.autopilot, {name: getattr(snap.autopilot, name).copy() for name in COLUMNS}))
    for table, copy in earlier:  # what a snapshot carried never changes afterwards
        assert all(np.array_equal(getattr(table, name), copy[name], equal_nan=True) for name in COLUMNS)
