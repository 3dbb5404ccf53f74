"""The scenario's swarm sections: a group's onboard algorithm and formation, and the engagement rules.

- ``groups[i].onboard``: the class a node's companion computer runs
  (``package.module:Name``, a subclass of ``imflysim.swarm.OnboardAlgorithm``), its rate,
  its ``config``, how long a step may take and the safe mode a fault falls back to.
- ``groups[i].formation``: the shape the group flies, its spacing and vertical
  separation, its leader, the control law, the lost-leader timeout, and shape changes at
  set times.
- ``engagement``: the weapon of every camp (a cone and a range, a dwell time inside it, a
  probability of kill, an ammunition count), what happens to a hit node, and when the
  engagement ends.

docs/swarm.md has the models behind them; docs/scenarios.md a worked example.
"""

from __future__ import annotations

import enum
import re
from typing import Any

from pydantic import Field, field_validator, model_validator

from imflysim.schema.base import Strict

CLASS_PATH = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*$")
FORMATION_FOLLOWER = "imflysim.swarm.examples.formation_follower:FormationFollower"
"""The onboard class a group with a ``formation`` and no ``onboard`` block runs."""


class SafeMode(enum.StrEnum):
    """Where a node goes when its onboard algorithm faults."""

    HOLD = "hold"
    """Multirotor: hover in place; fixed wing: loiter about where it is (PX4's Hold)."""
    RTL = "rtl"


class Watchdog(enum.StrEnum):
    """How a step's time limit is enforced (``swarm/runner.py``)."""

    BUDGET = "budget"
    """Time every step; an overrun faults the algorithm when the step returns."""
    TRACE = "trace"
    """Also interrupt a step at its deadline (a ``sys.settrace`` line tracer: slower)."""


class OnboardSpec(Strict):
    """A node group's onboard algorithm (docs/swarm.md, "The onboard algorithm")."""

    class_: str = Field(alias="class")
    """``package.module:ClassName``; the module must be importable by the server."""
    rate_hz: float = Field(10.0, gt=0.0, le=200.0)
    """Steps per simulated second."""
    config: dict[str, Any] = Field(default_factory=dict)
    """Handed to the class, validated against its ``Config`` model when it declares one."""
    timeout_s: float = Field(0.05, gt=0.0, le=10.0)
    """A step that uses more CPU time faults the algorithm (a step blocked off the CPU, sleeping or waiting on
    I/O, for ``max(1 s, 10 × timeout_s)`` faults too; time a loaded machine keeps it waiting for a core does not
    count: docs/swarm.md, "Timeouts")."""
    watchdog: Watchdog = Watchdog.BUDGET
    """``budget``: time every step; ``trace``: also interrupt one at its deadline (slower; docs/swarm.md)."""
    safe_mode: SafeMode = SafeMode.HOLD
    """What the node does when its algorithm faults: ``hold`` (hover, or loiter for a fixed wing) or ``rtl``."""

    model_config = {**Strict.model_config, "populate_by_name": True}

    @field_validator("class_")
    @classmethod
    def _class_path(cls, v: str) -> str:
        if not CLASS_PATH.match(v):
            raise ValueError(f"{v!r} is not 'package.module:ClassName'")
        return v

    @model_validator(mode="after")
    def _loads(self) -> OnboardSpec:
        """The class imports, is an ``OnboardAlgorithm`` and takes ``config`` (``swarm/algorithm.py``)."""
        from imflysim.swarm.algorithm import OnboardLoadError, load_algorithm, validate_config

        try:
            validate_config(load_algorithm(self.class_), self.config)
        except OnboardLoadError as exc:
            raise ValueError(str(exc)) from None
        return self


class FormationShape(enum.StrEnum):
    """The shapes of ``swarm/shapes.py``."""

    DIAMOND = "diamond"
    ECHELON_RIGHT = "echelon_right"
    ECHELON_LEFT = "echelon_left"
    LINE_ABREAST = "line_abreast"
    COLUMN = "column"
    V = "v"
    CIRCLE = "circle"
    GRID = "grid"
    USER = "user"


class FormationControl(enum.StrEnum):
    """The control laws of ``swarm/formation.py``."""

    LEADER_FOLLOWER = "leader_follower"
    CONSENSUS = "consensus"


class SlotSpec(Strict):
    """A user slot in the formation's frame, about the leader's: forward, right, down (metres)."""

    forward_m: float = Field(0.0, ge=-10_000.0, le=10_000.0)
    right_m: float = Field(0.0, ge=-10_000.0, le=10_000.0)
    down_m: float = Field(0.0, ge=-1000.0, le=1000.0)


class ShapeSpec(Strict):
    shape: FormationShape = FormationShape.DIAMOND
    spacing_m: float = Field(20.0, gt=0.0, le=5000.0)
    """Distance between neighbouring slots."""
    vertical_separation_m: float = Field(0.0, ge=-100.0, le=100.0)
    """Each rank behind the leader flies this much higher (negative: lower)."""
    slots: list[SlotSpec] | None = None
    """Shape ``user``: one slot per node, the leader's first (at the origin)."""

    @model_validator(mode="after")
    def _user_slots(self) -> ShapeSpec:
        if (self.shape == FormationShape.USER) != (self.slots is not None):
            raise ValueError("slots go with shape 'user' (and shape 'user' needs slots)")
        if self.slots:
            first = self.slots[0]
            if (first.forward_m, first.right_m, first.down_m) != (0.0, 0.0, 0.0):
                raise ValueError("slots[0] is the leader's and must be at the origin (0, 0, 0)")
        return self


class _FormationUpdate(Strict):
    """What a shape change may set (a field left out keeps the formation's value), checked alike wherever it
    comes from: a scenario's schedule (:class:`FormationChange`) or REST (:class:`FormationRequest`)."""

    shape: FormationShape | None = None
    spacing_m: float | None = Field(None, gt=0.0, le=5000.0)
    vertical_separation_m: float | None = Field(None, ge=-100.0, le=100.0)
    slots: list[SlotSpec] | None = None
    """Shape ``user``: one slot per node, the leader's first (at the origin)."""

    @model_validator(mode="after")
    def _user_slots(self):
        if self.slots is not None and self.shape != FormationShape.USER:
            raise ValueError("slots go with shape 'user'")
        if self.shape == FormationShape.USER and self.slots is None:
            raise ValueError("shape 'user' needs slots")
        if self.slots:
            first = self.slots[0]
            if (first.forward_m, first.right_m, first.down_m) != (0.0, 0.0, 0.0):
                raise ValueError("slots[0] is the leader's and must be at the origin (0, 0, 0)")
        return self


class FormationChange(_FormationUpdate):
    """A shape change at a set simulated time (the nodes reassign slots and re-form); a field left out keeps
    the formation's value at that time."""

    at_s: float = Field(ge=0.0, le=1e6)


class FormationSpec(ShapeSpec):
    """How a node group flies in formation (docs/swarm.md, "Formations")."""

    leader: str | None = None
    """The node at slot 0 (default: the group's first node); it flies its own mission, the others follow."""
    control: FormationControl = FormationControl.LEADER_FOLLOWER
    lost_leader_timeout_s: float = Field(3.0, gt=0.0, le=600.0)
    """A follower with no leader information for this long holds (multirotor) or loiters (fixed wing)."""
    beacon_rate_hz: float = Field(10.0, gt=0.0, le=50.0)
    """State beacons per second from every member."""
    rotation_speed_mps: float | None = Field(None, gt=0.0, le=100.0)
    """The fastest a slot moves about the leader when the formation turns: the slots' heading follows the leader's
    at most at this over the farthest slot's distance (docs/swarm.md, "Turning formations"). Default: 3 m/s for
    fixed wings (a 90° corner is then flown without breaking up), rigid for multirotors."""
    changes: list[FormationChange] = Field(default_factory=list)
    """Shape changes at set times, in order."""

    @model_validator(mode="after")
    def _changes_in_order(self) -> FormationSpec:
        times = [c.at_s for c in self.changes]
        if times != sorted(times):
            raise ValueError(f"changes must be in time order, not at {times} s")
        return self

    def check_group(self, node_ids: list[str]) -> list[tuple[str, str]]:
        """Problems (path under ``formation``, message) against the group's nodes."""
        problems = []
        if self.leader is not None and self.leader not in node_ids:
            span = f"{node_ids[0]} … {node_ids[-1]}"
            problems.append(("leader", f"{self.leader!r} is not a node of the group ({span})"))
        for path, spec in [("", self)] + [(f"changes.{k}.", c) for k, c in enumerate(self.changes)]:
            if spec.slots is not None and len(spec.slots) != len(node_ids):
                problems.append((f"{path}slots", f"{len(spec.slots)} slots for {len(node_ids)} nodes"))
        return problems


class OnHit(enum.StrEnum):
    LAND = "land"
    """The hit node lands where it is and is out."""
    REMOVE = "remove"
    """The hit node freezes and is removed from the scene."""


class WeaponSpec(Strict):
    """A camp's weapon: a cone about the nose (the body x axis)."""

    half_angle_deg: float = Field(10.0, gt=0.0, le=90.0)
    range_m: float = Field(150.0, gt=0.0, le=50_000.0)
    min_range_m: float = Field(0.0, ge=0.0)
    dwell_s: float = Field(2.0, ge=0.0, le=600.0)
    """A target must stay inside the cone this long, without a break, for a shot."""
    pk: float = Field(0.7, ge=0.0, le=1.0)
    """Probability that a shot kills."""
    ammunition: int = Field(4, ge=0, le=10_000)
    """Shots per node."""

    @model_validator(mode="after")
    def _ranges(self) -> WeaponSpec:
        if self.min_range_m >= self.range_m:
            raise ValueError(f"min_range_m ({self.min_range_m}) must be below range_m ({self.range_m})")
        return self


class EngagementEnd(enum.StrEnum):
    LAST_CAMP = "last_camp"
    """When at most one camp has nodes left."""
    NEVER = "never"
    """Only at the end of the run."""


class EngagementSpec(Strict):
    """Camps against camps (docs/swarm.md, "Camps and engagements"). Every camp is hostile to every other."""

    weapon: WeaponSpec = WeaponSpec()
    """Every camp's weapon, unless ``camp_weapons`` names the camp."""
    camp_weapons: dict[str, WeaponSpec] = Field(default_factory=dict)
    unarmed_camps: list[str] = Field(default_factory=list)
    """Camps without weapons (they can still be hit)."""
    on_hit: OnHit = OnHit.LAND
    end: EngagementEnd = EngagementEnd.LAST_CAMP
    time_limit_s: float | None = Field(None, gt=0.0)
    """End the engagement (and judge it) at this simulated time."""

    def check_camps(self, camps: list[str]) -> list[str]:
        problems = []
        for section in ("camp_weapons", "unarmed_camps"):
            for camp in getattr(self, section):
                if camp not in camps:
                    problems.append(f"engagement.{section} names camp {camp!r}, which is not in camps {camps}")
        both = set(self.camp_weapons) & set(self.unarmed_camps)
        if both:
            problems.append(f"engagement: camps {sorted(both)} are both in camp_weapons and unarmed_camps")
        return problems

    def weapon_of(self, camp: str) -> WeaponSpec | None:
        if camp in self.unarmed_camps:
            return None
        return self.camp_weapons.get(camp, self.weapon)


class FormationRequest(_FormationUpdate):
    """``POST /api/swarm/formation``: fly ``group`` in this formation from now on (a field left out keeps
    the formation's current value). Every member reassigns its slot (``swarm/assignment.py``) and re-forms."""

    group: str

    @model_validator(mode="after")
    def _something_to_change(self) -> FormationRequest:
        if self.shape is None and self.spacing_m is None and self.vertical_separation_m is None:
            raise ValueError("give at least one of shape, spacing_m, vertical_separation_m")
        return self
