"""The swarm layer's coordinator side: what needs every node at once, judged at each snapshot.

:class:`SwarmCoordinator` lives with the :class:`~imflysim.sim.simulation.Simulation` (never in a
shard) and reads only snapshots and the shards' plain samples:

- **Detections.** Every onboard node with a camera (its group's first, ``DetectionSensor.from_camera``)
  gets the vehicles in its field of view and range from the snapshot (``swarm/detections.py``),
  handed to its shard with the next step (one snapshot old).
- **Engagements.** With an ``engagement`` section, :class:`~imflysim.swarm.engagement.Engagements`
  judges shots from the snapshot's truth in simulated time; a node hit is commanded to land
  (``on_hit: land``) or frozen and removed (``on_hit: remove``, the boundary's ``Freeze``) through the
  command queue, as every caller does.
- **Formation metrics.** Each group with a formation: every follower's distance from its slot, placed
  from the leader's true position and formation heading, with the group's current shape (the scenario's
  ``changes`` at their times, and ``POST /api/swarm/formation``), RMS over the formation, over time.

:meth:`SwarmCoordinator.observe` returns the snapshot's swarm events (``OnboardFault`` and the other
runner events from the shards, ``Shot``, ``NodeOut``, ``EngagementOver``, :class:`FormationChanged`);
they travel in :attr:`Snapshot.swarm_events` to the stream, the recording and REST.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
import threading
from dataclasses import dataclass

import numpy as np

from imflysim.autopilot import commands as ap
from imflysim.physics.fdm import FIELD_INDEX
from imflysim.schema.swarm import FormationShape, OnHit
from imflysim.sim.boundary import Freeze
from imflysim.sim.node import NodeStatus
from imflysim.sim.onboard import HaltOnboard, ToOnboard
from imflysim.swarm.algorithm import VehicleKind
from imflysim.swarm.assignment import assign_slots
from imflysim.swarm.detections import Detections, DetectionSensor, detect, node_keys
from imflysim.swarm.engagement import EngagementOver, Engagements, NodeOut, Shot
from imflysim.swarm.formation import FormationHeading, formation_heading, rotation_rate_limit_radps, rotation_speed_of
from imflysim.swarm.metrics import FormationMetrics, rms, slot_errors_m
from imflysim.swarm.observation import SetFormation
from imflysim.swarm.runner import OnboardFault
from imflysim.swarm.setup import VEHICLE_KINDS
from imflysim.swarm.shapes import shape_slots, slots_to_ned

log = logging.getLogger(__name__)

METRICS_PERIOD_S = 0.5
"""How often the formation metrics take a sample (simulated time)."""


@dataclass(frozen=True)
class FormationChanged:
    """Event: a group's formation changed shape or spacing (a scheduled change or an operator's)."""

    time_s: float
    group: str
    shape: str
    spacing_m: float
    vertical_separation_m: float
    source: str


@dataclass(frozen=True)
class FormationSample:
    """Event: one formation-metrics sample (every :data:`METRICS_PERIOD_S`): the RMS and each follower's error."""

    time_s: float
    group: str
    rms_m: float
    errors_m: tuple[float, ...]
    followers: tuple[str, ...]


ENGAGEMENT_EVENTS = (Shot, NodeOut, EngagementOver)


class FormationTrack:
    """One group's formation as the referee sees it: members, slots, the metrics series."""

    def __init__(self, group: str, members: list[int], member_ids: list[str], spec, fixed_wing: bool = False):
        self.group = group
        self.spec = spec
        leader_id = spec.leader or member_ids[0]
        order = [leader_id] + [m for m in member_ids if m != leader_id]
        index_of = dict(zip(member_ids, members))
        self.order_ids = order
        """Node ids in slot order at the start (the leader first)."""
        self.slot_of = {m: k for k, m in enumerate(order)}
        self.leader = index_of[leader_id]
        self.leader_id = leader_id
        self.index_of = index_of
        self.shape = FormationShape(spec.shape)
        self.spacing_m = float(spec.spacing_m)
        self.vertical_separation_m = float(spec.vertical_separation_m)
        self.user_slots = None if spec.slots is None else [(s.forward_m, s.right_m, s.down_m) for s in spec.slots]
        self.slots = shape_slots(self.shape, len(order), self.spacing_m, self.vertical_separation_m, self.user_slots)
        self.rotation_speed_mps = rotation_speed_of(spec.rotation_speed_mps, fixed_wing)
        self.heading = FormationHeading(rotation_rate_limit_radps(self.slots.frd_m, self.rotation_speed_mps))
        """The heading the slots are placed with, as the followers place them (``formation.py``, "Turning
        formations"), followed from the leader's truth at every sample."""
        self.pending = list(spec.changes)
        self.followers = [m for m in order if m != leader_id]
        self.metrics = FormationMetrics(self.followers)
        self.latest_errors_m = np.full(len(self.followers), math.nan)
        self.next_sample_s = 0.0

    def change(self, shape, spacing_m, vertical_separation_m, slots) -> None:
        """The same reassignment the followers make (``assignment.py``): from the old slots to the new shape."""
        shape = self.shape if shape is None else FormationShape(shape)
        spacing = self.spacing_m if spacing_m is None else float(spacing_m)
        vsep = self.vertical_separation_m if vertical_separation_m is None else float(vertical_separation_m)
        user = self.user_slots if slots is None else [tuple(s) for s in slots]
        new = shape_slots(shape, len(self.order_ids), spacing, vsep, user if shape is FormationShape.USER else None)
        moved = assign_slots(self.slots.frd_m, new.frd_m)
        self.slot_of = {m: int(moved[k]) for m, k in self.slot_of.items()}
        self.slots, self.shape, self.spacing_m, self.vertical_separation_m = new, shape, spacing, vsep
        self.user_slots = user
        self.heading.max_rate_radps = rotation_rate_limit_radps(new.frd_m, self.rotation_speed_mps)

    def follow_heading(self, time_s: float, snapshot) -> float:
        """Follow the leader's formation heading at this snapshot (every snapshot, as often as the followers
        do from the beacons: a rate-limited heading followed only at the metrics' samples drifts from theirs)."""
        v = snapshot.states[self.leader]
        vel = (v[FIELD_INDEX["vel_n_mps"]], v[FIELD_INDEX["vel_e_mps"]], v[FIELD_INDEX["vel_d_mps"]])
        return self.heading.update(time_s, formation_heading(vel, float(v[FIELD_INDEX["yaw_rad"]])))

    def sample(self, time_s: float, snapshot) -> None:
        pos = snapshot.ned_m
        v = snapshot.states[self.leader]
        vel = (v[FIELD_INDEX["vel_n_mps"]], v[FIELD_INDEX["vel_e_mps"]], v[FIELD_INDEX["vel_d_mps"]])
        yaw = float(v[FIELD_INDEX["yaw_rad"]])
        heading = self.heading.heading_rad
        if heading is None or self.heading.time_s < time_s:
            heading = self.follow_heading(time_s, snapshot)
        idx = np.array([self.index_of[m] for m in self.followers])
        slots = np.array([self.slots.frd_m[self.slot_of[m]] for m in self.followers])
        errors = slot_errors_m(pos, self.leader, vel, yaw, idx, slots, heading)
        errors[snapshot.status[idx] != NodeStatus.ACTIVE] = math.nan
        self.latest_errors_m = errors
        self.metrics.record(time_s, errors)

    def slot_positions_ned(self, snapshot) -> tuple[list[str], np.ndarray]:
        """The followers and where their slots are now (placed from the leader's true position and heading)."""
        v = snapshot.states[self.leader]
        vel = (v[FIELD_INDEX["vel_n_mps"]], v[FIELD_INDEX["vel_e_mps"]], v[FIELD_INDEX["vel_d_mps"]])
        heading = self.heading.heading_rad
        if heading is None or not math.isfinite(self.heading.max_rate_radps):  # rigid: the leader's heading now
            heading = formation_heading(vel, float(v[FIELD_INDEX["yaw_rad"]]))
        frd = np.array([self.slots.frd_m[self.slot_of[m]] for m in self.followers]).reshape(-1, 3)
        return list(self.followers), snapshot.ned_m[self.leader] + slots_to_ned(frd, heading)

    def view(self, snapshot, after_s: float = 0.0) -> dict:
        """``GET /api/swarm/formations`` of this group."""
        summary = self.metrics.summary(after_s)
        series = self.metrics.rms_series()
        return {
            "group": self.group,
            "shape": self.shape.value,
            "spacing_m": self.spacing_m,
            "vertical_separation_m": self.vertical_separation_m,
            "control": self.spec.control.value,
            "leader": self.leader_id,
            "slots": [
                {"node": m, "slot": self.slot_of[m], "frd_m": [float(c) for c in self.slots.frd_m[self.slot_of[m]]]}
                for m in self.order_ids
            ],
            "errors_m": {m: _num(e) for m, e in zip(self.followers, self.latest_errors_m)},
            "rms_m": _num(rms(self.latest_errors_m)),
            "summary": {
                "samples": summary.samples,
                "rms_m": _num(summary.rms_m),
                "max_rms_m": _num(summary.max_rms_m),
                "after_s": after_s,
            },
            "rms_series": [[float(t), _num(r)] for t, r in series[-600:]],
        }


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


class SwarmCoordinator:
    """See the module docstring. ``submit(node_index, command)`` queues a command at the next boundary."""

    def __init__(self, scenario, nodes, submit):
        self.scenario = scenario
        self.nodes = nodes
        self.submit = submit
        self.node_ids = [n.node_id for n in nodes]
        self.node_camps = [n.camp for n in nodes]
        self.keys = node_keys(self.node_ids)
        self._lock = threading.Lock()
        self.onboard_indices = np.array([], dtype=np.int64)
        self.formations: dict[str, FormationTrack] = {}
        self.engagements: Engagements | None = None
        self.events: list = []
        """Every swarm event of the run, in order (the scoreboard's and the summary's source)."""
        self.onboard_state: dict[int, object] = {}
        """Node index → its runner's latest statistics (``RunnerStats``)."""
        self.faults: dict[int, object] = {}
        """Node index → its latest ``OnboardFault``."""
        self._out: set[int] = set()
        self.pending_detections: dict[int, tuple] = {}
        index = {n.node_id: n.index for n in nodes}
        onboard_groups = []
        sensors: list[tuple[np.ndarray, DetectionSensor]] = []
        for g in scenario.groups:
            ids = g.node_ids()
            if g.onboard is None and g.formation is None:
                continue
            onboard_groups.append(g)
            members = [index[i] for i in ids]
            if g.formation is not None:
                fixed_wing = VEHICLE_KINDS.get(nodes[members[0]].vehicle_type) is VehicleKind.FIXED_WING
                self.formations[g.name] = FormationTrack(g.name, members, ids, g.formation, fixed_wing)
            if g.cameras:  # a group without a camera detects nothing
                sensors.append((np.array(members, dtype=np.int64), DetectionSensor.from_camera(g.cameras[0])))
        self.detectors = sensors
        if onboard_groups:
            self.onboard_indices = np.array([index[i] for g in onboard_groups for i in g.node_ids()], dtype=np.int64)
        if scenario.engagement is not None:
            self.engagements = Engagements(scenario.engagement, self.node_ids, self.node_camps, scenario.seed)

    @property
    def active(self) -> bool:
        return len(self.onboard_indices) > 0 or self.engagements is not None

    # -- the step's inputs
    def detections_for(self, shard_indices: list[np.ndarray]) -> list[dict | None]:
        """Node index → its detections (from the previous snapshot), for each shard (its node indices)."""
        detections, self.pending_detections = self.pending_detections, {}
        if not detections:
            return [None] * len(shard_indices)
        if len(shard_indices) == 1:
            return [detections]
        out: list[dict | None] = []
        for indices in shard_indices:
            mine = set(np.asarray(indices).tolist())
            out.append({i: d for i, d in detections.items() if i in mine} or None)
        return out

    # -- after each snapshot
    def observe(self, snapshot, samples) -> tuple:
        """Judge one snapshot (see the module docstring); returns its swarm events."""
        t = snapshot.time_s
        events: list = []
        for s in samples:
            for index, event in s.onboard_events:
                events.append(event)
                if isinstance(event, OnboardFault):
                    self.faults[index] = event
                    log.warning(
                        "%s: onboard algorithm %s at %.2f s: %s; the node goes to %s\n%s",
                        event.node_id,
                        event.kind.value,
                        event.time_s,
                        event.message,
                        event.safe_mode.value,
                        event.traceback,
                    )
            for status in s.onboard:
                self.onboard_state[status.node_index] = status.stats
        if self.detectors:
            self.pending_detections = self._detections(snapshot)
        with self._lock:
            for track in self.formations.values():
                while track.pending and track.pending[0].at_s <= t + 1e-9:
                    c = track.pending.pop(0)
                    slots = None if c.slots is None else [(s.forward_m, s.right_m, s.down_m) for s in c.slots]
                    track.change(c.shape, c.spacing_m, c.vertical_separation_m, slots)
                    events.append(self._changed(t, track, "scenario"))
                if math.isfinite(track.heading.max_rate_radps):
                    track.follow_heading(t, snapshot)
                if t >= track.next_sample_s - 1e-9:
                    track.next_sample_s = t + METRICS_PERIOD_S
                    track.sample(t, snapshot)
                    errors = tuple(float(e) for e in track.latest_errors_m)
                    events.append(
                        FormationSample(t, track.group, rms(track.latest_errors_m), errors, tuple(track.followers))
                    )
        if self.engagements is not None and not self.engagements.over:
            for k in np.nonzero(snapshot.status != NodeStatus.ACTIVE)[0].tolist():
                if k not in self._out and self.engagements.alive[k]:
                    self.engagements.remove(self.node_ids[k])
            with self._lock:  # REST reads the scoreboard from another thread
                judged = self.engagements.step(t, snapshot.ned_m, snapshot.quat_wxyz)
                limit = self.scenario.engagement.time_limit_s
                if limit is not None and t >= limit and not self.engagements.over:
                    judged += self.engagements.finish(t)
            for e in judged:
                if isinstance(e, NodeOut):
                    self._take_out(e)
            events.extend(judged)
        if events:
            self.events.extend(events)
        return tuple(events)

    def events_after(self, seq: int) -> tuple[int, list]:
        """The events after the first ``seq`` of the run, and how many there are now (the stream's cursor)."""
        events = self.events[seq:]
        return seq + len(events), events

    def finish(self, time_s: float) -> tuple:
        """The end of a run: judge the engagement if it is still open."""
        if self.engagements is None or self.engagements.over:
            return ()
        judged = self.engagements.finish(time_s)
        self.events.extend(judged)
        return judged

    def _detections(self, snapshot) -> dict[int, tuple]:
        alive = snapshot.status == NodeStatus.ACTIVE
        out: dict[int, tuple] = {}
        for members, sensor in self.detectors:
            found: Detections = detect(
                snapshot.ned_m,
                snapshot.quat_wxyz,
                members,
                sensor,
                snapshot.time_s,
                self.scenario.seed,
                self.keys,
                alive,
            )
            if len(found):
                for i in np.unique(found.observer).tolist():
                    out[int(i)] = found.observation(int(i), self.node_ids, self.node_camps)
        return out

    def _take_out(self, event: NodeOut) -> None:
        k = self.node_ids.index(event.node)
        self._out.add(k)
        try:
            self.submit(k, HaltOnboard())  # its companion computer is out with it: no more beacons
            if event.on_hit is OnHit.LAND:
                self.submit(k, ap.Land())
            else:
                self.submit(k, Freeze(f"hit by {', '.join(event.by)}"))
        except Exception:  # the engagement goes on whatever the node does
            log.exception("taking %s out failed", event.node)

    def _changed(self, t: float, track: FormationTrack, source: str) -> FormationChanged:
        return FormationChanged(t, track.group, track.shape.value, track.spacing_m, track.vertical_separation_m, source)

    # -- operators
    def set_formation(self, group: str, command: SetFormation, time_s: float, source: str = "api") -> FormationChanged:
        """Send every member of ``group`` the change and follow it in the metrics (``KeyError``: no such formation)."""
        track = self.formations[group]
        with self._lock:
            track.change(command.shape, command.spacing_m, command.vertical_separation_m, command.slots_frd_m)
            event = self._changed(time_s, track, source)
            self.events.append(event)
        for node_id in track.order_ids:
            self.submit(track.index_of[node_id], ToOnboard(command))
        return event

    def formations_view(self, snapshot, after_s: float = 0.0, groups=None) -> list[dict]:
        with self._lock:
            return [
                t.view(snapshot, after_s) for name, t in self.formations.items() if groups is None or name in groups
            ]

    def formation_summary(self, after_s: float) -> dict[str, float]:
        """Group → RMS slot error over followers and time since ``after_s`` (the run summary's figure)."""
        with self._lock:
            return {name: t.metrics.summary(after_s).rms_m for name, t in self.formations.items()}

    def score(self, camp: str | None = None) -> dict | None:
        """``GET /api/referee/score``: the scoreboard and the result so far (``None``: no engagement). With
        ``camp``, the event log holds only the shots and losses that camp's nodes took part in."""
        e = self.engagements
        if e is None:
            return None
        with self._lock:
            result = e.result()
            board = e.scoreboard()
            events = list(e.events)
        if camp is not None:
            events = [
                ev
                for ev in events
                if camp
                in (getattr(ev, "shooter_camp", None), getattr(ev, "target_camp", None), getattr(ev, "camp", None))
                or isinstance(ev, EngagementOver)
            ]
        return {
            "over": result.over,
            "winner": result.winner,
            "reason": result.reason,
            "time_s": result.time_s,
            "shots": result.shots,
            "kills": result.kills,
            "survivors": {c: list(v) for c, v in result.survivors.items()},
            "camps": [dict(s.__dict__) for s in board],
            "events": [event_json(ev) for ev in events[-200:]],
        }


def _plain(v):
    if isinstance(v, enum.Enum):
        return v.value
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    if dataclasses.is_dataclass(v):
        return {k: _plain(x) for k, x in v.__dict__.items()}
    return str(v)


def event_json(event) -> dict:
    """A swarm event as JSON data (``type``: its class name; the stream's, REST's and the recording's form)."""
    out = {"type": type(event).__name__}
    out.update({k: _plain(v) for k, v in event.__dict__.items()})
    return out


def streamed(event) -> bool:
    """Whether the stream sends ``event`` (the metrics samples are REST's: ``GET /api/swarm/formations``)."""
    return not isinstance(event, FormationSample)


def event_camps(event, camp_of_node: dict[str, str], camp_of_group: dict[str, str]) -> set[str] | None:
    """The camps an event concerns (``None``: every view, such as the engagement's end)."""
    match event:
        case Shot():
            return {event.shooter_camp, event.target_camp}
        case NodeOut():
            return {event.camp}
        case FormationChanged() | FormationSample():
            return {camp_of_group.get(event.group, "")}
        case EngagementOver():
            return None
    node_id = getattr(event, "node_id", None)
    return {camp_of_node.get(node_id, "")} if node_id is not None else None


def run_summary(swarm: SwarmCoordinator, time_s: float) -> list[str]:
    """The swarm lines of ``imflysim run``'s summary: per formation its RMS slot error over the second half of
    the run (after convergence), the engagement's result, the onboard faults."""
    lines = []
    for name, track in swarm.formations.items():
        after = time_s / 2
        rms_m = track.metrics.summary(after).rms_m
        shown = f"{rms_m:.2f} m" if math.isfinite(rms_m) else "n/a"
        lines.append(
            f"formation RMS slot error: {shown} (group {name}, {track.shape.value}, "
            f"{len(track.followers)} followers, {after:.0f}–{time_s:.0f} s)"
        )
    if swarm.engagements is not None:
        swarm.finish(time_s)
        r = swarm.engagements.result()
        survivors = ", ".join(f"{s.camp} {s.survivors}/{s.nodes}" for s in swarm.engagements.scoreboard())
        winner = r.winner or ("draw" if r.over else "undecided")
        lines.append(
            f"engagement: winner {winner}; survivors {survivors}; {r.shots} shots, {r.kills} kills; "
            f"at {r.time_s:.1f} s ({r.reason or 'running'})"
        )
    faults = len(swarm.faults)
    if swarm.onboard_state:
        lines.append(f"onboard algorithms: {len(swarm.onboard_state)} nodes, {faults} faulted")
    return lines
