"""Detections (other vehicles in a camera's field of view and range), and the pursuit example chasing with them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imflysim.autopilot.interface import FlightMode
from imflysim.schema.swarm import EngagementSpec
from imflysim.swarm import OnboardContext, VehicleKind
from imflysim.swarm.algorithm import load_algorithm, validate_config
from imflysim.swarm.detections import DetectionSensor, detect, node_keys
from imflysim.swarm.engagement import Engagements, NodeOut
from imflysim.swarm.observation import Detection
from imflysim.swarm.runner import OnboardRunner
from swarm_helpers import PointMassMultirotor, quat_from_yaw

EXACT = DetectionSensor(bearing_sigma_deg=0.0, elevation_sigma_deg=0.0, range_sigma_fraction=0.0)
LEVEL = (1.0, 0.0, 0.0, 0.0)


def pitch_quat(pitch_rad: float):
    return (math.cos(pitch_rad / 2), 0.0, math.sin(pitch_rad / 2), 0.0)


def one(target_ned, sensor=EXACT, quat=LEVEL):
    pos = np.array([[0.0, 0.0, -50.0], target_ned])
    return detect(pos, np.array([quat, LEVEL]), np.array([0]), sensor, 1.0, 3, node_keys(["a", "b"]))


def test_a_vehicle_ahead_is_detected_at_its_bearing_elevation_and_range():
    d = one((100.0, 0.0, -60.0))
    assert len(d) == 1 and d.observer[0] == 0 and d.target[0] == 1
    assert d.bearing_rad[0] == pytest.approx(0.0, abs=1e-12)
    assert d.elevation_rad[0] == pytest.approx(math.atan2(10, 100))
    assert d.range_m[0] == pytest.approx(math.hypot(100, 10))
    [det] = d.observation(0, ["a", "b"], ["red", "blue"])
    assert det == Detection("b", "blue", d.bearing_rad[0], d.elevation_rad[0], d.range_m[0])
    assert np.allclose(det.offset_ned_m(), (100.0, 0.0, -10.0))
    assert d.observation(1, ["a", "b"], ["red", "blue"]) == ()


@pytest.mark.parametrize(
    "target, seen",
    [
        ((100.0, 0.0, -50.0), True),
        ((-100.0, 0.0, -50.0), False),
        ((501.0, 0.0, -50.0), False),
        ((499.0, 0.0, -50.0), True),
        ((100.0, 100 * math.tan(math.radians(30.0)), -50.0), True),
        ((100.0, 100 * math.tan(math.radians(32.0)), -50.0), False),
        ((100.0, 0.0, -50.0 - 100 * math.tan(math.radians(25.0))), False),
    ],
)
def test_only_vehicles_inside_the_field_of_view_and_range_are_detected(target, seen):
    assert (len(one(target)) == 1) is seen  # 62.2° × 48.8°, 500 m


def test_a_fixed_camera_turns_with_the_airframe_a_stabilised_one_does_not():
    up = pitch_quat(math.radians(30.0))  # nose 30° up: a level target ahead is 30° below a fixed camera's axis
    assert len(one((100.0, 0.0, -50.0), DetectionSensor(stabilized=False, range_sigma_fraction=0.0), up)) == 0
    assert len(one((100.0, 0.0, -50.0), DetectionSensor(stabilized=True, range_sigma_fraction=0.0), up)) == 1
    # turning east points both at a target east
    east = quat_from_yaw(math.pi / 2)
    assert len(one((0.0, 100.0, -50.0), EXACT, east)) == 1 and len(one((100.0, 0.0, -50.0), EXACT, east)) == 0
    # a gimbal pitched down 45° sees below, not ahead
    down = DetectionSensor(gimbal_pitch_deg=-45.0)
    assert len(one((100.0, 0.0, 50.0), down)) == 1 and len(one((100.0, 0.0, -50.0), down)) == 0


def test_noise_has_its_sigma_and_is_the_same_whatever_the_observers_order():
    n = 2001
    pos = np.zeros((n, 3))
    pos[1:, 1] = np.arange(1, n) * 1000.0  # observers far apart, each with the target 100 m north of it
    pos[0] = (0.0, 0.0, 0.0)
    pos = np.concatenate([pos[1:], pos[1:] + [100.0, 0.0, 0.0]])
    m = len(pos) // 2
    quat = np.tile(LEVEL, (len(pos), 1))
    keys = node_keys([f"n{k}" for k in range(len(pos))])
    sensor = DetectionSensor(bearing_sigma_deg=1.0, elevation_sigma_deg=0.5, range_sigma_fraction=0.05)
    d = detect(pos, quat, np.arange(m), sensor, 2.5, 9, keys)
    assert len(d) == m and np.array_equal(d.target, d.observer + m)
    assert np.degrees(d.bearing_rad).std() == pytest.approx(1.0, rel=0.1)
    assert np.degrees(d.elevation_rad).std() == pytest.approx(0.5, rel=0.1)
    assert (d.range_m / 100.0 - 1.0).std() == pytest.approx(0.05, rel=0.1)
    shuffled = np.random.default_rng(1).permutation(m)
    d2 = detect(pos, quat, shuffled, sensor, 2.5, 9, keys)
    order = np.argsort(d2.observer)
    assert np.array_equal(d2.bearing_rad[order], d.bearing_rad) and np.array_equal(d2.range_m[order], d.range_m)
    assert not np.array_equal(detect(pos, quat, np.arange(m), sensor, 2.6, 9, keys).bearing_rad, d.bearing_rad)


def test_dead_vehicles_are_not_seen_and_bad_arrays_are_refused():
    pos = np.array([[0.0, 0.0, -50.0], [100.0, 0.0, -50.0]])
    quat = np.array([LEVEL, LEVEL])
    assert len(detect(pos, quat, np.array([0]), EXACT, 0.0, 1, node_keys("ab"), alive=np.array([True, False]))) == 0
    with pytest.raises(ValueError, match="must agree"):
        detect(pos, quat[:1], np.array([0]), EXACT, 0.0, 1, node_keys("ab"))
    with pytest.raises(ValueError, match="observer indices outside 0..1"):
        detect(pos, quat, np.array([2]), EXACT, 0.0, 1, node_keys("ab"))
    with pytest.raises(ValueError, match="hfov_deg 200"):
        DetectionSensor(hfov_deg=200.0)


def test_the_pursuit_finds_a_passing_enemy_closes_on_it_and_the_engagement_judges_the_kill():
    """A multirotor pursuer (point mass) searching by turning; the target flies straight past at 4 m/s."""
    cls = load_algorithm("imflysim.swarm.examples.pursuit:Pursuit")
    ctx = OnboardContext(
        "red-1",
        "hunters",
        "red",
        VehicleKind.MULTIROTOR,
        ("red-1",),
        10.0,
        1,
        validate_config(cls, {"standoff_m": 25.0, "max_speed_mps": 8.0}),
    )
    runner = OnboardRunner(cls, ctx, timeout_s=1.0)
    hunter = PointMassMultirotor((0.0, 0.0, -40.0), yaw=0.0, mode=FlightMode.HOLD, gust_mps2=0.0)
    sensor = DetectionSensor(max_range_m=300.0)
    keys = node_keys(["red-1", "blue-1"])
    ids, camps = ["red-1", "blue-1"], ["red", "blue"]
    fight = Engagements(
        EngagementSpec.model_validate(
            {"weapon": {"half_angle_deg": 15.0, "range_m": 60.0, "dwell_s": 2.0, "pk": 1.0}, "unarmed_camps": ["blue"]}
        ),
        ids,
        camps,
        seed=2,
    )
    dt = 1 / 30
    closest = math.inf
    out_at = None
    for k in range(round(90 / dt)):
        t = k * dt
        target = np.array([-150.0 + 4.0 * t, 120.0, -45.0])
        pos = np.array([hunter.p, target])
        quat = np.array([quat_from_yaw(hunter.yaw), quat_from_yaw(0.0)])
        if runner.due(t):
            d = detect(pos, quat, np.array([0]), sensor, t, 5, keys, alive=fight.alive)
            hunter.apply(t, runner.step(t, hunter.own(t), d.observation(0, ids, camps)).actions)
        hunter.step(t, dt)
        closest = min(closest, float(np.linalg.norm(target - hunter.p)))
        if any(isinstance(e, NodeOut) for e in fight.step(t, pos, quat)):
            out_at = t
            break
    assert runner.instance.target_id == "blue-1" and hunter.mode is FlightMode.OFFBOARD
    assert closest < 60.0  # from 192 m to inside the weapon range
    assert out_at is not None and fight.result().winner == "red"
