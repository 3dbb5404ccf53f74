"""PX4's simulator interface, tested against a peer that behaves as PX4's ``simulator_mavlink`` client.

Real JSBSim physics, real TCP on loopback, pymavlink's MAVLink 2 framing on both ends.
The peer (``imflysim.px4sim.peer``) connects and retries as PX4 does, answers each
HIL_SENSOR with one HIL_ACTUATOR_CONTROLS and records what it received.
"""

from __future__ import annotations

import logging
import math
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from imflysim.errors import ScenarioError
from imflysim.physics.fdm import FIELD_INDEX
from imflysim.physics.models import resolve_model
from imflysim.px4sim.airframes import _parse, airframe
from imflysim.px4sim.link import LinkPhase
from imflysim.px4sim.messages import SensorSource
from imflysim.px4sim.peer import Px4Peer
from imflysim.sim.node import NodeStatus
from imflysim.sim.scenarios import validate_scenario
from imflysim.sim.simulation import Simulation
from px4_helpers import builtin_group, free_tcp_base, px4_group, px4_scenario
from scenario_factory import scenario_dict

ALT = FIELD_INDEX["alt_agl_m"]


def _px4_node(sim: Simulation, row: int = 0):
    return sim.shards[0].px4.by_row[row]


def _step_until_connected(sim: Simulation, rows=(0,), limit: int = 2000) -> None:
    """Step until the peers of ``rows`` connected (the held nodes do not advance meanwhile)."""
    for _ in range(limit):
        sim.step()
        if all(_px4_node(sim, r).link.phase is not LinkPhase.LISTENING for r in rows):
            return
        time.sleep(0.001)
    raise AssertionError("the peer never connected")


def _fly(sim: Simulation, frames: int, row: int = 0) -> None:
    """Step until PX4 node ``row`` has taken ``frames`` physics steps (fails if it stops being active)."""
    node = _px4_node(sim, row)
    while node.frames < frames:
        assert sim.latest.status[row] == NodeStatus.ACTIVE, sim.latest.crash_reasons
        sim.step()


@pytest.fixture
def closing():
    sims, peers = [], []
    yield sims, peers
    for p in peers:
        p.stop()
    for s in sims:
        s.close()


def _run(closing, scenario, peers_kw: list[dict]):
    sims, peers = closing
    sim = Simulation(scenario)
    sims.append(sim)
    base = scenario.groups[0].px4.tcp_port_base
    started = [Px4Peer(base + i, **kw).start() for i, kw in enumerate(peers_kw)]
    peers.extend(started)
    _step_until_connected(sim, rows=tuple(range(len(peers_kw))))
    return sim, started


# -- scenario schema ------------------------------------------------------------------
def test_autopilot_kinds_and_px4_block_are_validated_with_clear_errors(tmp_path):
    base = free_tcp_base(1)
    ok = px4_scenario(px4_group(base))
    assert ok.groups[0].autopilot == "px4" and ok.groups[0].px4.airframe == 10016
    old = validate_scenario(scenario_dict(), "<t>")
    assert {g.autopilot.value for g in old.groups} == {"builtin"}
    as_bool = validate_scenario(scenario_dict(groups=[dict(builtin_group(), autopilot=False)]), "<t>")
    assert as_bool.groups[0].autopilot == "none"

    def problems(group: dict) -> list:
        with pytest.raises(ScenarioError) as err:
            validate_scenario(scenario_dict(groups=[group]), "<t>")
        return err.value.problems

    assert any("groups[0].autopilot" == p[0] for p in problems(dict(builtin_group(), autopilot="ardupilot")))
    p = problems(dict(builtin_group(), px4={"airframe": 10016}))
    assert "autopilot is 'builtin'" in p[0][1]
    p = problems(px4_group(base, airframe=4242))
    assert p[0][0] == "groups[0].px4.airframe" and "4242 is not supported" in p[0][1] and "10016" in p[0][1]
    p = problems(px4_group(base, airframe=4001))  # a known airframe PX4 flies through Gazebo, not simulator_mavlink
    assert p[0][0] == "groups[0].px4.airframe" and "gz_x500" in p[0][1] and "SIM_GZ_EC_FUNC" in p[0][1]
    assert "use 10016" in p[0][1] and "4001 (gz_x500)" not in p[0][1].split("supported:")[1]
    p = problems(px4_group(base, airframe=1030))  # a plane airframe on the quadrotor
    assert p[0][0] == "groups[0].px4.airframe" and "fixed_wing" in p[0][1] and "imfly_quad" in p[0][1]
    p = problems(px4_group(base, build_dir=str(tmp_path / "nope")))
    assert p[0][0] == "groups[0].px4.build_dir" and "does not exist" in p[0][1]
    p = problems(px4_group(base, stall_report_s=3.0, lost_timeout_s=2.0))
    assert "stall_report_s" in p[0][1]
    p = problems(
        dict(px4_group(base), mission={"items": [{"command": "waypoint", "north_m": 0, "east_m": 0, "alt_m": 10}]})
    )
    assert any("ground station" in m for _, m in p)


def test_airframe_table_maps_px4_outputs_onto_the_models():
    quad = airframe(10016, "t").mapping_for(resolve_model("imfly_quad"), "t")
    controls = np.zeros(16)
    controls[:4] = (0.1, 0.2, 0.3, 0.4)
    assert quad.actuators(controls).tolist() == pytest.approx([0.1, 0.2, 0.3, 0.4])
    plane = airframe(1030, "t").mapping_for(resolve_model("imfly_fw"), "t")
    roll_right = np.zeros(16)
    roll_right[5], roll_right[6] = -0.4, 0.4  # PX4's allocation for a right roll: left aileron -, right +
    aileron, elevator, rudder, throttle = plane.actuators(roll_right)
    assert aileron == pytest.approx(0.4) and elevator == rudder == throttle == 0.0
    pitch_up_yaw_right = np.zeros(16)
    pitch_up_yaw_right[7], pitch_up_yaw_right[2], pitch_up_yaw_right[4] = 0.5, 0.3, 0.7
    # JSBSim: elevator +1 = nose down, rudder +1 = nose left
    assert plane.actuators(pitch_up_yaw_right).tolist() == pytest.approx([0.0, -0.5, -0.3, 0.7])
    with pytest.raises(ValueError, match="airframe 7: actuator 'motor1' needs channels 0..15"):
        _parse(
            {
                7: {
                    "name": "x",
                    "vehicle_type": "multicopter",
                    "model": "m",
                    "actuators": {"motor1": {"channels": {16: 1.0}}},
                }
            },
            "<t>",
        )


def test_fields_updated_bits_are_pymavlinks_and_grouped_as_px4_reads_them():
    assert SensorSource.ACCEL == mav.HIL_SENSOR_UPDATED_XACC | mav.HIL_SENSOR_UPDATED_YACC | mav.HIL_SENSOR_UPDATED_ZACC
    assert SensorSource.GYRO == (
        mav.HIL_SENSOR_UPDATED_XGYRO | mav.HIL_SENSOR_UPDATED_YGYRO | mav.HIL_SENSOR_UPDATED_ZGYRO
    )
    assert SensorSource.MAG == mav.HIL_SENSOR_UPDATED_XMAG | mav.HIL_SENSOR_UPDATED_YMAG | mav.HIL_SENSOR_UPDATED_ZMAG
    assert (
        SensorSource.BARO
        == (
            mav.HIL_SENSOR_UPDATED_ABS_PRESSURE
            | mav.HIL_SENSOR_UPDATED_PRESSURE_ALT
            | mav.HIL_SENSOR_UPDATED_TEMPERATURE
        )
        == 0b1101000000000
    )  # PX4's SensorSource::BARO
    assert SensorSource.DIFF_PRESS == mav.HIL_SENSOR_UPDATED_DIFF_PRESSURE
    assert SensorSource.RESET == mav.HIL_SENSOR_UPDATED_RESET


# -- the protocol ----------------------------------------------------------------------
def test_handshake_the_node_is_held_until_px4_connects_and_the_peer_retries(closing):
    sims, peers = closing
    base = free_tcp_base(1)
    scenario = px4_scenario(px4_group(base, altitude_m=20.0, trim=False), builtin_group())
    waiting = Simulation(scenario)
    sims.append(waiting)
    before = waiting.latest.states.copy()
    for _ in range(5):
        waiting.step()
    # nobody connected: the PX4 node is held (not stepped: an untrimmed quadrotor would fall), the builtin flies
    assert np.array_equal(waiting.latest.states[0], before[0])
    assert not np.array_equal(waiting.latest.states[1], before[1])
    assert _px4_node(waiting).frames == 0 and _px4_node(waiting).link.phase is LinkPhase.LISTENING
    waiting.close()

    peer = Px4Peer(base, policy="constant", constant=(0.514,) * 4).start()  # nothing listens: PX4 retries
    peers.append(peer)
    time.sleep(0.05)
    assert peer.record.connect_attempts > 1
    sim = Simulation(scenario)
    sims.append(sim)
    _step_until_connected(sim)
    node = _px4_node(sim)
    deadline = time.monotonic() + 10
    while peer.record.counts["HIL_SENSOR"] < 5 and time.monotonic() < deadline:
        sim.step()
    rec = peer.record
    # the node's clock starts with PX4: its first HIL_SENSOR is one physics step (4 ms) after the connection
    assert rec.sensor_times_us[:3] == [4000, 8000, 12000]
    assert rec.sensor_fields[0] & SensorSource.RESET and not any(f & SensorSource.RESET for f in rec.sensor_fields[1:])
    assert node.link.state_interval_us == 5000 and node.link.heartbeats == 1
    assert node.link.phase is LinkPhase.LOCKSTEP and rec.answers == node.frames


def test_rates_times_and_field_bits(closing):
    base = free_tcp_base(1)
    sim, (peer,) = _run(closing, px4_scenario(px4_group(base)), [dict(policy="hover", target_alt_agl_m=0.0)])
    node = _px4_node(sim)
    _fly(sim, 250 * 4)  # four seconds of the node's clock
    rec = peer.record
    n = len(rec.sensor_times_us)
    assert n == node.frames == rec.answers
    assert np.diff(rec.sensor_times_us).tolist() == [4000] * (n - 1)  # one HIL_SENSOR per 250 Hz physics step
    fields = np.array(rec.sensor_fields, dtype=np.int64)
    for group in (SensorSource.ACCEL, SensorSource.GYRO, SensorSource.MAG, SensorSource.BARO):
        got = fields & int(group)
        assert set(np.unique(got).tolist()) <= {0, int(group)}, f"{group!r}: bits set partially"
    assert ((fields & SensorSource.ACCEL) == SensorSource.ACCEL).all()
    assert ((fields & SensorSource.GYRO) == SensorSource.GYRO).all()
    seconds = n / 250.0
    baro = int(((fields & SensorSource.BARO) == SensorSource.BARO).sum())
    mag = int(((fields & SensorSource.MAG) == SensorSource.MAG).sum())
    assert baro / seconds == pytest.approx(50, rel=0.05)  # the baro model's 50 Hz
    assert mag / seconds == pytest.approx(75, rel=0.1)  # the magnetometer's 75 Hz (on the 4 ms grid)
    assert not (fields & SensorSource.DIFF_PRESS).any()  # no airspeed sensor on a quadrotor
    # HIL_GPS at the GPS model's 5 Hz (less what its loss model drops), stamped with UTC
    gps = rec.counts["HIL_GPS"]
    assert 0.8 * 5 * seconds <= gps <= 5 * seconds + 1
    utc0_us = int(sim.scenario.start_time.timestamp() * 1e6)
    for t_gps, k in zip(rec.gps_times_usec, rec.gps_sensor_index):
        assert t_gps == utc0_us + rec.sensor_times_us[k]  # sent just before that HIL_SENSOR
    assert rec.last_gps.fix_type == 3 and rec.last_gps.satellites_visible > 0
    # HIL_STATE_QUATERNION at the 5000 µs PX4 asked for; SYSTEM_TIME once a second
    assert rec.counts["HIL_STATE_QUATERNION"] / seconds == pytest.approx(200, rel=0.02)
    assert rec.counts["SYSTEM_TIME"] == pytest.approx(seconds, abs=1)
    assert [boot_ms for _, boot_ms in rec.system_times[:3]] == [4, 1000, 2000]  # on the node's clock
    assert all(utc == utc0_us + boot_ms * 1000 for utc, boot_ms in rec.system_times)


def _px4_wing(base: int, altitude_m: float, **group) -> dict:
    """A PX4 plane (airframe 1030 on imfly_fw), spawned trimmed at cruise."""
    spec = {
        "name": "wing",
        "model": "imfly_fw",
        "camp": "blue",
        "altitude_m": altitude_m,
        "autopilot": "px4",
        "px4": {"tcp_port_base": base, "airframe": 1030, "stall_report_s": 0.2, "lost_timeout_s": 1.0},
    }
    spec.update(group)
    return spec


CRUISE_THROTTLE = (0.0, 0.0, 0.0, 0.0, 0.5)
"""Airframe 1030's channel 4 is its motor: half throttle, control surfaces centred."""


def test_a_flying_px4_wing_gets_a_differential_pressure_px4_turns_into_its_airspeed(closing):
    """PX4 reads HIL_SENSOR ``diff_pressure`` in hPa (×100 → differential_pressure_pa) only with bit 10 set, and
    computes the indicated airspeed as √(2 Δp / 1.225). For a plane at cruise that is ~17 m/s: a Pa-for-hPa slip
    (×100 or ÷100) would read 1.7 or 170 m/s, and missing bits none at all (PX4: "Airspeed selector module down")."""
    base = free_tcp_base(1)
    sim, (peer,) = _run(
        closing, px4_scenario(_px4_wing(base, 80.0)), [dict(policy="constant", constant=CRUISE_THROTTLE)]
    )
    _fly(sim, 250 * 2)
    rec = peer.record
    fields = np.array(rec.sensor_fields, dtype=np.int64)
    seconds = len(fields) / 250.0
    fresh = int(((fields & SensorSource.DIFF_PRESS) == SensorSource.DIFF_PRESS).sum())
    assert fresh / seconds == pytest.approx(50, rel=0.05)  # the airspeed model's 50 Hz
    assert len(rec.diff_pressures_pa) == fresh
    state_t_us, state_tas = np.array(rec.true_airspeeds_mps).T  # truth at 200 Hz (PX4's 5000 µs interval)
    errors = []
    for t_us, dp_pa in rec.diff_pressures_pa:
        ias_mps = math.sqrt(2.0 * max(dp_pa, 0.0) / 1.225)  # PX4's calc_IAS at sea-level density
        tas_mps = float(np.interp(t_us, state_t_us, state_tas))
        assert 12.0 < tas_mps < 25.0  # flying: the test has something to read
        errors.append(ias_mps - tas_mps)
    # near sea level IAS ≈ TAS; the model adds ~1.5 Pa noise and a ~1 Pa offset (≈ 0.1 m/s at 17 m/s)
    assert max(abs(e) for e in errors) < 1.0, max(errors, key=abs)


def test_a_rangefinder_reaches_px4_as_distance_sensor_in_its_units(closing):
    """A group with ``sensors.rangefinder`` sends DISTANCE_SENSOR at the model's rate, in cm, facing down
    (PITCH_270), as PX4's simulator_mavlink publishes distance_sensor (EKF2's dist_bottom, which a PX4 fixed
    wing's mission landing waits for); out of range goes past max_distance with signal quality "invalid"."""
    base = free_tcp_base(2)
    rangefinder = {"rangefinder": {"enabled": True, "max_range_m": 40.0, "noise_m": 0.02}}
    low = _px4_wing(base, 20.0, name="low", sensors=rangefinder)
    high = _px4_wing(base, 120.0, name="high", sensors=rangefinder, layout={"type": "line", "center": {"north_m": 500}})
    high["px4"] = dict(high["px4"], tcp_port_base=base)
    scenario = px4_scenario(low, high)
    kw = dict(policy="constant", constant=CRUISE_THROTTLE)
    sim, (peer_low, peer_high) = _run(closing, scenario, [kw, kw])
    _fly(sim, 250 * 2, row=0)
    _fly(sim, 250 * 2, row=1)
    for peer in (peer_low, peer_high):
        msgs = [m for _, m in peer.record.distances]
        seconds = len(peer.record.sensor_times_us) / 250.0
        assert len(msgs) / seconds == pytest.approx(50, rel=0.05)  # the rangefinder model's 50 Hz
        for m in msgs:
            assert (m.min_distance, m.max_distance) == (0, 4000)
            assert m.orientation == mav.MAV_SENSOR_ROTATION_PITCH_270 and m.type == mav.MAV_DISTANCE_SENSOR_LASER
            assert m.covariance == 4  # (2 cm)² in cm²
    assert all(m.signal_quality == 0 for _, m in peer_low.record.distances)  # valid (quality not modelled)
    # the truth: spawned 20 m above the ground (the peer's first HIL_STATE_QUATERNION), then level flight
    trace = np.array(
        [
            (t_us / 1000.0, 2000.0 + (alt_mm - peer_low.ground_alt_mm) / 10.0)
            for t_us, alt_mm, _, _ in peer_low.record.state_trace
        ]
    )
    misses_cm = [
        m.current_distance - np.interp(t_ms, trace[:, 0], trace[:, 1]) for t_ms, m in peer_low.record.distances
    ]
    assert max(abs(e) for e in misses_cm) < 50.0, max(misses_cm, key=abs)  # 2 cm noise; a unit slip is ×100
    # 120 m is out of the 40 m range: no reading, sent as invalid past max_distance (PX4 does not fuse it)
    assert {(m.current_distance, m.signal_quality) for _, m in peer_high.record.distances} == {(4001, 1)}
    # and a group without a rangefinder sends none
    assert not _without_rangefinder_distances(closing)


def _without_rangefinder_distances(closing) -> list:
    base = free_tcp_base(1)
    sim, (peer,) = _run(
        closing, px4_scenario(_px4_wing(base, 20.0)), [dict(policy="constant", constant=CRUISE_THROTTLE)]
    )
    _fly(sim, 250)
    assert peer.record.counts["HIL_SENSOR"] >= 250
    return peer.record.distances


def test_lockstep_advances_only_on_answers_and_a_stalled_px4_is_lost_while_builtin_nodes_fly_on(closing, caplog):
    base = free_tcp_base(1)
    scenario = px4_scenario(px4_group(base, stall_report_s=0.1, lost_timeout_s=0.5), builtin_group())
    sim, (peer,) = _run(closing, scenario, [dict(policy="constant", constant=(0.514,) * 4, stall_after=40)])
    node = _px4_node(sim)
    with caplog.at_level(logging.WARNING, logger="imflysim.px4sim"):
        for _ in range(1000):
            if sim.latest.status[0] != NodeStatus.ACTIVE:
                break
            sim.step()
    # 40 answered HIL_SENSOR, the 41st never answered: the node took exactly 41 steps
    assert peer.record.answers == 40 and len(peer.record.sensor_times_us) == 41 and node.frames == 41
    assert sim.latest.status[0] == NodeStatus.LOST
    assert "PX4 lost: no HIL_ACTUATOR_CONTROLS for 0.5 s" in sim.latest.crash_reasons[0]
    text = caplog.text
    assert f"PX4 node px (TCP {base}): no answer to HIL_SENSOR at t = 0.164 s" in text
    assert f"PX4 node px (TCP {base}): lost: no HIL_ACTUATOR_CONTROLS for 0.5 s" in text
    frozen = sim.latest.states[0].copy()
    t0, builtin_before = sim.time_s, sim.latest.states[1].copy()
    for _ in range(10):
        sim.step()
    assert sim.time_s > t0
    assert np.array_equal(sim.latest.states[0], frozen)  # the lost node is frozen
    assert not np.array_equal(sim.latest.states[1], builtin_before)  # the builtin node flies on


def test_hover_thrust_from_the_peer_flies_the_quadrotor_and_runs_are_bit_identical(closing):
    def fly():
        base = free_tcp_base(1)
        sim, (peer,) = _run(
            closing, px4_scenario(px4_group(base, altitude_m=5.0)), [dict(policy="hover", target_alt_agl_m=5.0)]
        )
        node = _px4_node(sim)
        _fly(sim, 250 * 12)
        snap = sim.latest
        assert snap.status[0] == NodeStatus.ACTIVE and peer.record.answers == node.frames
        return snap.states[0][ALT], peer.record.state_trace[: 200 * 10]  # the first 10 s of truth at 200 Hz

    (alt_a, trace_a), (_, trace_b) = fly(), fly()
    # real JSBSim physics held up by the peer's motor commands: from 5 m it climbed the peer's 5 m and stays
    assert alt_a == pytest.approx(10.0, abs=1.0)
    assert max(t[1] for t in trace_a) - trace_a[0][1] < 10_000
    # a peer whose answers depend only on what it received: the same trajectory, bit for bit, by the node's clock
    assert len(trace_a) == len(trace_b) == 2000 and trace_a == trace_b


def test_bad_packets_are_refused_with_a_log_and_change_nothing(closing, caplog):
    base = free_tcp_base(1)
    sim, (peer,) = _run(
        closing, px4_scenario(px4_group(base)), [dict(policy="constant", constant=(0.6,) * 4, bad_answer_at=30)]
    )
    node = _px4_node(sim)
    with caplog.at_level(logging.WARNING, logger="imflysim.px4sim"):
        _fly(sim, 31)
        # garbage on the wire: a MAVLink 2 header whose checksum is wrong
        peer.sock.sendall(b"\xfd\x09\x00\x00\x07\x01\x01\x00\x00\x00" + b"\x55" * 11)
        _fly(sim, 90)
    assert node.link.refused >= 2
    assert "refused HIL_ACTUATOR_CONTROLS with controls outside -1..1" in caplog.text
    assert "refused a packet that does not decode" in caplog.text and "PX4 node px" in caplog.text
    assert node.link.phase is LinkPhase.LOCKSTEP and sim.latest.status[0] == NodeStatus.ACTIVE
    # the motors still hold the last good command (0.6), not NaN nor 5.0 clipped to 1
    assert [node.fdm[f"fcs/motor-cmd-norm[{k}]"] for k in range(4)] == pytest.approx([0.6] * 4)


def test_a_px4_without_its_lockstep_flag_runs_free(closing):
    base = free_tcp_base(1)
    sim, (peer,) = _run(
        closing, px4_scenario(px4_group(base)), [dict(policy="constant", constant=(0.2,) * 4, lockstep=False)]
    )
    node = _px4_node(sim)
    deadline = time.monotonic() + 10
    while node.link.phase is LinkPhase.STARTING and time.monotonic() < deadline:
        sim.step()
    assert node.link.phase is LinkPhase.FREE_RUNNING


def test_port_in_use_is_a_clear_error():
    base = free_tcp_base(1)
    blocker = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    blocker.bind(("127.0.0.1", base))
    blocker.listen(1)
    sim = Simulation(px4_scenario(px4_group(base)))
    try:
        with pytest.raises(OSError, match=f"PX4 node px: cannot listen on TCP 127.0.0.1:{base}"):
            sim.step()
    finally:
        sim.close()
        blocker.close()


def test_hitl_over_a_serial_port_with_a_pseudo_terminal_pair(closing):
    """HITL: the same messages over a serial port (pyserial on a pty's slave; the peer on its master side, answering
    as a flight controller does: without the lockstep flag)."""
    import os
    import tty

    sims, peers = closing
    master, slave = os.openpty()
    tty.setraw(slave)
    device = os.ttyname(slave)
    group = dict(px4_group(0, name="fc"), link="hil")
    group["px4"] = {"serial_port": device, "serial_baud": 921600, "stall_report_s": 0.5, "lost_timeout_s": 5.0}
    try:
        sim = Simulation(px4_scenario(group))
        sims.append(sim)
        sim.step()  # opens the port (pyserial drops what waited before)
        peer = Px4Peer(0, policy="constant", constant=(0.55,) * 4, lockstep=False).start_on_fd(master)
        peers.append(peer)
        node = _px4_node(sim)
        _fly(sim, 100)
        assert sim.nodes[0].link == "hil" and node.link.where == f"serial {device}"
        assert node.link.phase is LinkPhase.FREE_RUNNING
        rec = peer.record
        assert rec.counts["HIL_SENSOR"] > 50 and rec.counts["HIL_STATE_QUATERNION"] > 0
        assert np.diff(rec.sensor_times_us).tolist() == [4000] * (len(rec.sensor_times_us) - 1)
        assert node.link.answers > 0 and node.link.refused == 0
        assert [node.fdm[f"fcs/motor-cmd-norm[{k}]"] for k in range(4)] == pytest.approx([0.55] * 4)
    finally:
        for s in sims:
            s.close()
        os.close(master)
        os.close(slave)


def test_hitl_settings_are_checked():
    def problems(group: dict) -> list:
        with pytest.raises(ScenarioError) as err:
            validate_scenario(scenario_dict(groups=[group]), "<t>")
        return err.value.problems

    base = free_tcp_base(1)
    assert "link 'hil' needs autopilot: px4 with px4.serial_port" in problems(dict(builtin_group(), link="hil"))[0][1]
    assert "set link: hil" in problems(px4_group(base, serial_port="/dev/ttyACM0"))[0][1]
    many = dict(px4_group(base, count=2, serial_port="/dev/ttyACM0"), link="hil")
    assert "one flight controller; this group has count 2" in problems(many)[0][1]
    both = dict(px4_group(base, serial_port="/dev/ttyACM0", build_dir="/tmp"), link="hil")
    assert "exclude each other" in problems(both)[0][1]


def test_a_px4_quadrotor_waits_disarmed_on_the_ground_at_250_hz(closing):
    """PX4 boots and waits on the ground. The quadrotor spawns standing on its legs (CG 0.15 m up), not buried
    in the ground: buried, the gear sprang it 0.4 m up and it came down beyond its descent limit (a crash)."""
    base = free_tcp_base(1)
    sim, (peer,) = _run(closing, px4_scenario(px4_group(base, altitude_m=0.0)), [dict(policy="disarmed")])
    node = _px4_node(sim)
    alts = []
    while node.frames < 250 * 3 and sim.latest.status[0] == NodeStatus.ACTIVE:
        alts.append(sim.step().states[0][ALT])
    assert sim.latest.status[0] == NodeStatus.ACTIVE and sim.latest.crash_reasons == {}
    assert max(alts) == pytest.approx(0.15, abs=0.01) and min(alts) > 0.1
    assert peer.record.answers == node.frames and not node.link.latest.armed


def test_rc_channels_go_to_px4_at_their_rate_and_move_on_command(closing):
    """PX4's simulator_mavlink reads RC from RC_CHANNELS (handle_message_rc_channels → input_rc): a group's
    transmitter is sent at its rate on the node's clock, and SetRcChannels moves it from the next frame."""
    from imflysim.sim.boundary import SetRcChannels

    base = free_tcp_base(1)
    rc = {"channels": [1500, 1500, 1000, 1500, 1100], "rate_hz": 50, "rssi": 200}
    scenario = px4_scenario(px4_group(base, rc=rc), builtin_group())
    sim, (peer,) = _run(closing, scenario, [dict(policy="hover", target_alt_agl_m=0.0)])
    _fly(sim, 250 * 2)
    got = list(peer.record.rc)
    assert len(got) == pytest.approx(2 * 50, abs=2)  # 50 Hz of the node's 2 s
    assert {channels for _, channels, _ in got} == {(1500, 1500, 1000, 1500, 1100)}
    assert {rssi for *_, rssi in got} == {200}
    times_ms = [t for t, _, _ in got]
    assert times_ms[:3] == [4, 20, 40] and np.diff(times_ms[1:]).tolist() == [20] * (len(got) - 2)  # node's clock
    moved = (1600, 1450, 1300, 1500, 1900)
    assert sim.command(0, SetRcChannels(moved)).ok
    _fly(sim, 250 * 3)
    assert peer.record.rc[-1][1] == moved
    # refused, and nothing changes: another channel count, a node PX4 does not fly, pulses out of range
    refused = sim.command(0, SetRcChannels((1500, 1500)))
    assert not refused.ok and "5 channels" in refused.reason
    builtin = sim.command(1, SetRcChannels(moved))
    assert not builtin.ok and "not flown by PX4" in builtin.reason
    with pytest.raises(ValueError, match=r"channel 2: 2500"):
        SetRcChannels((1500, 2500))
    _fly(sim, 250 * 3 + 50)
    assert peer.record.rc[-1][1] == moved


def test_rc_block_and_route_refuse_bad_input_with_where_and_what(closing, api_settings):
    from fastapi.testclient import TestClient

    from imflysim.api import create_app
    from imflysim.runtime import Runtime

    base = free_tcp_base(1)
    with pytest.raises(ScenarioError) as err:
        validate_scenario(scenario_dict(groups=[px4_group(base, rc={"channels": [1500, 3000]})]), "<t>")
    path, message = err.value.problems[0]
    assert path.startswith("groups[0].px4.rc.channels") and "channel 2: 3000" in message

    rc = {"channels": [1500, 1500, 1000, 1500]}
    data = scenario_dict(groups=[px4_group(base, rc=rc), builtin_group()])
    path = api_settings.scenarios_dir / "rc.yaml"
    import yaml

    path.write_text(yaml.safe_dump(data))
    settings = api_settings.model_copy(update={"scenario": path, "mavlink": False})
    runtime = Runtime(settings, speed=None)
    try:
        with TestClient(create_app(settings, runtime)) as client:
            px4_id, builtin_id = (n["node_id"] for n in client.get("/api/nodes").json())
            ok = client.put(f"/api/nodes/{px4_id}/rc", json={"channels": [1500, 1600, 1200, 1500]})
            assert ok.status_code == 200 and ok.json() == {"node_id": px4_id, "channels": [1500, 1600, 1200, 1500]}
            bad = client.put(f"/api/nodes/{px4_id}/rc", json={"channels": [1500, 99]})
            assert bad.status_code == 422 and "channels" in str(bad.json())
            wrong_count = client.put(f"/api/nodes/{px4_id}/rc", json={"channels": [1500]})
            assert wrong_count.status_code == 400 and "4 channels" in wrong_count.json()["detail"]
            builtin = client.put(f"/api/nodes/{builtin_id}/rc", json={"channels": [1500] * 4})
            assert builtin.status_code == 400 and "not flown by PX4" in builtin.json()["detail"]
            assert client.put("/api/nodes/nope/rc", json={"channels": [1500]}).status_code == 404
    finally:
        runtime.close()


def test_a_node_says_which_autopilot_flies_it_and_a_run_manifest_keeps_it():
    import json

    from imflysim.recording.run import _node_from_json, _node_json
    from imflysim.schema.px4 import AutopilotKind

    base = free_tcp_base(1)
    scenario = px4_scenario(px4_group(base), builtin_group(), dict(builtin_group(name="glider"), autopilot="none"))
    sim = Simulation(scenario)
    try:
        infos = sim.nodes
    finally:
        sim.close()
    assert [i.autopilot for i in infos] == [AutopilotKind.PX4, AutopilotKind.BUILTIN, AutopilotKind.NONE]
    for info in infos:  # a recording's manifest: JSON and back
        assert _node_from_json(json.loads(json.dumps(_node_json(info)))) == info
    older = {k: v for k, v in _node_json(infos[0]).items() if k != "autopilot"}  # recorded before the field
    assert _node_from_json(older).autopilot is AutopilotKind.BUILTIN
    with pytest.raises(ValueError, match="ardupilot"):
        _node_from_json(dict(_node_json(infos[0]), autopilot="ardupilot"))  # Manifest.from_json: damaged manifest
