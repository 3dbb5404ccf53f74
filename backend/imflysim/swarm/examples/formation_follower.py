"""The formation follower: an onboard algorithm that keeps its node in its slot of the group's formation.

Every member sends a state beacon (``swarm/beacon.py``) to its group (a group multicast) at the
formation's ``beacon_rate_hz``. The leader (slot 0) flies whatever it was told (its mission, an
operator's commands) and only beacons. A follower estimates the formation reference from
the beacons delivered to it (``swarm/formation.py``: leader–follower or consensus), puts
its slot there and flies it: a multirotor through position (or velocity) setpoints, a
fixed wing through airspeed, course and altitude. It asks for Offboard once it has
streamed two setpoints, at the start and after every re-join, and otherwise leaves the
autopilot's mode alone: an operator who switches it out of Offboard keeps it out until a
:class:`~imflysim.swarm.observation.Resume`. With no leader information for
``lost_leader_timeout_s`` it asks for Hold (a multirotor hovers, a fixed wing loiters) and
reports :attr:`FormationEvent.LEADER_LOST`; when information comes back it re-joins and
reports :attr:`FormationEvent.REJOINED`. Shape changes come from the scenario's
``formation.changes`` (at their times) or a :class:`~imflysim.swarm.observation.SetFormation`
command; slots are reassigned from the old slots (``swarm/assignment.py``), so every member
computes the same assignment without talking.

Slots start in group order (the k-th node in slot k), the leader in slot 0.
"""

from __future__ import annotations

import enum
import math

from pydantic import Field

from imflysim.autopilot.interface import FlightMode
from imflysim.datalink.messages import MessageKind
from imflysim.schema.base import Strict
from imflysim.schema.swarm import FormationControl, FormationShape, FormationSpec
from imflysim.swarm.actions import Actions, NoticeLevel, Send, SetMode
from imflysim.swarm.algorithm import OnboardAlgorithm, OnboardContext, VehicleKind
from imflysim.swarm.assignment import assign_slots
from imflysim.swarm.beacon import BeaconError, ReferenceEstimate, StateBeacon, decode, encode, is_beacon
from imflysim.swarm.formation import (
    FixedWingLimits,
    FormationEvent,
    FormationHeading,
    FormationNotice,
    MultirotorLimits,
    MultirotorOutput,
    ReferenceTracker,
    fixed_wing_setpoint,
    formation_heading,
    multirotor_setpoint,
    predict,
    rotation_rate_limit_radps,
    rotation_speed_of,
    slot_target,
    wrap,
)
from imflysim.swarm.observation import Observation, Resume, SetFormation
from imflysim.swarm.shapes import Slots, shape_slots

_EPS_S = 1e-9
MAX_TURN_RATE_RADPS = 2.0
"""The turn-rate estimate is held within this (a heading that flips from yaw to course when a vehicle starts
moving is not a turn)."""


class FollowerPhase(enum.StrEnum):
    """Where a follower is; its transitions are all in :meth:`FormationFollower.step`."""

    JOINING = "joining"
    """Streaming setpoints to its slot and asking for Offboard (at the start, after a re-join or a shape change)."""
    FLYING = "flying"
    """In Offboard, flying its slot; an operator's mode change is left alone until a Resume."""
    HOLDING = "holding"
    """Lost its leader: in Hold (a multirotor hovers, a fixed wing loiters) until leader information comes back."""


class FollowerConfig(Strict):
    """Tuning of the formation follower (the formation itself is the group's ``formation`` block)."""

    multirotor_output: MultirotorOutput = MultirotorOutput.POSITION
    neighbour_timeout_s: float = Field(1.0, gt=0.0, le=60.0)
    """Consensus: a neighbour's beacon older than this no longer counts."""
    consensus_gain_per_s: float = Field(4.0, gt=0.0, le=100.0)
    consensus_freshness_s: float = Field(0.15, ge=0.0, le=60.0)
    """Consensus: estimates resting on leader information older than the freshest by more than this are left out."""
    consensus_neighbours: int = Field(6, ge=1, le=10_000)
    """Consensus: how many members, nearest to its slot, a follower listens to (the leader besides); the others'
    beacons are not decoded, so a step costs the same in a group of 14 or 100 (docs/swarm.md)."""
    leader_weight: float = Field(4.0, gt=0.0, le=1000.0)
    max_speed_mps: float = Field(12.0, gt=0.0, le=100.0)
    max_climb_mps: float = Field(3.0, gt=0.0, le=50.0)
    min_airspeed_mps: float = Field(14.0, gt=0.0, le=300.0)
    max_airspeed_mps: float = Field(24.0, gt=0.0, le=300.0)
    max_bank_deg: float = Field(35.0, gt=0.0, lt=90.0)
    along_gain_per_s: float = Field(0.15, gt=0.0, le=10.0)
    lookahead_s: float = Field(3.0, gt=0.0, le=60.0)
    offboard_retry_s: float = Field(1.0, gt=0.0, le=60.0)
    """How often to ask for Offboard again while the autopilot has not switched."""
    wind_tau_s: float = Field(5.0, gt=0.0, le=600.0)
    """Fixed wing: the time constant of the wind estimate (ground velocity minus airspeed along the heading)."""
    turn_rate_tau_s: float = Field(0.5, gt=0.0, le=10.0)
    """Leader: the time constant of its turn-rate estimate."""


class FormationFollower(OnboardAlgorithm):
    Config = FollowerConfig

    def __init__(self, context: OnboardContext):
        super().__init__(context)
        spec = context.formation
        if not isinstance(spec, FormationSpec):
            raise ValueError("the formation follower needs the group's formation block (groups[i].formation)")
        cfg: FollowerConfig = context.config if isinstance(context.config, FollowerConfig) else FollowerConfig()
        if cfg.min_airspeed_mps >= cfg.max_airspeed_mps:
            raise ValueError(
                f"min_airspeed_mps {cfg.min_airspeed_mps} must be below max_airspeed_mps {cfg.max_airspeed_mps}"
            )
        self.cfg = cfg
        self.spec = spec
        self.members = context.group_node_ids
        self.leader_id = spec.leader or self.members[0]
        self.is_leader = context.node_id == self.leader_id
        order = [self.leader_id] + [m for m in self.members if m != self.leader_id]
        self.slot_of: dict[str, int] = {m: k for k, m in enumerate(order)}
        self.shape = FormationShape(spec.shape)
        self.spacing_m = spec.spacing_m
        self.vertical_separation_m = spec.vertical_separation_m
        self.user_slots = None if spec.slots is None else [(s.forward_m, s.right_m, s.down_m) for s in spec.slots]
        self.slots: Slots = shape_slots(
            self.shape, len(self.members), self.spacing_m, self.vertical_separation_m, self.user_slots
        )
        self.pending_changes = list(spec.changes)
        self.rotation_speed_mps = rotation_speed_of(spec.rotation_speed_mps, context.vehicle is VehicleKind.FIXED_WING)
        self.formation_heading = FormationHeading(rotation_rate_limit_radps(self.slots.frd_m, self.rotation_speed_mps))
        """The heading the slots are placed with (``formation.py``, "Turning formations")."""
        self.tracker = ReferenceTracker(
            self.leader_id,
            spec.control,
            spec.lost_leader_timeout_s,
            cfg.neighbour_timeout_s,
            cfg.consensus_gain_per_s,
            cfg.leader_weight,
            cfg.consensus_freshness_s,
        )
        self.mr_limits = MultirotorLimits(cfg.max_speed_mps, cfg.max_climb_mps)
        self.fw_limits = FixedWingLimits(
            cfg.min_airspeed_mps,
            (cfg.min_airspeed_mps + cfg.max_airspeed_mps) / 2,
            cfg.max_airspeed_mps,
            cfg.max_bank_deg,
            cfg.along_gain_per_s,
            cfg.lookahead_s,
        )
        self.beacon_period_s = 1.0 / spec.beacon_rate_hz
        self.next_beacon_s = -math.inf
        self.phase = FollowerPhase.JOINING
        self.listen_to: frozenset[str] = frozenset()
        """The members whose beacons this node decodes (:meth:`_neighbours`)."""
        self._neighbours()
        self.streamed = 0
        self.last_offboard_request_s = -math.inf
        self.bad_beacons = 0
        self.heading_rad: float | None = None
        self.heading_time_s = -math.inf
        self.turn_rate_radps = 0.0
        self.reference: ReferenceEstimate | None = None
        self.wind_ned_mps = (0.0, 0.0, 0.0)
        """Fixed wing: the wind estimate the guidance turns groundspeed into airspeed with."""
        self.wind_time_s = -math.inf

    @property
    def slot(self) -> int:
        return self.slot_of[self.context.node_id]

    def step(self, obs: Observation) -> Actions:
        t = obs.time_s
        notices = []
        while self.pending_changes and self.pending_changes[0].at_s <= t + _EPS_S:
            change = self.pending_changes.pop(0)
            slots = None if change.slots is None else tuple((s.forward_m, s.right_m, s.down_m) for s in change.slots)
            notices.append(
                self._reshape(SetFormation(change.shape, change.spacing_m, change.vertical_separation_m, slots))
            )
        for command in obs.commands:
            match command:
                case SetFormation():
                    notices.append(self._reshape(command))
                case Resume():
                    if not self.is_leader and (
                        self.phase is FollowerPhase.HOLDING or obs.own.mode is not FlightMode.OFFBOARD
                    ):
                        notices.append(
                            FormationNotice(
                                "resume: flying back to the slot", event=FormationEvent.REJOINED, slot=self.slot
                            )
                        )
                        self.phase = FollowerPhase.JOINING
        for d in obs.messages_from(self.listen_to):  # the others' beacons are not decoded (leader-follower:
            if not is_beacon(d.payload):  # only the leader's)
                continue
            try:
                self.tracker.hear(d.sender, decode(d.payload))
            except BeaconError as exc:
                self.bad_beacons += 1
                if self.bad_beacons == 1:
                    notices.append(
                        FormationNotice(
                            f"bad beacon from {d.sender}: {exc}",
                            NoticeLevel.WARNING,
                            event=FormationEvent.BAD_BEACON,
                            slot=self.slot,
                        )
                    )
        own = obs.own
        self._track_heading(t, own)
        self._track_wind(t, own)
        if self.is_leader:
            return Actions(messages=self._beacon(t, own), notices=tuple(notices))
        ref = self.tracker.update(t)
        self.reference = ref
        commands = []
        setpoint = None
        if ref is None:
            if self.phase is not FollowerPhase.HOLDING and self.tracker.lost(t):
                self.phase = FollowerPhase.HOLDING
                commands.append(SetMode(FlightMode.HOLD))
                notices.append(
                    FormationNotice(
                        f"no leader information for {self.spec.lost_leader_timeout_s:g} s: holding",
                        NoticeLevel.WARNING,
                        event=FormationEvent.LEADER_LOST,
                        slot=self.slot,
                    )
                )
                self.streamed = 0
        else:
            if self.phase is FollowerPhase.HOLDING:
                self.phase = FollowerPhase.JOINING
                notices.append(
                    FormationNotice(
                        "leader information again: re-joining", event=FormationEvent.REJOINED, slot=self.slot
                    )
                )
            heading = self.formation_heading.update(t, ref.heading_rad, ref.turn_rate_radps)
            target = slot_target(ref, self.slots.frd_m[self.slot], heading, self.formation_heading.rate_radps)
            if self.context.vehicle is VehicleKind.FIXED_WING:
                setpoint = fixed_wing_setpoint(target, own.position_ned_m, self.fw_limits, self.wind_ned_mps)
            else:
                setpoint = multirotor_setpoint(target, own.position_ned_m, self.cfg.multirotor_output, self.mr_limits)
            self.streamed += 1
            if self.phase is FollowerPhase.JOINING:
                if own.mode is FlightMode.OFFBOARD:
                    self.phase = FollowerPhase.FLYING
                elif self.streamed >= 2 and t - self.last_offboard_request_s >= self.cfg.offboard_retry_s - _EPS_S:
                    commands.append(SetMode(FlightMode.OFFBOARD))
                    self.last_offboard_request_s = t
        return Actions(setpoint, tuple(commands), self._beacon(t, own), tuple(notices))

    # -- inside
    def _reshape(self, command: SetFormation) -> FormationNotice:
        try:
            shape = FormationShape(command.shape) if command.shape is not None else self.shape
        except ValueError as exc:
            return FormationNotice(
                f"formation change refused: {exc}",
                NoticeLevel.WARNING,
                event=FormationEvent.CHANGE_REFUSED,
                slot=self.slot,
            )
        spacing = self.spacing_m if command.spacing_m is None else command.spacing_m
        vsep = self.vertical_separation_m if command.vertical_separation_m is None else command.vertical_separation_m
        user = self.user_slots if command.slots_frd_m is None else [tuple(s) for s in command.slots_frd_m]
        try:
            new = shape_slots(shape, len(self.members), spacing, vsep, user if shape is FormationShape.USER else None)
        except ValueError as exc:  # a bad command changes nothing
            return FormationNotice(
                f"formation change refused: {exc}",
                NoticeLevel.WARNING,
                event=FormationEvent.CHANGE_REFUSED,
                slot=self.slot,
            )
        moved = assign_slots(self.slots.frd_m, new.frd_m)
        self.slot_of = {m: int(moved[k]) for m, k in self.slot_of.items()}
        self.shape, self.spacing_m, self.vertical_separation_m, self.user_slots = shape, spacing, vsep, user
        self.slots = new
        self.formation_heading.max_rate_radps = rotation_rate_limit_radps(new.frd_m, self.rotation_speed_mps)
        self._neighbours()
        if self.phase is FollowerPhase.FLYING:
            self.phase = FollowerPhase.JOINING  # ask for Offboard again if an operator took it out
        return FormationNotice(
            f"formation {shape.value}, {spacing:g} m: slot {self.slot}",
            event=FormationEvent.SHAPE_CHANGED,
            slot=self.slot,
        )

    def _neighbours(self) -> None:
        """Leader-follower: the leader. Consensus: the leader and the ``consensus_neighbours`` members whose slots
        are nearest this node's (ties by slot number), so the graph follows the shape."""
        if self.spec.control is FormationControl.LEADER_FOLLOWER or self.is_leader:
            self.listen_to = frozenset([self.leader_id]) - {self.context.node_id}
            return
        own = self.slots.frd_m[self.slot]
        others = [m for m in self.members if m != self.context.node_id]
        others.sort(key=lambda m: (float(((self.slots.frd_m[self.slot_of[m]] - own) ** 2).sum()), self.slot_of[m]))
        self.listen_to = frozenset(others[: self.cfg.consensus_neighbours]) | {self.leader_id}

    def _track_wind(self, t: float, own) -> None:
        """The wind as ground velocity minus air velocity (airspeed along the heading), low-passed; a node
        without an airspeed reading keeps (0, 0)."""
        if not math.isfinite(own.airspeed_mps):
            return
        yaw = own.yaw_rad
        wn = own.velocity_ned_mps[0] - own.airspeed_mps * math.cos(yaw)
        we = own.velocity_ned_mps[1] - own.airspeed_mps * math.sin(yaw)
        dt = t - self.wind_time_s
        a = 1.0 if not math.isfinite(dt) else 1.0 - math.exp(-max(0.0, dt) / self.cfg.wind_tau_s)
        self.wind_ned_mps = (
            self.wind_ned_mps[0] + a * (wn - self.wind_ned_mps[0]),
            self.wind_ned_mps[1] + a * (we - self.wind_ned_mps[1]),
            0.0,
        )
        self.wind_time_s = t

    def _track_heading(self, t: float, own) -> None:
        heading = formation_heading(own.velocity_ned_mps, own.yaw_rad)
        if self.heading_rad is not None and t > self.heading_time_s:
            dt = t - self.heading_time_s
            rate = max(-MAX_TURN_RATE_RADPS, min(MAX_TURN_RATE_RADPS, wrap(heading - self.heading_rad) / dt))
            a = 1.0 - math.exp(-dt / self.cfg.turn_rate_tau_s)
            self.turn_rate_radps += a * (rate - self.turn_rate_radps)
        self.heading_rad, self.heading_time_s = heading, t

    def _beacon(self, t: float, own) -> tuple[Send, ...]:
        if t < self.next_beacon_s - _EPS_S:
            return ()
        periods = math.floor(t / self.beacon_period_s + 1e-6) + 1
        self.next_beacon_s = periods * self.beacon_period_s
        reference = None
        if self.spec.control is FormationControl.CONSENSUS:
            if self.is_leader:
                reference = ReferenceEstimate(
                    own.position_ned_m, own.velocity_ned_mps, self.heading_rad, self.turn_rate_radps, t, t
                )
            elif self.reference is not None:
                reference = predict(self.reference, t)
        beacon = StateBeacon(
            t,
            own.position_ned_m,
            own.velocity_ned_mps,
            self.heading_rad,
            self.turn_rate_radps,
            self.is_leader,
            self.phase is FollowerPhase.HOLDING,
            reference,
        )
        # to the group only: no one else decodes them (and a broadcast would reach every node on the channel)
        return (Send(encode(beacon), MessageKind.GROUP, self.context.group),)
