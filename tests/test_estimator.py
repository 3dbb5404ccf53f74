"""The navigation EKF in real flights: accuracy, latency and loss, arming, GPS loss, determinism.

Every flight is JSBSim with the autopilot flying on the EKF's estimate of the node's simulated
sensors (docs/autopilot.md, "The estimator"). Fixed seeds; the statistics are over whole
missions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot_helpers import FRAME, one, wait_ready, wp
from imflysim.autopilot.interface import FlightMode
from imflysim.errors import ScenarioError
from imflysim.physics.fdm import FIELD_INDEX
from imflysim.sensors.noise import NodeStreams
from imflysim.sim.client import NodeClient
from imflysim.sim.simulation import Simulation
from scenario_factory import make_scenario

QUAD_MISSION = [(0, 0, 20, 22), (150, 0, 20, 16), (150, 150, 30, 16), (0, 150, 20, 16), (0, 0, 0, 21)]
FW_MISSION = [
    (300, 0, 40, 22),
    (700, 200, 50, 16),
    (500, 600, 50, 16),
    (0, 400, 50, 16),
    (-700, 0, 40, 16),
    (0, 0, 0, 21),
]


def _items(plan):
    return [wp(k, n, e, alt, command=cmd) for k, (n, e, alt, cmd) in enumerate(plan)]


def _fly_mission(sim: Simulation, until_s: float, on_step=None):
    h = NodeClient(sim, 0)
    while sim.time_s < until_s:
        snap = sim.step()
        assert snap.status[0] == 0, snap.crash_reasons
        if on_step is not None:
            on_step(snap, h)
        if h.mission_done and h.landed:
            break
    return h


def _errors(sim: Simulation):
    """Per flying step: (estimate − truth − the GPS receiver's own error) horizontally, the height-above-home
    error, the tilt and yaw errors (deg), and the absolute horizontal error."""
    group = sim.shards[0].fleet.groups[0]
    gps = sim.shards[0].sensors.groups[0][1].gps
    out = {"h": [], "v": [], "tilt": [], "yaw": [], "abs_h": [], "abs_v": []}
    datum = []

    def on_step(snap, h):
        if not (h.armed and not h.landed):
            return
        st = snap.states[0]
        n, e, d = (float(c) for c in group.frame.ned(st[0], st[1], st[2]))
        est = group.est
        p = est.pos[0]
        gps_err = gps.error_ned_m[0]
        out["h"].append(math.hypot(p[0] - n - gps_err[0], p[1] - e - gps_err[1]))
        out["abs_h"].append(math.hypot(p[0] - n, p[1] - e))
        dz = p[2] - d
        if not datum:
            datum.append(dz)  # the height datum taken at alignment (GPS altitude then): the home's
        out["v"].append(dz - datum[0])
        out["abs_v"].append(dz)
        de = (np.degrees(est.euler[0] - st[7:10]) + 180.0) % 360.0 - 180.0
        out["tilt"].append(math.hypot(de[0], de[1]))
        out["yaw"].append(de[2])

    return out, on_step


def _rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


@pytest.mark.slow
@pytest.mark.parametrize("model, plan, until_s", [("imfly_quad", QUAD_MISSION, 300.0), ("imfly_fw", FW_MISSION, 400.0)])
def test_estimator_accuracy_over_a_mission_with_default_sensors(model, plan, until_s):
    sim = one(model, 0.0, estimator="ekf")
    h = NodeClient(sim, 0)
    assert h.mission_upload(_items(plan)).ok and h.set_mode(FlightMode.MISSION).ok
    assert h.arm_when_ready().ok
    errors, on_step = _errors(sim)
    _fly_mission(sim, until_s, on_step)
    assert h.mission_done and h.landed, (sim.time_s, h.mode, h.phase)
    assert len(errors["h"]) > 1000
    # the estimator's own error: beyond the receiver's slowly varying (τ = 60 s) position error, which passes
    # into any GPS-aided estimate (docs/autopilot.md gives the absolute figures too)
    assert _rms(errors["h"]) < 1.5
    assert _rms(errors["v"]) < 2.0
    assert _rms(errors["tilt"]) < 1.0
    assert _rms(errors["yaw"]) < 3.0


@pytest.mark.slow
@pytest.mark.parametrize("model, plan", [("imfly_quad", QUAD_MISSION), ("imfly_fw", FW_MISSION)])
def test_missions_complete_with_300_ms_gps_latency_and_10_percent_loss(model, plan):
    items = []
    for n, e, alt, cmd in plan:
        name = {22: "takeoff", 16: "waypoint", 21: "land"}[cmd]
        item = {"command": name, "alt_m": alt} if name != "land" else {"command": "land", "north_m": n, "east_m": e}
        if name == "waypoint":
            item.update(north_m=n, east_m=e)
        items.append(item)
    sensors = {"gps": {"latency_s": 0.3, "loss": {"rate": 0.1, "mean_burst_samples": 3}}}
    group = {
        "name": "v",
        "model": model,
        "camp": "red",
        "altitude_m": 0,
        "sensors": sensors,
        "mission": {"items": items},
    }
    sim = Simulation(make_scenario(groups=[group]))
    gps = sim.shards[0].sensors.groups[0][1].gps
    assert gps.spec.latency_s == 0.3 and sim.shards[0].fleet.groups[0].estimator.ekf.gps_delay_s[0] == 0.3
    h = _fly_mission(sim, 450.0)
    assert h.mission_done and h.landed, (sim.time_s, h.mode, h.phase)


def test_arming_waits_for_a_converged_estimate_and_a_fix():
    sim = one("imfly_quad", 0.0, estimator="ekf")
    h = NodeClient(sim, 0)
    refused = h.arm()
    assert not refused.ok and "Arming denied" in refused.reason
    assert not h.status().ready_to_arm
    wait_ready(sim)
    assert sim.time_s > 0.5  # alignment takes the GPS latency and the tilt filter at least
    frame = sim.latest.node_sensors(0)
    assert frame["gps"]["fix_type"] == 3 and frame["estimate"]["converged"]
    assert h.arm().ok


def test_autostart_arms_once_the_estimate_has_converged():
    group = {
        "name": "v",
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 0,
        "mission": {"items": [{"command": "takeoff", "alt_m": 10}, {"command": "land"}]},
    }
    sim = Simulation(make_scenario(groups=[group]))
    h = NodeClient(sim, 0)
    assert not h.armed and h.mode is FlightMode.MISSION
    while not h.armed:
        assert sim.time_s < 15.0
        sim.step()
    assert sim.latest.estimates.valid[0]


def test_a_gps_latency_beyond_the_delayed_state_buffer_is_refused_at_the_group():
    group = {"name": "v", "model": "imfly_quad", "camp": "red", "altitude_m": 0, "sensors": {"gps": {"latency_s": 3.0}}}
    with pytest.raises(ScenarioError) as refused:
        make_scenario(groups=[group])
    assert "groups[0]" in str(refused.value) and "sensors.gps.latency_s 3.0 s" in str(refused.value)
    assert make_scenario(groups=[dict(group, estimator="truth")]).groups[0].sensors.gps.latency_s == 3.0


def test_estimator_truth_arms_at_once():
    sim = one("imfly_quad", 0.0, estimator="truth")
    assert NodeClient(sim, 0).arm().ok


@pytest.mark.slow
def test_gps_loss_degrades_the_estimate_without_a_jump_and_the_failsafe_descends_until_gps_returns():
    failures = [{"sensor": "gps", "kind": "stop", "at_s": 40.0, "duration_s": 25.0}]
    group = {
        "name": "v",
        "model": "imfly_quad",
        "camp": "red",
        "altitude_m": 0,
        "sensors": {"failures": failures},
        "mission": {
            "items": [
                {"command": "takeoff", "alt_m": 20},
                {"command": "waypoint", "north_m": 300, "east_m": 0, "alt_m": 20},
                {"command": "land"},
            ]
        },
    }
    sim = Simulation(make_scenario(groups=[group]))
    h = NodeClient(sim, 0)
    group_ap = sim.shards[0].fleet.groups[0]
    previous, jumps, in_failsafe, texts, lost_at = None, [], [], [], []
    while sim.time_s < 70.0:
        snap = sim.step()
        assert snap.status[0] == 0, snap.crash_reasons
        texts += [e.text for e in h.drain_events() if e.kind == "statustext"]
        p = group_ap.est.pos[0].copy()
        if previous is not None and 40.0 < sim.time_s < 65.0:
            jumps.append(float(np.linalg.norm(p - previous)))
        previous = p
        if group_ap.nav_lost[0]:
            lost_at.append(sim.time_s)
            in_failsafe.append((sim.time_s, float(snap.states[0, 2]), h.mode))
    # dead reckoning: the estimate moves on by what the vehicle flies in a step, never a jump
    assert max(jumps) < 0.6
    # after EKF2_NOAID_TOUT without GPS PX4's failsafe descends (Descend: MPC_LAND_SPEED, on the baro); GPS back
    # in the air, the mission goes on
    assert lost_at and 44.5 < lost_at[0] < 46.0 and lost_at[-1] < 66.0
    assert any("switching to Descend" in t for t in texts)
    assert all(mode is FlightMode.DESCEND for _, _, mode in in_failsafe)
    t, alt, _ = zip(*in_failsafe[90:], strict=True)
    sink = -np.polyfit(t, alt, 1)[0]
    assert sink == pytest.approx(group_ap.vehicles[0].params["MPC_LAND_SPEED"], rel=0.1)
    assert not group_ap.nav_lost[0] and group_ap.est.pos_valid[0]
    assert h.mode is FlightMode.MISSION and h.armed and not h.landed
    assert any("Horizontal position estimate regained" in t for t in texts)


@pytest.mark.parametrize("model", ["imfly_quad", "imfly_fw"])
def test_gps_loss_on_the_ground_holds_the_estimate_still(model):
    """A vehicle sitting on the ground loses GPS for 20 s: PX4's fake-position fusion and zero-velocity update
    (docs/autopilot.md, "GPS loss on the ground") keep the estimate where it was, at zero velocity. Without
    them the velocity walked to 0.8 m/s and the position 7 m off on the accelerometer's residual bias."""
    failures = [{"sensor": "gps", "kind": "stop", "at_s": 10.0, "duration_s": 20.0}]
    group = {"name": "v", "model": model, "camp": "red", "altitude_m": 0, "sensors": {"failures": failures}}
    sim = Simulation(make_scenario(groups=[group]))
    group_ap = sim.shards[0].fleet.groups[0]
    at_loss, speeds, moved, invalid = None, [], [], []
    while sim.time_s < 29.9:
        snap = sim.step()
        assert snap.status[0] == 0 and snap.states[0, FIELD_INDEX["on_ground"]] > 0.5, "on its gear"
        if sim.time_s >= 10.0:
            est = group_ap.est
            at_loss = est.pos[0, :2].copy() if at_loss is None else at_loss
            speeds.append(float(np.linalg.norm(est.vel[0, :2])))
            moved.append(float(np.linalg.norm(est.pos[0, :2] - at_loss)))
            invalid.append(not est.pos_valid[0])
    assert max(speeds[-300:]) < 0.1  # (saw ≤ 0.01; the old code 0.8 m/s at the end)
    assert max(moved) < 0.5  # (saw ≤ 0.05 m; the old code 7 m)
    assert invalid[-1], "a fake position is no position fix: the horizontal position stays invalid"


def test_a_nodes_noise_does_not_depend_on_its_group():
    seeds = [11, 22, 33]
    together = NodeStreams(seeds, "imu", 12)
    alone = NodeStreams([22], "imu", 12)
    together.initial(12)
    alone.initial(12)
    for _ in range(70):  # across a block refill
        assert np.array_equal(together.normals()[1], alone.normals()[0])
    block_together, block_alone = together.normals_block(9), alone.normals_block(9)
    assert np.array_equal(block_together[:, 1], block_alone[:, 0])


def test_sharding_changes_no_sample_and_no_estimate():
    def run(shard_size):
        sim = Simulation(make_scenario(), shard_size=shard_size)
        for _ in range(150):
            snap = sim.step()
        return snap

    a, b = run(10_000), run(1)
    assert np.array_equal(a.states, b.states)
    assert np.array_equal(a.estimates.lat_deg, b.estimates.lat_deg)
    assert np.array_equal(a.estimates.euler_rad, b.estimates.euler_rad)
    for i in range(len(a.nodes)):
        assert a.node_sensors(i) == b.node_sensors(i)


def test_gps_fix_in_the_frame_of_the_estimate():
    """The sensors' GPS fix, as the estimator reads it, is the node's position within the receiver's error."""
    sim = one("imfly_quad", 30.0, estimator="ekf")
    for _ in range(90):
        snap = sim.step()
    gps = snap.node_sensors(0)["gps"]
    n, e, _ = FRAME.ned(gps["lat_deg"], gps["lon_deg"], gps["alt_amsl_m"])
    tn, te, _ = FRAME.ned(snap.states[0, 0], snap.states[0, 1], snap.states[0, 2])
    assert math.hypot(float(n - tn), float(e - te)) < 4 * 2.12 * math.sqrt(2)
