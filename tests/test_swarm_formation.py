"""Formations: shapes, slot assignment, the state beacon, and the control laws in closed loop on kinematic models.

The closed loops (``swarm_helpers.fly_formation``) run the real ``OnboardRunner`` and
``FormationFollower`` against point-mass multirotors and kinematic fixed wings in gusts,
over a lossy, delayed link, with the leader flying a racetrack (turns included). Phase B
flies the same laws on JSBSim nodes.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from imflysim.autopilot.interface import FlightMode
from imflysim.schema.swarm import FormationShape
from imflysim.swarm.algorithm import VehicleKind
from imflysim.swarm.assignment import assign_slots, min_cost_assignment
from imflysim.swarm.beacon import BASE_SIZE, FULL_SIZE, BeaconError, ReferenceEstimate, StateBeacon, decode, encode
from imflysim.swarm.formation import FormationEvent, FormationNotice, predict
from imflysim.swarm.metrics import FormationMetrics, rms, slot_errors_m
from imflysim.swarm.observation import Resume
from imflysim.swarm.shapes import shape_slots, slots_to_ned
from swarm_helpers import OperatorMode, fly_formation

MR, FW = VehicleKind.MULTIROTOR, VehicleKind.FIXED_WING


# -- shapes
def test_the_14_node_diamond_has_rows_1_2_3_4_3_1_on_a_45_degree_lattice():
    s = shape_slots("diamond", 14, 10.0)
    rows = [int((s.rank == r).sum()) for r in range(s.rank.max() + 1)]
    assert rows == [1, 2, 3, 4, 3, 1]
    assert np.allclose(s.frd_m[0], 0.0)
    d = np.linalg.norm(s.frd_m[:, None, :] - s.frd_m[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    assert d.min() == pytest.approx(10.0)  # neighbours along the diagonals are `spacing` apart
    assert np.allclose(s.frd_m[:13, 1].mean(), 0.0, atol=1e-9)  # the full rows: symmetric about the leader's track


@pytest.mark.parametrize("shape", [s for s in FormationShape if s is not FormationShape.USER])
@pytest.mark.parametrize("count", [2, 5, 14])
def test_every_shape_puts_the_leader_at_the_origin_and_nobody_closer_than_the_spacing(shape, count):
    s = shape_slots(shape, count, 20.0, vertical_separation_m=3.0)
    assert len(s) == count and np.allclose(s.frd_m[0], 0.0) and s.rank[0] == 0
    d = np.linalg.norm(s.frd_m[:, None, :2] - s.frd_m[None, :, :2], axis=2)
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 20.0 * math.sqrt(2) / 2 - 1e-9
    # every rank behind steps 3 m up (down is negative)
    assert np.allclose(s.frd_m[:, 2], -3.0 * s.rank)


def test_echelons_mirror_each_other_and_step_back_at_45_degrees():
    right = shape_slots("echelon_right", 4, 10.0).frd_m
    left = shape_slots("echelon_left", 4, 10.0).frd_m
    assert np.allclose(right[:, 1], -left[:, 1]) and np.allclose(right[:, 0], left[:, 0])
    step = right[1] - right[0]
    assert step[0] < 0 < step[1] and math.hypot(step[0], step[1]) == pytest.approx(10.0)
    assert math.degrees(math.atan2(step[1], -step[0])) == pytest.approx(45.0)


def test_slots_turn_with_the_heading():
    frd = np.array([[0.0, 0.0, 0.0], [-10.0, 5.0, -1.0]])
    east = slots_to_ned(frd, math.pi / 2)  # heading east: forward is east, right is south
    assert np.allclose(east[1], [-5.0, -10.0, -1.0])


def test_user_slots_and_bad_shapes_are_refused_with_a_reason():
    s = shape_slots("user", 3, 10.0, user_frd_m=[(0, 0, 0), (-5, 5, -1), (-5, -5, -1)])
    assert np.allclose(s.frd_m[1], [-5, 5, -1])
    with pytest.raises(ValueError, match="needs 3 slots, 2 given"):
        shape_slots("user", 3, 10.0, user_frd_m=[(0, 0, 0), (1, 1, 1)])
    with pytest.raises(ValueError, match="spacing_m must be positive"):
        shape_slots("diamond", 3, 0.0)
    with pytest.raises(ValueError):
        shape_slots("triangle", 3, 10.0)


# -- assignment
def test_min_cost_assignment_is_optimal_against_brute_force():
    rng = np.random.default_rng(4)
    for n in range(1, 7):
        for _ in range(5):
            cost = rng.uniform(0, 10, (n, n))
            col = min_cost_assignment(cost)
            best = min(sum(cost[i, p[i]] for i in range(n)) for p in itertools.permutations(range(n)))
            assert sorted(col) == list(range(n))
            assert cost[np.arange(n), col].sum() == pytest.approx(best)


def test_a_shape_change_keeps_the_leader_and_every_member_computes_the_same_assignment():
    old = shape_slots("diamond", 14, 10.0).frd_m
    new = shape_slots("echelon_right", 14, 10.0).frd_m
    a, b = assign_slots(old, new), assign_slots(old.copy(), new.copy())
    assert a[0] == 0 and sorted(a) == list(range(14)) and np.array_equal(a, b)
    moved = np.linalg.norm(old - new[a], axis=1) ** 2
    assert moved.sum() <= (np.linalg.norm(old - new, axis=1) ** 2).sum() + 1e-9  # no worse than slot k → slot k


# -- beacon
def test_a_beacon_round_trips_within_its_quantisation_and_is_small():
    ref = ReferenceEstimate((100.0, -20.0, -50.0), (5.0, 1.0, -0.5), 0.3, 0.05, 12.3, 12.1)
    b = StateBeacon(12.3, (1234.5, -6789.25, -120.0), (17.2, -3.05, 0.4), -2.9, -0.12, False, True, ref)
    raw = encode(b)
    assert len(raw) == FULL_SIZE == 52 and len(encode(StateBeacon(1.0, (0, 0, 0), (0, 0, 0), 0.0))) == BASE_SIZE == 28
    got = decode(raw)
    assert got.time_s == pytest.approx(12.3, abs=5e-4)
    assert np.allclose(got.position_ned_m, b.position_ned_m, atol=1e-3)
    assert np.allclose(got.velocity_ned_mps, b.velocity_ned_mps, atol=5e-3)
    assert got.heading_rad == pytest.approx(-2.9, abs=5e-5) and got.turn_rate_radps == pytest.approx(-0.12, abs=5e-5)
    assert got.holding and not got.leader
    assert got.reference.info_time_s == pytest.approx(12.1, abs=1e-3)
    assert np.allclose(got.reference.position_ned_m, ref.position_ned_m, atol=1e-3)


def test_bad_beacons_are_refused_saying_what_is_wrong():
    raw = encode(StateBeacon(1.0, (0, 0, 0), (0, 0, 0), 0.0))
    with pytest.raises(BeaconError, match="28 or 52 bytes, not 27"):
        decode(raw[:-1])
    with pytest.raises(BeaconError, match="not a beacon"):
        decode(b"\x00" + raw[1:])
    with pytest.raises(BeaconError, match="finite"):
        encode(StateBeacon(1.0, (math.nan, 0, 0), (0, 0, 0), 0.0))
    with pytest.raises(BeaconError, match="velocity"):
        encode(StateBeacon(1.0, (0, 0, 0), (400.0, 0, 0), 0.0))


def test_prediction_follows_a_circle():
    w, v = 0.1, 10.0
    ref = ReferenceEstimate((0.0, 0.0, -50.0), (v, 0.0, 0.0), 0.0, w, 0.0, 0.0)
    later = predict(ref, math.pi / w)  # half a circle of radius v/w, turning right (clockwise from above)
    assert np.allclose(later.position_ned_m, (0.0, 2 * v / w, -50.0), atol=1e-9)
    assert np.allclose(later.velocity_ned_mps, (-v, 0.0, 0.0), atol=1e-9)


# -- metrics
def test_slot_errors_are_measured_from_the_leaders_true_place_and_heading():
    slots = shape_slots("column", 3, 10.0).frd_m
    pos = np.array([[0.0, 0.0, -30.0], [0.0, -10.0, -30.0], [0.0, -17.0, -29.0]])  # flying east
    e = slot_errors_m(pos, 0, (0.0, 5.0, 0.0), 0.0, np.array([1, 2]), slots[1:])
    assert np.allclose(e, [0.0, math.sqrt(9 + 1)])
    m = FormationMetrics(["b", "c"])
    m.record(0.0, np.array([10.0, 10.0]))
    m.record(1.0, e)
    m.record(2.0, np.array([math.nan, 1.0]))  # b is out: its NaN is left out of the RMS
    s = m.summary(after_s=1.0)
    assert s.samples == 2 and s.rms_m == pytest.approx(rms(np.array([0.0, math.sqrt(10), 1.0])))
    assert s.per_follower_rms_m["b"] == pytest.approx(0.0)


# -- closed loop (kinematic models)
def test_a_small_multirotor_diamond_forms_from_scattered_starts():
    run = fly_formation(MR, count=6, duration_s=40.0, start_error_m=10.0)
    assert run.rms_m[0] > 5.0  # it starts out of shape...
    assert run.rms_after(20.0) < 1.0  # ...and forms
    assert all(v.mode is FlightMode.OFFBOARD for n, v in run.vehicles.items() if n != "f-1")
    assert not [e for e in run.events if type(e).__name__ == "OnboardFault"]


@pytest.mark.slow
@pytest.mark.parametrize("control", ["leader_follower", "consensus"])
def test_14_multirotors_hold_the_diamond_and_tolerate_20_percent_loss(control):
    ideal = fly_formation(MR, control=control, duration_s=60.0)
    lossy = fly_formation(MR, control=control, duration_s=60.0, loss=0.2, latency_s=0.1)
    assert lossy.link.lost > 0.15 * lossy.link.sent  # the loss is real
    ideal_rms, lossy_rms = ideal.rms_after(25.0), lossy.rms_after(25.0)
    print(f"multirotor {control}: RMS slot error {ideal_rms:.2f} m ideal, {lossy_rms:.2f} m at 20 % loss")
    assert ideal_rms < 2.0
    assert lossy_rms < 2 * 2.0
    assert ideal.metrics.summary(25.0).max_rms_m < 2.0  # through the racetrack's turns too


@pytest.mark.slow
@pytest.mark.parametrize("control", ["leader_follower", "consensus"])
def test_14_fixed_wings_hold_the_diamond_within_their_limits_and_tolerate_20_percent_loss(control):
    ideal = fly_formation(FW, control=control, duration_s=110.0, spacing_m=20.0, wind=(3.0, -2.0, 0.0))
    lossy = fly_formation(
        FW, control=control, duration_s=110.0, spacing_m=20.0, wind=(3.0, -2.0, 0.0), loss=0.2, latency_s=0.1
    )
    assert lossy.link.lost > 0.15 * lossy.link.sent
    ideal_rms, lossy_rms = ideal.rms_after(50.0), lossy.rms_after(50.0)
    print(f"fixed wing {control}: RMS slot error {ideal_rms:.2f} m ideal, {lossy_rms:.2f} m at 20 % loss")
    assert ideal_rms < 10.0
    assert lossy_rms < 2 * 10.0
    for run in (ideal, lossy):  # the laws asked only for what a fixed wing can fly
        for runner in run.runners.values():
            assert runner.state.value == "running"
        for node, v in run.vehicles.items():
            if node != "f-1":
                assert 13.0 <= v.V <= 25.0


@pytest.mark.slow
def test_the_diamond_changes_to_the_diagonal_at_a_set_time_and_converges_again():
    run = fly_formation(MR, duration_s=70.0, changes=[{"at_s": 30.0, "shape": "echelon_right"}])
    before = run.metrics.summary(20.0)
    t = np.array(run.times_s)
    r = np.array(run.rms_m)
    assert r[(t > 20) & (t < 30)].max() < 2.0  # diamond held
    assert r[(t >= 30.0) & (t < 32.0)].max() > 5.0  # the new slots are far from the old ones
    assert r[t > 60.0].max() < 2.0  # diagonal held
    assert before.samples > 0
    changed = [
        e
        for e in run.events
        if isinstance(getattr(e, "notice", None), FormationNotice) and e.notice.event is FormationEvent.SHAPE_CHANGED
    ]
    assert len(changed) == 14 and {e.time_s for e in changed} == {30.0}
    # the followers picked the same slots as the coordinator's assignment
    for node, runner in run.runners.items():
        assert runner.instance.slot == run.slot_of[node]


def test_a_follower_that_loses_its_leader_holds_reports_it_and_rejoins_when_the_link_returns():
    def reach(sender, receiver, t):  # the leader's beacons stop reaching f-3 between 10 s and 20 s
        return not (sender == "f-1" and receiver == "f-3" and 10.0 <= t < 20.0)

    run = fly_formation(MR, count=4, duration_s=45.0, reach=reach, lost_leader_timeout_s=2.0)
    notices = [
        (e.node_id, e.time_s, e.notice.event)
        for e in run.events
        if isinstance(getattr(e, "notice", None), FormationNotice)
    ]
    lost = [n for n in notices if n[2] is FormationEvent.LEADER_LOST]
    back = [n for n in notices if n[2] is FormationEvent.REJOINED]
    assert [n[0] for n in lost] == ["f-3"] and 12.0 <= lost[0][1] <= 12.3  # 2 s after the last beacon
    assert [n[0] for n in back] == ["f-3"] and 20.0 <= back[0][1] <= 20.3
    modes = run.vehicles["f-3"].mode_log
    assert FlightMode.HOLD in [m for t, m in modes if 12.0 <= t <= 12.3]
    assert run.vehicles["f-3"].mode is FlightMode.OFFBOARD and run.rms_after(40.0) < 1.0
    # the others never noticed
    assert all(v.mode_log == run.vehicles["f-2"].mode_log for n, v in run.vehicles.items() if n in ("f-4",))


def test_consensus_keeps_a_follower_in_formation_when_only_its_neighbours_hear_the_leader():
    def reach(sender, receiver, t):  # f-3 never hears the leader directly
        return not (sender == "f-1" and receiver == "f-3")

    lf = fly_formation(MR, count=5, duration_s=40.0, reach=reach, control="leader_follower")
    cons = fly_formation(MR, count=5, duration_s=40.0, reach=reach, control="consensus")
    assert lf.vehicles["f-3"].mode is FlightMode.HOLD  # leader-follower: f-3 has no reference
    assert cons.vehicles["f-3"].mode is FlightMode.OFFBOARD
    assert cons.rms_after(20.0) < 1.5


def test_an_operator_takes_a_follower_out_of_offboard_and_a_resume_command_rejoins_it():
    run = fly_formation(
        MR, count=3, duration_s=40.0, commands=[(10.0, OperatorMode("f-2", FlightMode.HOLD)), (16.0, Resume())]
    )
    modes = run.vehicles["f-2"].mode_log
    # the follower leaves the operator's choice alone until told to resume
    assert [m for t, m in modes if 10.0 <= t < 16.0] == [FlightMode.HOLD]
    assert [m for t, m in modes if t >= 16.0][:1] == [FlightMode.OFFBOARD]
    t = np.array(run.times_s)
    r = np.array(run.rms_m)
    assert r[(t > 14.0) & (t < 16.0)].max() > 3.0  # f-2 hovered while the formation flew on
    assert run.rms_after(32.0) < 1.0
    resumed = [
        e
        for e in run.events
        if isinstance(getattr(e, "notice", None), FormationNotice) and e.notice.event is FormationEvent.REJOINED
    ]
    assert {e.node_id for e in resumed} == {"f-2"}


# -- the follower's own bookkeeping
def _follower(node="f-2", vehicle=MR, **formation):
    from imflysim.schema.swarm import FormationSpec
    from imflysim.swarm.algorithm import OnboardContext, load_algorithm, validate_config
    from imflysim.swarm.runner import OnboardRunner

    cls = load_algorithm("imflysim.swarm.examples.formation_follower:FormationFollower")
    spec = FormationSpec.model_validate({"shape": "diamond", "spacing_m": 10.0, **formation})
    ctx = OnboardContext(
        node, "f", "red", vehicle, ("f-1", "f-2", "f-3", "f-4"), 10.0, 1, validate_config(cls, {}), formation=spec
    )
    return OnboardRunner(cls, ctx, timeout_s=5.0)


def _own(t):
    from imflysim.swarm.observation import OwnState

    return OwnState(t, (0.0, 0.0, -30.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), mode=FlightMode.OFFBOARD)


def test_a_scheduled_change_that_leaves_out_the_spacing_keeps_the_formations_spacing():
    r = _follower(changes=[{"at_s": 1.0, "shape": "column"}])
    for k in range(12):
        r.step(k * 0.1, _own(k * 0.1))
    f = r.instance
    assert f.shape is FormationShape.COLUMN and f.spacing_m == 10.0
    assert np.allclose(f.slots.frd_m, shape_slots("column", 4, 10.0).frd_m)


def test_a_formation_command_that_cannot_be_made_changes_nothing_and_says_why():
    from imflysim.swarm.observation import SetFormation
    from imflysim.swarm.runner import RunnerState

    r = _follower()
    r.step(0.0, _own(0.0))
    before = r.instance.slots.frd_m.copy()
    r.command(SetFormation(shape="hexagon"))
    r.command(SetFormation(shape="user"))  # user slots missing
    out = r.step(0.1, _own(0.1))
    refused = [e.notice for e in out.events if isinstance(getattr(e, "notice", None), FormationNotice)]
    assert [n.event for n in refused] == [FormationEvent.CHANGE_REFUSED] * 2
    assert "hexagon" in refused[0].text and "needs 4 slots" in refused[1].text
    assert r.state is RunnerState.RUNNING and np.array_equal(r.instance.slots.frd_m, before)


def test_a_fixed_wing_follower_estimates_the_wind_it_flies_in():
    run = fly_formation(FW, count=3, duration_s=40.0, wind=(3.0, -2.0, 0.0), gust=0.0)
    for node in ("f-2", "f-3"):
        wn, we, _ = run.runners[node].instance.wind_ned_mps
        assert abs(wn - 3.0) < 0.2 and abs(we + 2.0) < 0.2


def test_a_formation_flight_is_the_same_bit_for_bit_when_flown_again():
    a = fly_formation(MR, count=5, duration_s=15.0, loss=0.2, control="consensus")
    b = fly_formation(MR, count=5, duration_s=15.0, loss=0.2, control="consensus")
    assert a.rms_m == b.rms_m and a.link.lost == b.link.lost > 0
    assert all(np.array_equal(a.vehicles[n].p, b.vehicles[n].p) for n in a.vehicles)


def test_a_fixed_wing_that_loses_its_leader_loiters_and_rejoins():
    def reach(sender, receiver, t):
        return not (sender == "f-1" and 15.0 <= t < 30.0)  # nobody hears the leader for 15 s

    run = fly_formation(FW, count=3, duration_s=150.0, reach=reach, lost_leader_timeout_s=3.0, spacing_m=20.0)
    for node in ("f-2", "f-3"):
        modes = run.vehicles[node].mode_log
        assert [m for t, m in modes if 17.8 <= t <= 18.3] == [FlightMode.HOLD]  # 3 s after the last beacon; loiter
        assert [m for t, m in modes if t >= 30.0][:1] == [FlightMode.OFFBOARD]
    t = np.array(run.times_s)
    r = np.array(run.rms_m)
    assert r[(t > 25.0) & (t < 30.0)].min() > 20.0  # the formation flew on without them
    # they catch up at the few m/s their airspeed limit leaves over the formation's speed (~6 m/s here)
    assert r[(t > 60.0) & (t < 61.0)].max() < r[(t > 40.0) & (t < 41.0)].min()
    assert run.rms_after(130.0) < 10.0  # back in their slots


def test_multirotors_fly_their_slots_through_velocity_setpoints_too():
    run = fly_formation(MR, count=6, duration_s=40.0, config={"multirotor_output": "velocity"})
    assert all(type(v.setpoint).__name__ == "VelocitySetpoint" for n, v in run.vehicles.items() if n != "f-1")
    assert run.rms_after(20.0) < 1.5


def test_a_formation_command_reshapes_in_flight_and_every_member_agrees_on_the_slots():
    from imflysim.swarm.observation import SetFormation

    run = fly_formation(MR, count=6, duration_s=50.0, commands=[(15.0, SetFormation(shape="line_abreast"))])
    t = np.array(run.times_s)
    r = np.array(run.rms_m)
    assert r[(t >= 15.0) & (t < 16.0)].max() > 5.0 and run.rms_after(35.0) < 1.0
    assert {n: rr.instance.slot for n, rr in run.runners.items()} == run.slot_of
    assert all(rr.instance.shape is FormationShape.LINE_ABREAST for rr in run.runners.values())


def test_fixed_wing_guidance_stays_within_the_airspeed_limits_and_never_asks_for_a_tighter_turn_than_it_can_fly():
    from imflysim.swarm.formation import FixedWingLimits, SlotTarget, fixed_wing_setpoint

    limits = FixedWingLimits()
    slot = SlotTarget((0.0, 0.0, -100.0), (18.0, 0.0, 0.0), 0.0)  # flying north at 18 m/s
    radius = limits.turn_radius_m(18.0)
    for north, east in [(-500.0, 0.0), (500.0, 0.0), (0.0, 300.0), (0.0, -300.0), (-40.0, 5.0)]:
        sp = fixed_wing_setpoint(slot, (north, east, -90.0), limits)
        assert limits.min_airspeed_mps <= sp.airspeed_mps <= limits.max_airspeed_mps
        assert sp.down_m == -100.0
        # the course offset is atan(cross / L) with L at least the turn radius
        cross = -east
        assert abs(sp.course_rad) <= math.atan2(abs(cross), radius) + 1e-12
    assert fixed_wing_setpoint(slot, (-500.0, 0.0, -100.0), limits).airspeed_mps == limits.max_airspeed_mps
    assert fixed_wing_setpoint(slot, (500.0, 0.0, -100.0), limits).airspeed_mps == limits.min_airspeed_mps


def test_a_follower_mid_flight_pickles_and_carries_on_identically():
    import pickle

    from imflysim.datalink.messages import Delivery

    r = _follower(control="consensus")
    beacon = encode(StateBeacon(0.0, (0.0, 0.0, -30.0), (5.0, 0.0, 0.0), 0.0, 0.02, leader=True))
    for k in range(5):
        r.deliver([Delivery("f-1", "f-2", beacon, 0.0, 0.01, -60.0, 30.0)])
        r.step(k * 0.1, _own(k * 0.1))
    copy = pickle.loads(pickle.dumps(r))
    a = [r.step(0.5 + k * 0.1, _own(0.5 + k * 0.1)) for k in range(10)]
    b = [copy.step(0.5 + k * 0.1, _own(0.5 + k * 0.1)) for k in range(10)]
    assert a == b and any(o.actions.setpoint is not None for o in a)


def test_a_consensus_follower_listens_to_its_nearest_slots_and_the_leader_only():
    r = _follower(node="f-4", control="consensus")
    cfg_k = r.instance.cfg.consensus_neighbours
    assert cfg_k == 6
    from imflysim.schema.swarm import FormationSpec
    from imflysim.swarm.algorithm import OnboardContext, load_algorithm, validate_config
    from imflysim.swarm.runner import OnboardRunner

    cls = load_algorithm("imflysim.swarm.examples.formation_follower:FormationFollower")
    ids = tuple(f"f-{k + 1}" for k in range(14))
    spec = FormationSpec.model_validate({"shape": "column", "spacing_m": 10.0, "control": "consensus"})
    ctx = OnboardContext(
        "f-8", "f", "red", MR, ids, 10.0, 1, validate_config(cls, {"consensus_neighbours": 2}), formation=spec
    )
    f = OnboardRunner(cls, ctx, timeout_s=5.0).instance
    assert f.listen_to == {"f-7", "f-9", "f-1"}  # its two neighbours in the column, and the leader
    lf = _follower(node="f-3").instance
    assert lf.listen_to == {"f-1"}


def test_consensus_over_a_neighbour_graph_keeps_the_tail_of_a_column_in_formation_without_the_leader():
    def reach(sender, receiver, t):  # the leader's beacons reach only the first three behind it
        return not (sender == "f-1" and receiver not in ("f-2", "f-3", "f-4"))

    run = fly_formation(
        MR,
        count=10,
        shape="column",
        duration_s=40.0,
        reach=reach,
        control="consensus",
        config={"consensus_neighbours": 2},
    )
    assert all(v.mode is FlightMode.OFFBOARD for n, v in run.vehicles.items() if n != "f-1")
    # 1.9 m measured (6.0 m when stale estimates were averaged in); the error grows down the chain, 0.4 → 3.7 m
    assert run.rms_after(25.0) < 2.5


# -- turning formations (a fixed wing's mission corner) ------------------------------------------------
def test_the_formation_heading_follows_the_leader_at_most_at_its_rate_limit():
    from imflysim.swarm.formation import FormationHeading

    rigid = FormationHeading()
    assert rigid.update(0.0, 0.3, 0.2) == 0.3 and rigid.rate_radps == 0.2
    assert rigid.update(0.1, -1.5, 0.35) == -1.5 and rigid.rate_radps == 0.35
    limited = FormationHeading(0.1)
    assert limited.update(0.0, 0.0) == 0.0
    headings = [limited.update(0.5 * k, -math.pi / 2, -0.35) for k in range(1, 40)]
    assert headings[:3] == pytest.approx([-0.05, -0.1, -0.15]) and limited.rate_radps == -0.1
    assert headings[-1] == -math.pi / 2  # caught up after π/2 ÷ 0.1 rad/s
    assert limited.update(20.0, -math.pi / 2 + 0.01, 0.02) == -math.pi / 2 + 0.01 and limited.rate_radps == 0.02
    assert limited.update(20.5, math.pi - 0.01) == pytest.approx(-math.pi / 2 - 0.04)  # the short way round


def test_no_slot_of_a_turning_fixed_wing_echelon_moves_about_its_leader_faster_than_the_rotation_speed():
    """A 90° corner (0.35 rad/s at 18 m/s): rigid slots swing the last of 14 (390 m out) at 136 m/s over the
    leader's speed; slots placed with the rate-limited heading move at most 3 m/s faster or slower."""
    from imflysim.swarm.formation import (
        FIXED_WING_ROTATION_SPEED_MPS,
        FormationHeading,
        rotation_rate_limit_radps,
        rotation_speed_of,
        slot_target,
    )

    slots = shape_slots(FormationShape.ECHELON_RIGHT, 14, 30.0).frd_m
    assert rotation_speed_of(None, fixed_wing=True) == FIXED_WING_ROTATION_SPEED_MPS == 3.0
    assert rotation_speed_of(None, fixed_wing=False) is None and rotation_speed_of(5.0, fixed_wing=False) == 5.0
    limit = rotation_rate_limit_radps(slots, 3.0)
    assert limit == pytest.approx(3.0 / 390.0)
    assert rotation_rate_limit_radps(slots, None) == math.inf
    heading = FormationHeading(limit)
    speed, rate = 18.0, 0.35
    for k in range(60):  # the leader turns 90° in 4.5 s, then flies on west
        t = 0.1 * k
        psi = max(-math.pi / 2, -rate * t)
        turning = psi > -math.pi / 2
        ref = ReferenceEstimate(
            (0.0, 0.0, -120.0),
            (speed * math.cos(psi), speed * math.sin(psi), 0.0),
            psi,
            -rate if turning else 0.0,
            t,
            t,
        )
        placed = heading.update(t, ref.heading_rad, ref.turn_rate_radps)
        for slot in slots:
            limited = slot_target(ref, slot, placed, heading.rate_radps)
            excess = math.hypot(*limited.velocity_ned_mps[:2]) - speed
            assert abs(excess) <= 3.0 + 1e-9
        if turning and k > 0:
            rigid = slot_target(ref, slots[-1])
            assert math.hypot(*rigid.velocity_ned_mps[:2]) - speed > 100.0
