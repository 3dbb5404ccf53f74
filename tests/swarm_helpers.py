"""Kinematic vehicles, a lossy link and a closed loop for the swarm layer's tests (issue 16, phase A).

The formation laws are tried here against simple models before phase B flies them on
JSBSim nodes: a multirotor as a point mass whose velocity follows PX4's position loop
(``v = v_ff + K_p·(p* − p)`` within its speed limits, reached with a first-order lag and an
acceleration limit) under random gusts, and a fixed wing as a kinematic aircraft (airspeed
with a lag, heading turned through a bank with a lag and a bank limit, climb-rate limited)
in a gusty wind. Both obey ``SetMode`` the way PX4 does for what the tests need: Offboard
only with a fresh setpoint stream, Hold hovers (multirotor) or loiters (fixed wing) where
it is. The leader flies a scripted racetrack. The link delivers each beacon to every other
member after a latency, or loses it with a counter-based draw; a ``reach`` predicate can
cut links. The nodes run the real ``OnboardRunner`` with the real ``FormationFollower``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from imflysim.autopilot.interface import FlightMode
from imflysim.datalink import randomness
from imflysim.datalink.messages import Delivery
from imflysim.schema.swarm import FormationSpec
from imflysim.swarm.actions import Actions, GuidanceSetpoint, PositionSetpoint, SetMode, VelocitySetpoint
from imflysim.swarm.algorithm import OnboardContext, VehicleKind, load_algorithm, validate_config
from imflysim.swarm.assignment import assign_slots
from imflysim.swarm.formation import formation_heading
from imflysim.swarm.metrics import FormationMetrics, slot_errors_m
from imflysim.swarm.observation import OwnState, SetFormation
from imflysim.swarm.runner import OnboardRunner
from imflysim.swarm.shapes import shape_slots, slots_to_ned

FOLLOWER = "imflysim.swarm.examples.formation_follower:FormationFollower"
G = 9.80665


@dataclass(frozen=True)
class OperatorMode:
    """An operator's mode change of one vehicle (as from a ground station), for ``fly_formation(commands=…)``."""

    node: str
    mode: FlightMode


def quat_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


@dataclass
class Racetrack:
    """A closed path: two straights of ``straight_m`` joined by half circles of ``radius_m``, at ``speed_mps``."""

    straight_m: float
    radius_m: float
    speed_mps: float
    down_m: float
    heading_rad: float = 0.0

    def state(self, t: float):
        L, R = self.straight_m, self.radius_m
        perimeter = 2 * L + 2 * math.pi * R
        s = (t * self.speed_mps) % perimeter
        if s < L:
            x, y, chi, w = s, 0.0, 0.0, 0.0
        elif s < L + math.pi * R:
            a = (s - L) / R
            x, y, chi, w = L + R * math.sin(a), R * (1 - math.cos(a)), a, self.speed_mps / R
        elif s < 2 * L + math.pi * R:
            x, y, chi, w = L - (s - L - math.pi * R), 2 * R, math.pi, 0.0
        else:
            a = (s - 2 * L - math.pi * R) / R
            x, y, chi, w = -R * math.sin(a), 2 * R - R * (1 - math.cos(a)), math.pi + a, self.speed_mps / R
        c, sn = math.cos(self.heading_rad), math.sin(self.heading_rad)
        pos = np.array([c * x - sn * y, sn * x + c * y, self.down_m])
        course = chi + self.heading_rad
        vel = np.array([math.cos(course), math.sin(course), 0.0]) * self.speed_mps
        return pos, vel, course, w


class Vehicle:
    """What both kinematic models share: the state, the mode, the setpoint stream."""

    def __init__(self, position, yaw: float, mode: FlightMode):
        self.p = np.array(position, dtype=float)
        self.v = np.zeros(3)
        self.yaw = yaw
        self.mode = mode
        self.setpoint = None
        self.setpoint_time_s = -math.inf
        self.hold_point = self.p.copy()
        self.mode_log: list[tuple[float, FlightMode]] = []

    def apply(self, t: float, actions: Actions) -> None:
        if actions.setpoint is not None:
            self.setpoint, self.setpoint_time_s = actions.setpoint, t
        for c in actions.commands:
            if isinstance(c, SetMode):
                if c.mode is FlightMode.OFFBOARD and t - self.setpoint_time_s > 0.5:
                    continue  # PX4: no Offboard without a setpoint stream
                if c.mode is FlightMode.HOLD:
                    self.hold_point = self.p.copy()
                self.mode = c.mode
                self.mode_log.append((t, c.mode))

    def own(self, t: float) -> OwnState:
        return OwnState(t, tuple(self.p), tuple(self.v), quat_from_yaw(self.yaw), mode=self.mode, armed=True)


class PointMassMultirotor(Vehicle):
    def __init__(
        self,
        position,
        yaw=0.0,
        mode=FlightMode.HOLD,
        rng=None,
        gust_mps2=0.5,
        max_speed_mps=12.0,
        max_accel_mps2=4.0,
        tau_s=0.4,
        kp_per_s=0.95,
    ):
        super().__init__(position, yaw, mode)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.gust_mps2 = gust_mps2
        self.gust = np.zeros(3)
        self.max_speed_mps, self.max_accel_mps2, self.tau_s, self.kp = max_speed_mps, max_accel_mps2, tau_s, kp_per_s

    def step(self, t: float, dt: float) -> None:
        sp = self.setpoint
        if self.mode is FlightMode.OFFBOARD and isinstance(sp, PositionSetpoint):
            ff = np.zeros(3) if sp.velocity_ned_mps is None else np.array(sp.velocity_ned_mps)
            vc = ff + self.kp * (np.array(sp.position_ned_m) - self.p)
            self.yaw = self.yaw if sp.yaw_rad is None else sp.yaw_rad
        elif self.mode is FlightMode.OFFBOARD and isinstance(sp, VelocitySetpoint):
            vc = np.array(sp.velocity_ned_mps)
            if sp.yaw_rad is not None:
                self.yaw = sp.yaw_rad
            elif sp.yaw_rate_radps is not None:
                self.yaw = (self.yaw + sp.yaw_rate_radps * dt + math.pi) % (2 * math.pi) - math.pi
        else:  # Hold (and anything else here): stay at the hold point
            vc = self.kp * (self.hold_point - self.p)
        h = math.hypot(vc[0], vc[1])
        if h > self.max_speed_mps:
            vc[:2] *= self.max_speed_mps / h
        vc[2] = max(-3.0, min(3.0, vc[2]))
        a = (vc - self.v) / self.tau_s
        n = np.linalg.norm(a)
        if n > self.max_accel_mps2:
            a *= self.max_accel_mps2 / n
        # gusts: an Ornstein–Uhlenbeck acceleration, 2 s correlation
        self.gust += -self.gust * dt / 2.0 + self.gust_mps2 * math.sqrt(dt) * self.rng.standard_normal(3)
        self.v = self.v + (a + self.gust) * dt
        self.p = self.p + self.v * dt


class KinematicFixedWing(Vehicle):
    def __init__(
        self,
        position,
        heading=0.0,
        airspeed=18.0,
        mode=FlightMode.HOLD,
        rng=None,
        wind=(0.0, 0.0, 0.0),
        gust_mps=1.0,
        max_bank_deg=35.0,
        min_airspeed=13.0,
        max_airspeed=25.0,
    ):
        super().__init__(position, heading, mode)
        self.V = airspeed
        self.roll = 0.0
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.wind_mean = np.array(wind, dtype=float)
        self.gust = np.zeros(3)
        self.gust_mps = gust_mps
        self.max_bank = math.radians(max_bank_deg)
        self.min_airspeed, self.max_airspeed = min_airspeed, max_airspeed
        self.hold_radius_m = 80.0
        self._ground()

    def own(self, t: float) -> OwnState:
        return OwnState(
            t, tuple(self.p), tuple(self.v), quat_from_yaw(self.yaw), airspeed_mps=self.V, mode=self.mode, armed=True
        )

    def _ground(self) -> None:
        w = self.wind_mean + self.gust
        self.v = np.array([self.V * math.cos(self.yaw) + w[0], self.V * math.sin(self.yaw) + w[1], self.v[2]])

    def step(self, t: float, dt: float) -> None:
        sp = self.setpoint
        if self.mode is FlightMode.OFFBOARD and isinstance(sp, GuidanceSetpoint):
            v_cmd, chi_cmd, d_cmd = sp.airspeed_mps, sp.course_rad, sp.down_m
        else:  # Hold: loiter about the hold point, clockwise
            r = self.p[:2] - self.hold_point[:2]
            dist = max(1e-6, float(np.hypot(*r)))
            tangent = math.atan2(r[1], r[0]) + math.pi / 2
            chi_cmd = tangent + math.atan(0.05 * (dist - self.hold_radius_m))
            v_cmd, d_cmd = 18.0, self.hold_point[2]
        chi = math.atan2(self.v[1], self.v[0])
        err = (chi_cmd - chi + math.pi) % (2 * math.pi) - math.pi
        rate_cmd = 0.6 * err  # course loop, 1/s
        roll_cmd = max(-self.max_bank, min(self.max_bank, math.atan(rate_cmd * self.V / G)))
        self.roll += (roll_cmd - self.roll) * min(1.0, dt / 0.5)
        self.yaw += G * math.tan(self.roll) / self.V * dt
        self.V += max(-2.0 * dt, min(2.0 * dt, (v_cmd - self.V) * dt / 1.5))
        self.V = max(self.min_airspeed, min(self.max_airspeed, self.V))
        vd = max(-3.0, min(3.0, 0.5 * (d_cmd - self.p[2])))
        self.gust += -self.gust * dt / 5.0 + self.gust_mps * math.sqrt(2 * dt / 5.0) * self.rng.standard_normal(3)
        self.gust[2] = 0.0
        self.v[2] = vd
        self._ground()
        self.p = self.p + self.v * dt


class Link:
    """Beacons from each member to every other after ``latency_s``, each lost with probability ``loss``."""

    def __init__(self, node_ids, loss=0.0, latency_s=0.02, seed=1, reach=None):
        self.node_ids = list(node_ids)
        self.loss, self.latency_s, self.seed, self.reach = loss, latency_s, seed, reach
        self.in_flight: list[Delivery] = []
        self.sent = 0
        self.delivered = 0
        self.lost = 0
        self._seq: dict[str, int] = {}

    def send(self, sender: str, payload: bytes, t: float) -> None:
        seq = self._seq.get(sender, 0)
        self._seq[sender] = seq + 1
        msg = randomness.combine(self.seed, randomness.key_of(sender), seq)
        for r in self.node_ids:
            if r == sender or (self.reach is not None and not self.reach(sender, r, t)):
                continue
            self.sent += 1
            if randomness.uniform(randomness.combine(msg, randomness.key_of(r))) < self.loss:
                self.lost += 1
                continue
            self.in_flight.append(Delivery(sender, r, payload, t, t + self.latency_s, -60.0, 30.0))

    def arrived(self, t: float) -> dict[str, list[Delivery]]:
        out: dict[str, list[Delivery]] = {}
        keep = []
        for d in self.in_flight:
            if d.receive_time_s <= t + 1e-9:
                out.setdefault(d.receiver, []).append(d)
                self.delivered += 1
            else:
                keep.append(d)
        self.in_flight = keep
        return out


@dataclass
class FormationRun:
    times_s: list[float]
    rms_m: list[float]
    metrics: FormationMetrics
    vehicles: dict[str, Vehicle]
    runners: dict[str, OnboardRunner]
    events: list = field(default_factory=list)
    link: Link | None = None
    slot_of: dict[str, int] = field(default_factory=dict)
    """Each node's slot at the end (as the coordinator assigns them from the same changes)."""

    def rms_after(self, after_s: float) -> float:
        return self.metrics.summary(after_s).rms_m


def fly_formation(
    vehicle: VehicleKind,
    count: int = 14,
    shape: str = "diamond",
    spacing_m: float = 10.0,
    control: str = "leader_follower",
    loss: float = 0.0,
    latency_s: float = 0.02,
    duration_s: float = 90.0,
    seed: int = 3,
    config: dict | None = None,
    changes: list[dict] | None = None,
    reach=None,
    start_error_m: float = 8.0,
    leader_path: Racetrack | None = None,
    wind=(0.0, 0.0, 0.0),
    vertical_separation_m: float = 0.0,
    lost_leader_timeout_s: float = 3.0,
    commands: list[tuple[float, object]] | None = None,
    dt: float = 1 / 20,
    gust: float | None = None,
) -> FormationRun:
    """A closed-loop formation flight of kinematic vehicles under the real runner and follower."""
    ids = [f"f-{k + 1}" for k in range(count)]
    fixed_wing = vehicle is VehicleKind.FIXED_WING
    if leader_path is None:
        leader_path = Racetrack(800.0, 400.0, 18.0, -120.0) if fixed_wing else Racetrack(150.0, 100.0, 5.0, -30.0)
    spec = FormationSpec.model_validate(
        {
            "shape": shape,
            "spacing_m": spacing_m,
            "control": control,
            "vertical_separation_m": vertical_separation_m,
            "lost_leader_timeout_s": lost_leader_timeout_s,
            "changes": changes or [],
        }
    )
    cls = load_algorithm(FOLLOWER)
    cfg = validate_config(cls, config or {})
    rng = np.random.default_rng(seed)
    slots = shape_slots(spec.shape, count, spec.spacing_m, spec.vertical_separation_m)
    p0, v0, chi0, _ = leader_path.state(0.0)
    start = p0 + slots_to_ned(slots.frd_m, chi0) + rng.normal(0, start_error_m, (count, 3)) * [1, 1, 0.2]
    start[0] = p0
    vehicles: dict[str, Vehicle] = {}
    runners: dict[str, OnboardRunner] = {}
    for k, node in enumerate(ids):
        vrng = np.random.default_rng([seed, k])
        if fixed_wing:
            vehicles[node] = KinematicFixedWing(
                start[k], chi0, 18.0, rng=vrng, wind=wind, gust_mps=1.0 if gust is None else gust
            )
        else:
            vehicles[node] = PointMassMultirotor(start[k], chi0, rng=vrng, gust_mps2=0.5 if gust is None else gust)
        ctx = OnboardContext(node, "f", "red", vehicle, tuple(ids), 10.0, seed + k, cfg, formation=spec)
        runners[node] = OnboardRunner(cls, ctx, timeout_s=5.0)
    leader = vehicles[ids[0]]
    leader.mode = FlightMode.MISSION
    link = Link(ids, loss, latency_s, seed, reach)
    metrics = FormationMetrics(ids[1:])
    slot_of = {m: k for k, m in enumerate(ids)}
    current = slots
    pending = sorted(changes or [], key=lambda c: c["at_s"])
    pending_cmds = sorted(commands or [], key=lambda c: c[0])
    run = FormationRun([], [], metrics, vehicles, runners, [], link)
    steps = round(duration_s / dt)
    for i in range(steps + 1):
        t = i * dt
        # the coordinator's view of the slots (phase B: the same assignment from the same commands)
        while pending and pending[0]["at_s"] <= t + 1e-9:
            c = pending.pop(0)
            new = shape_slots(
                c["shape"], count, c.get("spacing_m", spacing_m), c.get("vertical_separation_m", vertical_separation_m)
            )
            moved = assign_slots(current.frd_m, new.frd_m)
            slot_of = {m: int(moved[s]) for m, s in slot_of.items()}
            current = new
        while pending_cmds and pending_cmds[0][0] <= t + 1e-9:
            _, cmd = pending_cmds.pop(0)
            if isinstance(cmd, OperatorMode):
                vehicles[cmd.node].apply(t, Actions(commands=(SetMode(cmd.mode),)))
                continue
            for r in runners.values():
                r.command(cmd)
            if isinstance(cmd, SetFormation) and cmd.shape is not None:
                new = shape_slots(
                    cmd.shape,
                    count,
                    cmd.spacing_m or spacing_m,
                    cmd.vertical_separation_m if cmd.vertical_separation_m is not None else vertical_separation_m,
                )
                moved = assign_slots(current.frd_m, new.frd_m)
                slot_of = {m: int(moved[s]) for m, s in slot_of.items()}
                current = new
        pos, vel, chi, _ = leader_path.state(t)
        leader.p, leader.v, leader.yaw = pos, vel, chi
        arrived = link.arrived(t)
        for node, runner in runners.items():
            runner.deliver(arrived.get(node, ()))
            if runner.due(t):
                out = runner.step(t, vehicles[node].own(t))
                run.events += list(out.events)
                for m in out.actions.messages:
                    link.send(node, m.payload, t)
                if node != ids[0]:
                    vehicles[node].apply(t, out.actions)
        if i % 2 == 0:
            positions = np.array([vehicles[m].p for m in ids])
            followers = ids[1:]
            errs = slot_errors_m(
                positions, 0, leader.v, leader.yaw, np.arange(1, count), current.frd_m[[slot_of[m] for m in followers]]
            )
            run.times_s.append(t)
            run.rms_m.append(metrics.record(t, errs))
        for node in ids[1:]:
            vehicles[node].step(t, dt)
    run.slot_of = slot_of
    return run


def heading_of(vehicle: Vehicle) -> float:
    return formation_heading(vehicle.v, vehicle.yaw)
