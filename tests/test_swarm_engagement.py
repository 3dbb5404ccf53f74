"""Engagement adjudication: the weapon cone and range, the dwell, ammunition, Pk statistics, determinism, the result."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imflysim.schema.swarm import EngagementSpec
from imflysim.swarm.engagement import EngagementOver, Engagements, NodeOut, Shot

LEVEL = (1.0, 0.0, 0.0, 0.0)  # nose north


def yaw_quat(yaw_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))


def spec(**weapon) -> EngagementSpec:
    w = {"half_angle_deg": 10.0, "range_m": 150.0, "dwell_s": 2.0, "pk": 1.0, "ammunition": 4}
    w.update(weapon)
    return EngagementSpec.model_validate({"weapon": w, "unarmed_camps": ["blue"]})


def duel(engagement: Engagements, target_ned_m, duration_s: float, dt: float = 0.1, quats=None):
    """Red at the origin nose north, blue at ``target_ned_m``; returns the events."""
    pos = np.array([[0.0, 0.0, -50.0], target_ned_m])
    quat = np.array(quats if quats is not None else [LEVEL, LEVEL])
    events = []
    for k in range(round(duration_s / dt) + 1):
        events += engagement.step(k * dt, pos, quat)
    return events


def test_a_target_inside_the_cone_for_the_dwell_time_is_out():
    e = Engagements(spec(), ["red-1", "blue-1"], ["red", "blue"], seed=1)
    # 100 m ahead, 9.5° off the nose (the cone is 10°)
    off = math.radians(9.5)
    events = duel(e, (100 * math.cos(off), 100 * math.sin(off), -50.0), duration_s=3.0)
    shots = [x for x in events if isinstance(x, Shot)]
    assert len(shots) == 1 and shots[0].killed and shots[0].time_s == pytest.approx(2.0)
    assert shots[0].off_axis_deg == pytest.approx(9.5, abs=1e-6) and shots[0].range_m == pytest.approx(100.0)
    out = [x for x in events if isinstance(x, NodeOut)]
    assert [(o.node, o.by) for o in out] == [("blue-1", ("red-1",))]
    assert e.result().winner == "red" and e.over
    assert isinstance(events[-1], EngagementOver) and events[-1].reason == "one camp left"


@pytest.mark.parametrize("where", ["angle", "range", "dwell"])
def test_a_target_just_outside_is_not_hit(where):
    e = Engagements(spec(), ["red-1", "blue-1"], ["red", "blue"], seed=1)
    off = math.radians(10.5 if where == "angle" else 5.0)
    r = 150.5 if where == "range" else 100.0
    events = duel(e, (r * math.cos(off), r * math.sin(off), -50.0), duration_s=1.9 if where == "dwell" else 30.0)
    assert events == [] and e.alive.all() and not e.over


def test_leaving_the_cone_restarts_the_dwell():
    e = Engagements(spec(), ["red-1", "blue-1"], ["red", "blue"], seed=1)
    pos_in, pos_out = [[0, 0, -50.0], [100.0, 0, -50.0]], [[0, 0, -50.0], [0.0, 100.0, -50.0]]
    quat = [LEVEL, LEVEL]
    events = []
    for k in range(60):  # in for 1.5 s, out for 0.5 s, in again
        t = k * 0.1
        inside = not (1.5 <= t < 2.0)
        events += e.step(t, pos_in if inside else pos_out, quat)
    shots = [x for x in events if isinstance(x, Shot)]
    assert [s.time_s for s in shots] == [pytest.approx(4.0)]


def test_the_cone_is_about_the_shooters_nose():
    e = Engagements(spec(), ["red-1", "blue-1"], ["red", "blue"], seed=1)
    # the target is east; a shooter nosing north does not see it, one nosing east does
    assert duel(e, (0.0, 100.0, -50.0), 3.0) == []
    e2 = Engagements(spec(), ["red-1", "blue-1"], ["red", "blue"], seed=1)
    assert any(isinstance(x, NodeOut) for x in duel(e2, (0.0, 100.0, -50.0), 3.0, quats=[yaw_quat(math.pi / 2), LEVEL]))


def test_ammunition_runs_out_and_each_shot_needs_its_own_dwell():
    e = Engagements(spec(pk=0.0, ammunition=3, dwell_s=1.0), ["red-1", "blue-1"], ["red", "blue"], seed=1)
    events = duel(e, (100.0, 0.0, -50.0), duration_s=10.0)
    shots = [x for x in events if isinstance(x, Shot)]
    assert [s.time_s for s in shots] == [pytest.approx(1.0), pytest.approx(2.0), pytest.approx(3.0)]
    assert [s.round for s in shots] == [1, 2, 3] and not any(s.killed for s in shots)
    board = {c.camp: c for c in e.scoreboard()}
    assert board["red"].rounds_left == 0 and board["red"].shots == 3 and board["blue"].survivors == 1


def test_pk_statistics_over_many_independent_shots():
    # 400 red shooters, each with one blue target in front of it, far apart from the others
    n = 400
    ids = [f"red-{k}" for k in range(n)] + [f"blue-{k}" for k in range(n)]
    camps = ["red"] * n + ["blue"] * n
    e = Engagements(
        EngagementSpec.model_validate(
            {"weapon": {"pk": 0.3, "dwell_s": 0.0, "ammunition": 1, "range_m": 150.0}, "unarmed_camps": ["blue"]}
        ),
        ids,
        camps,
        seed=11,
    )
    east = np.arange(n) * 1000.0
    pos = np.concatenate(
        [np.stack([np.zeros(n), east, np.full(n, -50.0)], 1), np.stack([np.full(n, 100.0), east, np.full(n, -50.0)], 1)]
    )
    quat = np.tile(LEVEL, (2 * n, 1))
    events = e.step(0.0, pos, quat)
    shots = [x for x in events if isinstance(x, Shot)]
    assert len(shots) == n
    kills = sum(s.killed for s in shots)
    sigma = math.sqrt(n * 0.3 * 0.7)
    assert abs(kills - 0.3 * n) < 4 * sigma
    assert {s.target for s in shots} == {f"blue-{k}" for k in range(n)}  # each at the one in front of it
    assert e.result().kills == kills == int((~e.alive[n:]).sum())


def _melee(order: list[int], seed: int):
    """Four red and four blue in a ring, noses to the centre, in the given node order."""
    ids = [f"red-{k}" for k in range(4)] + [f"blue-{k}" for k in range(4)]
    camps = ["red"] * 4 + ["blue"] * 4
    angles = np.arange(8) * 2 * math.pi / 8
    pos = np.stack([60 * np.cos(angles), 60 * np.sin(angles), np.full(8, -50.0)], 1)
    quat = np.array([yaw_quat(a + math.pi) for a in angles])
    spec_ = EngagementSpec.model_validate(
        {"weapon": {"half_angle_deg": 30.0, "range_m": 200.0, "dwell_s": 0.5, "pk": 0.5, "ammunition": 3}}
    )
    e = Engagements(spec_, [ids[k] for k in order], [camps[k] for k in order], seed=seed)
    events = []
    for step in range(60):
        events += e.step(step * 0.1, pos[order], quat[order])
    return e, events


def test_adjudication_does_not_depend_on_node_order_and_follows_the_seed():
    e1, ev1 = _melee(list(range(8)), seed=5)
    e2, ev2 = _melee([5, 2, 7, 0, 3, 6, 1, 4], seed=5)

    def key(ev):
        return sorted(
            (
                type(x).__name__,
                x.time_s,
                getattr(x, "shooter", getattr(x, "node", "")),
                getattr(x, "target", ""),
                getattr(x, "killed", None),
            )
            for x in ev
        )

    assert key(ev1) == key(ev2) and len([x for x in ev1 if isinstance(x, Shot)]) > 4
    survivors = [{c: sorted(v) for c, v in e.result().survivors.items()} for e in (e1, e2)]
    assert survivors[0] == survivors[1]
    others = [key(_melee(list(range(8)), seed=s)[1]) for s in range(6, 12)]
    assert any(o != key(ev1) for o in others)  # the seed matters


def test_simultaneous_shots_both_count_and_a_camp_with_no_nodes_left_loses():
    spec_ = EngagementSpec.model_validate(
        {"weapon": {"half_angle_deg": 10.0, "range_m": 150.0, "dwell_s": 1.0, "pk": 1.0, "ammunition": 1}}
    )
    e = Engagements(spec_, ["red-1", "blue-1"], ["red", "blue"], seed=3)
    pos = np.array([[0.0, 0.0, -50.0], [100.0, 0.0, -50.0]])
    quat = np.array([LEVEL, yaw_quat(math.pi)])  # nose to nose
    events = []
    for k in range(20):
        events += e.step(k * 0.1, pos, quat)
    shots = [x for x in events if isinstance(x, Shot)]
    assert {(s.shooter, s.killed) for s in shots} == {("red-1", True), ("blue-1", True)}
    result = e.result()
    assert result.over and result.winner is None and result.reason == "no camp left"
    assert result.survivors == {"red": (), "blue": ()}


def test_the_time_limit_ends_it_and_the_camp_with_more_survivors_wins():
    spec_ = EngagementSpec.model_validate(
        {"time_limit_s": 5.0, "unarmed_camps": ["blue"], "weapon": {"pk": 1.0, "dwell_s": 1.0}}
    )
    e = Engagements(spec_, ["red-1", "red-2", "blue-1"], ["red", "red", "blue"], seed=3)
    pos = np.array([[0.0, 0.0, -50.0], [0.0, 500.0, -50.0], [0.0, 1000.0, -50.0]])  # nobody in range
    events = []
    for k in range(80):
        events += e.step(k * 0.1, pos, np.tile(LEVEL, (3, 1)))
    assert [type(x) for x in events] == [EngagementOver]
    assert events[0].time_s == pytest.approx(5.0) and events[0].winner == "red"
    assert e.result().survivors == {"red": ("red-1", "red-2"), "blue": ("blue-1",)}


def test_bad_inputs_are_refused():
    e = Engagements(spec(), ["red-1", "blue-1"], ["red", "blue"], seed=1)
    with pytest.raises(ValueError, match=r"positions \(n, 3\)"):
        e.step(0.0, np.zeros((3, 3)), np.zeros((2, 4)))
    e.step(1.0, np.zeros((2, 3)), np.tile(LEVEL, (2, 1)))
    with pytest.raises(ValueError, match="time goes forward"):
        e.step(0.5, np.zeros((2, 3)), np.tile(LEVEL, (2, 1)))
    with pytest.raises(ValueError, match="distinct"):
        Engagements(spec(), ["a", "a"], ["red", "blue"], seed=1)


def test_an_engagement_pickled_mid_fight_carries_on_identically():
    import pickle

    angles = np.arange(8) * 2 * math.pi / 8
    pos = np.stack([60 * np.cos(angles), 60 * np.sin(angles), np.full(8, -50.0)], 1)
    quat = np.array([yaw_quat(a + math.pi) for a in angles])
    spec_ = EngagementSpec.model_validate(
        {"weapon": {"half_angle_deg": 30.0, "range_m": 200.0, "dwell_s": 0.5, "pk": 0.3, "ammunition": 6}}
    )
    e = Engagements(
        spec_, [f"red-{k}" for k in range(4)] + [f"blue-{k}" for k in range(4)], ["red"] * 4 + ["blue"] * 4, seed=8
    )
    for k in range(7):
        e.step(k * 0.1, pos, quat)
    copy = pickle.loads(pickle.dumps(e))
    a = [x for k in range(7, 60) for x in e.step(k * 0.1, pos, quat)]
    b = [x for k in range(7, 60) for x in copy.step(k * 0.1, pos, quat)]
    assert a == b and any(isinstance(x, Shot) for x in a)
