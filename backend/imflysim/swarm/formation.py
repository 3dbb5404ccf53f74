"""Formation flight: the formation reference each follower estimates, and the laws that fly its slot.

**Reference.** A formation is a rigid set of slots (``shapes.py``) about a reference
point — slot 0, the leader's place — moving with a velocity, a heading and a turn rate.
Followers know it only from beacons (``beacon.py``) the data link delivered:

- :attr:`FormationControl.LEADER_FOLLOWER`: the reference is the leader's latest beacon,
  predicted to now (constant speed and turn rate). A follower that has not heard its
  leader for ``lost_timeout_s`` has no reference.
- :attr:`FormationControl.CONSENSUS` (a virtual structure kept by consensus, after Ren &
  Beard, *Decentralized scheme for spacecraft formation flying via the virtual structure
  approach*, J. Guidance 27(1), 2004, and Ren, *Consensus strategies for cooperative
  control of vehicle formations*, IET CTA 1(2), 2007): every member broadcasts its own
  estimate of the reference; each one moves its estimate towards the weighted mean of the
  fresh estimates it hears (the leader's own state weighing ``leader_weight``, the others 1;
  only those resting on leader information within ``freshness_s`` of the freshest it has),
  ``ξ ← ξ + (1 − e^{−γ·dt})·(mean − ξ)``, after predicting all of them to now. The leader's
  information travels through every member, so a follower that misses the leader (loss,
  range) keeps the structure from its neighbours; it is lost only when the newest leader
  information reaching it by any path is older than ``lost_timeout_s``.

**Slot targets.** Slot ``s`` (forward, right, down) is at ``p* = p_r + R(ψ)·s`` moving at
``v* = v_r + ω ẑ × R(ψ)·s``.

**Turning formations** (:class:`FormationHeading`). A rigid formation that turns with its leader moves a slot at
distance ``r`` from the leader at ``ω·r`` on top of the leader's velocity: a fixed wing's 90° mission corner
(≈ 0.35 rad/s) swings a slot 390 m back along a 14-node echelon at 136 m/s, seven times what a follower can fly,
and the formation breaks up. So the heading ``ψ`` the slots are placed with follows the leader's at most at
``ω_max = rotation_speed / r_max`` (``r_max``: the farthest slot from the leader): no slot ever moves about the
leader faster than ``rotation_speed`` (``formation.rotation_speed_mps``; fixed wings by default
:data:`FIXED_WING_ROTATION_SPEED_MPS`, multirotors rigid). Through a corner the formation is carried along by
its leader, every follower turning where it is, and then turns about the leader to the new heading at a rate
every slot can fly. The metrics (``metrics.py``) place the slots with the same heading.

**Laws.** A multirotor flies a :class:`~imflysim.swarm.actions.PositionSetpoint` (``p*``
with ``v*`` as feed-forward; its autopilot closes the loop) or a velocity setpoint
``v* + k_p (p* − p)`` within its speed limits. A fixed wing flies a
:class:`~imflysim.swarm.actions.GuidanceSetpoint`: course ``χ_s + atan(e_cross / L)`` about
the slot's course ``χ_s`` with a look-ahead ``L`` no shorter than its turn radius at the
bank limit (so the turns it asks for are ones it can fly), groundspeed
``|v*| + k_along·e_along`` (faster when behind its slot), turned into airspeed with the
wind estimate and held within its airspeed limits, and the slot's altitude.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from imflysim.schema.swarm import FormationControl
from imflysim.swarm.actions import GuidanceSetpoint, Notice, PositionSetpoint, VelocitySetpoint
from imflysim.swarm.beacon import ReferenceEstimate, StateBeacon

GRAVITY_MPS2 = 9.80665
MOVING_MPS = 1.0
"""Above this groundspeed a formation's heading is its leader's course, below it the leader's yaw."""
FIXED_WING_ROTATION_SPEED_MPS = 3.0
"""The default ``rotation_speed_mps`` of a fixed-wing formation: the follower's default airspeeds (14–24 m/s,
18 cruise) leave 4 m/s below and 6 m/s above the formation's speed; 3 m/s keeps the rest for the wind and the
along-track correction."""


class MultirotorOutput(enum.StrEnum):
    POSITION = "position"
    VELOCITY = "velocity"


def wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


def formation_heading(velocity_ned_mps, yaw_rad: float) -> float:
    """The heading a leader gives its formation: its course when moving, its yaw when (nearly) still."""
    vn, ve = velocity_ned_mps[0], velocity_ned_mps[1]
    return math.atan2(ve, vn) if math.hypot(vn, ve) > MOVING_MPS else yaw_rad


def formation_heading_array(velocity_ned_mps: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """:func:`formation_heading` of rows (n, 3) and (n,)."""
    v = np.asarray(velocity_ned_mps, dtype=float)
    moving = np.hypot(v[:, 0], v[:, 1]) > MOVING_MPS
    return np.where(moving, np.arctan2(v[:, 1], v[:, 0]), yaw_rad)


def predict(ref: ReferenceEstimate, time_s: float) -> ReferenceEstimate:
    """``ref`` carried to ``time_s`` at constant speed and turn rate (the arc, in the horizontal)."""
    dt = time_s - ref.time_s
    if dt == 0.0:
        return ref
    w = ref.turn_rate_radps
    vn, ve, vd = ref.velocity_ned_mps
    a = w * dt
    if abs(a) < 1e-6:
        dn, de = vn * dt, ve * dt
    else:  # integrate the velocity turning at w: ∫ R(w t) v dt
        s, c = math.sin(a), math.cos(a)
        dn = (vn * s - ve * (1 - c)) / w
        de = (ve * s + vn * (1 - c)) / w
    c, s = math.cos(a), math.sin(a)
    n, e, d = ref.position_ned_m
    return ReferenceEstimate(
        (n + dn, e + de, d + vd * dt),
        (c * vn - s * ve, s * vn + c * ve, vd),
        wrap(ref.heading_rad + a),
        w,
        time_s,
        ref.info_time_s,
    )


def leader_reference(beacon: StateBeacon) -> ReferenceEstimate:
    """The reference a leader's beacon gives (the leader sits at slot 0), as of its send time."""
    return ReferenceEstimate(
        beacon.position_ned_m,
        beacon.velocity_ned_mps,
        beacon.heading_rad,
        beacon.turn_rate_radps,
        beacon.time_s,
        beacon.time_s,
    )


class ReferenceTracker:
    """One follower's view of its formation's reference, from the beacons it hears."""

    def __init__(
        self,
        leader_id: str,
        control: FormationControl = FormationControl.LEADER_FOLLOWER,
        lost_timeout_s: float = 3.0,
        neighbour_timeout_s: float = 1.0,
        consensus_gain_per_s: float = 4.0,
        leader_weight: float = 4.0,
        freshness_s: float = 0.15,
    ):
        if not lost_timeout_s > 0 or not neighbour_timeout_s > 0:
            raise ValueError("lost_timeout_s and neighbour_timeout_s must be positive")
        self.leader_id = leader_id
        self.control = FormationControl(control)
        self.lost_timeout_s = float(lost_timeout_s)
        self.neighbour_timeout_s = float(neighbour_timeout_s)
        self.consensus_gain_per_s = float(consensus_gain_per_s)
        self.leader_weight = float(leader_weight)
        self.freshness_s = float(freshness_s)
        """Consensus: estimates whose leader information is older than the freshest heard by more than this are
        left out of the mean."""
        self.estimate: ReferenceEstimate | None = None
        """The latest estimate, whatever the age of its information."""
        self.started_s: float | None = None
        """The first :meth:`update`: until the first leader information, the lost-leader clock runs from it."""
        self._heard: dict[str, StateBeacon] = {}

    def hear(self, sender_id: str, beacon: StateBeacon) -> None:
        """A beacon from ``sender_id`` (an older one than already heard from it is ignored)."""
        known = self._heard.get(sender_id)
        if known is None or beacon.time_s >= known.time_s:
            self._heard[sender_id] = beacon

    def leader_beacon(self) -> StateBeacon | None:
        return self._heard.get(self.leader_id)

    def info_time_s(self) -> float | None:
        """Simulated time of the newest leader information this follower has (``None``: none yet)."""
        if self.control is FormationControl.LEADER_FOLLOWER:
            leader = self._heard.get(self.leader_id)
            return None if leader is None else leader.time_s
        return None if self.estimate is None else self.estimate.info_time_s

    def lost(self, time_s: float) -> bool:
        """Whether the leader is lost: no leader information for ``lost_timeout_s`` (counted from the first
        :meth:`update` while none ever came, so a follower waits for its first beacons before it gives up)."""
        info = self.info_time_s()
        since = info if info is not None else self.started_s
        return since is not None and time_s - since > self.lost_timeout_s

    def update(self, time_s: float) -> ReferenceEstimate | None:
        """The reference at ``time_s``, or ``None`` while there is none (not heard yet, or lost: :meth:`lost`)."""
        if self.started_s is None:
            self.started_s = time_s
        leader = self._heard.get(self.leader_id)
        if self.control is FormationControl.LEADER_FOLLOWER:
            if leader is None or time_s - leader.time_s > self.lost_timeout_s:
                return None
            self.estimate = predict(leader_reference(leader), time_s)
            return self.estimate
        return self._consensus(time_s, leader)

    def _consensus(self, time_s: float, leader: StateBeacon | None) -> ReferenceEstimate | None:
        sources: list[tuple[float, ReferenceEstimate]] = []
        if leader is not None and time_s - leader.time_s <= self.neighbour_timeout_s:
            sources.append((self.leader_weight, leader_reference(leader)))
        for sender, b in self._heard.items():
            ref = b.reference
            if sender == self.leader_id or ref is None or b.holding:
                continue
            if time_s - b.time_s > self.neighbour_timeout_s or time_s - ref.info_time_s > self.lost_timeout_s:
                continue
            sources.append((1.0, ref))  # the sender's estimate as of its send time
        if sources:
            info = max(r.info_time_s for _, r in sources)
            # only the estimates resting on the freshest leader information count: an older one, predicted, lags
            # in every change of speed or turn, and averaging it in would pass that lag down the graph
            fresh = [(w, r) for w, r in sources if r.info_time_s >= info - self.freshness_s]
            target = _weighted_mean([(w, predict(r, time_s)) for w, r in fresh], time_s, info)
            if self.estimate is None or time_s - self.estimate.info_time_s > self.lost_timeout_s:
                self.estimate = target
            else:
                own = predict(self.estimate, time_s)
                beta = 1.0 - math.exp(-self.consensus_gain_per_s * max(0.0, time_s - self.estimate.time_s))
                self.estimate = _blend(own, target, beta, max(info, own.info_time_s))
        if self.estimate is None or time_s - self.estimate.info_time_s > self.lost_timeout_s:
            return None
        self.estimate = predict(self.estimate, time_s)  # nothing heard: the estimate carries on
        return self.estimate


def _weighted_mean(items: list[tuple[float, ReferenceEstimate]], time_s: float, info_s: float) -> ReferenceEstimate:
    total = sum(w for w, _ in items)
    p = [sum(w * r.position_ned_m[k] for w, r in items) / total for k in range(3)]
    v = [sum(w * r.velocity_ned_mps[k] for w, r in items) / total for k in range(3)]
    h0 = items[0][1].heading_rad
    h = wrap(h0 + sum(w * wrap(r.heading_rad - h0) for w, r in items) / total)
    rate = sum(w * r.turn_rate_radps for w, r in items) / total
    return ReferenceEstimate(tuple(p), tuple(v), h, rate, time_s, info_s)


def _blend(a: ReferenceEstimate, b: ReferenceEstimate, beta: float, info_s: float) -> ReferenceEstimate:
    p = tuple(x + beta * (y - x) for x, y in zip(a.position_ned_m, b.position_ned_m))
    v = tuple(x + beta * (y - x) for x, y in zip(a.velocity_ned_mps, b.velocity_ned_mps))
    h = wrap(a.heading_rad + beta * wrap(b.heading_rad - a.heading_rad))
    rate = a.turn_rate_radps + beta * (b.turn_rate_radps - a.turn_rate_radps)
    return ReferenceEstimate(p, v, h, rate, a.time_s, info_s)


def rotation_speed_of(rotation_speed_mps: float | None, fixed_wing: bool) -> float | None:
    """The formation's rotation speed: the scenario's, or the vehicle's default (``None``: rigid)."""
    if rotation_speed_mps is not None:
        return float(rotation_speed_mps)
    return FIXED_WING_ROTATION_SPEED_MPS if fixed_wing else None


def rotation_rate_limit_radps(slots_frd_m, rotation_speed_mps: float | None) -> float:
    """How fast the formation may turn about its leader (rad/s) so that no slot moves faster than
    ``rotation_speed_mps`` about it (``inf``: rigid, or every slot at the leader's place)."""
    if rotation_speed_mps is None:
        return math.inf
    frd = np.asarray(slots_frd_m, dtype=float).reshape(-1, 3)
    reach_m = float(np.max(np.hypot(frd[:, 0], frd[:, 1]))) if len(frd) else 0.0
    return math.inf if reach_m < 1e-6 else float(rotation_speed_mps) / reach_m


class FormationHeading:
    """The heading a formation's slots are placed with: the leader's formation heading, followed at most at
    ``max_rate_radps`` (module docstring, "Turning formations"). With ``inf`` it is the leader's, exactly."""

    def __init__(self, max_rate_radps: float = math.inf):
        self.max_rate_radps = float(max_rate_radps)
        self.heading_rad: float | None = None
        self.rate_radps = 0.0
        """How fast the slots turn about the leader now."""
        self.time_s = -math.inf

    def update(self, time_s: float, leader_heading_rad: float, leader_turn_rate_radps: float = 0.0) -> float:
        """The heading at ``time_s``, the leader's being ``leader_heading_rad`` (turning at the given rate)."""
        limit = self.max_rate_radps
        if self.heading_rad is None or not math.isfinite(limit):
            self.heading_rad = leader_heading_rad
            self.rate_radps = max(-limit, min(limit, leader_turn_rate_radps))
        else:
            reach = limit * max(0.0, time_s - self.time_s)
            behind = wrap(leader_heading_rad - self.heading_rad)
            if abs(behind) <= reach:
                self.heading_rad = leader_heading_rad
                self.rate_radps = max(-limit, min(limit, leader_turn_rate_radps))
            else:
                self.heading_rad = wrap(self.heading_rad + math.copysign(reach, behind))
                self.rate_radps = math.copysign(limit, behind)
        self.time_s = time_s
        return self.heading_rad


@dataclass(frozen=True)
class SlotTarget:
    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    heading_rad: float


def slot_target(
    ref: ReferenceEstimate, slot_frd_m, heading_rad: float | None = None, rotation_rate_radps: float | None = None
) -> SlotTarget:
    """Where slot ``slot_frd_m`` is, and how it moves, for reference ``ref`` (the slots placed with
    ``heading_rad`` turning at ``rotation_rate_radps``, a :class:`FormationHeading`'s; default the reference's)."""
    f, r, d = slot_frd_m
    heading = ref.heading_rad if heading_rad is None else heading_rad
    c, s = math.cos(heading), math.sin(heading)
    on, oe = c * f - s * r, s * f + c * r
    n, e, dd = ref.position_ned_m
    vn, ve, vd = ref.velocity_ned_mps
    w = ref.turn_rate_radps if rotation_rate_radps is None else rotation_rate_radps
    return SlotTarget((n + on, e + oe, dd + d), (vn - w * oe, ve + w * on, vd), heading)


@dataclass(frozen=True)
class MultirotorLimits:
    max_speed_mps: float = 12.0
    """Horizontal (PX4 MPC_XY_VEL_MAX)."""
    max_climb_mps: float = 3.0
    """Vertical (MPC_Z_VEL_MAX_UP)."""
    position_gain_per_s: float = 0.95
    """Velocity mode: the position error's gain (PX4 MPC_XY_P)."""


def multirotor_setpoint(
    target: SlotTarget,
    position_ned_m,
    output: MultirotorOutput = MultirotorOutput.POSITION,
    limits: MultirotorLimits = MultirotorLimits(),
) -> PositionSetpoint | VelocitySetpoint:
    """The setpoint that flies a multirotor to and with its slot."""
    if output is MultirotorOutput.POSITION:
        return PositionSetpoint(target.position_ned_m, target.velocity_ned_mps, target.heading_rad)
    k = limits.position_gain_per_s
    v = [target.velocity_ned_mps[i] + k * (target.position_ned_m[i] - position_ned_m[i]) for i in range(3)]
    h = math.hypot(v[0], v[1])
    if h > limits.max_speed_mps:
        v[0] *= limits.max_speed_mps / h
        v[1] *= limits.max_speed_mps / h
    v[2] = max(-limits.max_climb_mps, min(limits.max_climb_mps, v[2]))
    return VelocitySetpoint(tuple(v), target.heading_rad)


@dataclass(frozen=True)
class FixedWingLimits:
    min_airspeed_mps: float = 14.0
    cruise_airspeed_mps: float = 18.0
    max_airspeed_mps: float = 24.0
    max_bank_deg: float = 35.0
    """PX4 FW_R_LIM."""
    along_gain_per_s: float = 0.15
    """Groundspeed added per metre behind the slot."""
    lookahead_s: float = 3.0
    """The cross-track look-ahead, in seconds of flight (never shorter than the turn radius)."""

    def turn_radius_m(self, airspeed_mps: float) -> float:
        return airspeed_mps**2 / (GRAVITY_MPS2 * math.tan(math.radians(self.max_bank_deg)))


def fixed_wing_setpoint(
    target: SlotTarget, position_ned_m, limits: FixedWingLimits = FixedWingLimits(), wind_ned_mps=(0.0, 0.0, 0.0)
) -> GuidanceSetpoint:
    """The airspeed, course and altitude that fly a fixed wing to and with its slot."""
    tvn, tve = target.velocity_ned_mps[0], target.velocity_ned_mps[1]
    slot_speed = math.hypot(tvn, tve)
    chi_s = math.atan2(tve, tvn) if slot_speed > MOVING_MPS else target.heading_rad
    en = target.position_ned_m[0] - position_ned_m[0]
    ee = target.position_ned_m[1] - position_ned_m[1]
    c, s = math.cos(chi_s), math.sin(chi_s)
    along, cross = en * c + ee * s, -en * s + ee * c
    speed = max(slot_speed, limits.min_airspeed_mps)
    lookahead = max(limits.lookahead_s * speed, limits.turn_radius_m(speed))
    course = wrap(chi_s + math.atan2(cross, lookahead))
    ground = slot_speed + limits.along_gain_per_s * along
    # the air velocity that gives that groundspeed along the commanded course
    wn, we = wind_ned_mps[0], wind_ned_mps[1]
    an, ae = ground * math.cos(course) - wn, ground * math.sin(course) - we
    airspeed = math.hypot(an, ae) if ground > 0 else 0.0
    airspeed = max(limits.min_airspeed_mps, min(limits.max_airspeed_mps, airspeed))
    return GuidanceSetpoint(airspeed, course, target.position_ned_m[2])


class FormationEvent(enum.StrEnum):
    LEADER_LOST = "leader_lost"
    """No leader information for the lost-leader timeout: the follower holds (or loiters)."""
    REJOINED = "rejoined"
    """Leader information again (or a Resume command): the follower flies back to its slot."""
    SHAPE_CHANGED = "shape_changed"
    CHANGE_REFUSED = "change_refused"
    """A shape change that could not be made (an unknown shape, user slots missing): nothing changed."""
    BAD_BEACON = "bad_beacon"
    """A message claimed to be a beacon and was not a valid one (reported once)."""


@dataclass(frozen=True)
class FormationNotice(Notice):
    """What a formation follower reports (an :class:`~imflysim.swarm.actions.Notice`, typed)."""

    event: FormationEvent = FormationEvent.LEADER_LOST
    slot: int = -1
    """The follower's slot after the event."""
