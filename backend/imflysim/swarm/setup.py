"""A node's onboard setup: what its shard needs to build the node's :class:`OnboardRunner`, as plain data.

:class:`OnboardSetup` travels in the node's ``NodeSpec`` (``sim/node.py``), so it pickles to a
worker process or a Ray actor with the rest of the spec: the class path (not the class), the
scenario's raw ``config`` mapping, the group's formation block (a pydantic model, which pickles),
the schedule and the containment settings. :func:`onboard_setups` makes one per node of every
group with an ``onboard`` block, or with a ``formation`` and no ``onboard`` (those run the
formation follower, ``schema.swarm.FORMATION_FOLLOWER``). :func:`build_runner` is called inside
the shard: it imports the class, validates the config and starts the runner there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from imflysim.schema.swarm import FORMATION_FOLLOWER, FormationSpec, OnboardSpec, SafeMode, Watchdog
from imflysim.swarm.algorithm import OnboardContext, VehicleKind, load_algorithm, validate_config
from imflysim.swarm.runner import OnboardRunner

VEHICLE_KINDS = {"multicopter": VehicleKind.MULTIROTOR, "fixed_wing": VehicleKind.FIXED_WING}
"""The model's ``vehicle_type`` (``physics/models.py``) → the algorithm's vehicle kind."""


@dataclass(frozen=True)
class OnboardSetup:
    """One node's onboard computer (see the module docstring)."""

    class_path: str
    node_id: str
    group: str
    camp: str
    vehicle: VehicleKind
    group_node_ids: tuple[str, ...]
    rate_hz: float
    seed: int
    config: dict[str, Any] = field(default_factory=dict)
    formation: FormationSpec | None = None
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camp_node_ids: tuple[str, ...] = ()
    timeout_s: float = 0.05
    watchdog: Watchdog = Watchdog.BUDGET
    safe_mode: SafeMode = SafeMode.HOLD


def onboard_spec_of(group) -> OnboardSpec | None:
    """The onboard block a group runs: its own, the formation follower for a formation without one, or none."""
    if group.onboard is not None:
        return group.onboard
    if group.formation is not None:
        return OnboardSpec.model_validate({"class": FORMATION_FOLLOWER})
    return None


def onboard_setups(scenario, vehicle_types: dict[str, str], seeds: dict[str, int]) -> dict[str, OnboardSetup]:
    """Node id → its :class:`OnboardSetup`, for every node that runs an onboard algorithm.

    ``vehicle_types`` is each group's model ``vehicle_type``; ``seeds`` each node's seed."""
    o = scenario.origin
    camp_ids: dict[str, list[str]] = {}
    for g in scenario.groups:
        camp_ids.setdefault(g.camp, []).extend(g.node_ids())
    out: dict[str, OnboardSetup] = {}
    for group in scenario.groups:
        spec = onboard_spec_of(group)
        if spec is None:
            continue
        vehicle = VEHICLE_KINDS.get(vehicle_types[group.name], VehicleKind.MULTIROTOR)
        ids = tuple(group.node_ids())
        for node_id in ids:
            out[node_id] = OnboardSetup(
                class_path=spec.class_,
                node_id=node_id,
                group=group.name,
                camp=group.camp,
                vehicle=vehicle,
                group_node_ids=ids,
                rate_hz=spec.rate_hz,
                seed=seeds[node_id],
                config=dict(spec.config),
                formation=group.formation,
                origin=(o.lat_deg, o.lon_deg, o.alt_m),
                camp_node_ids=tuple(camp_ids[group.camp]),
                timeout_s=spec.timeout_s,
                watchdog=spec.watchdog,
                safe_mode=spec.safe_mode,
            )
    return out


def build_runner(setup: OnboardSetup, start_time_s: float = 0.0) -> OnboardRunner:
    """The node's runner with a fresh instance of its algorithm (``OnboardLoadError`` if the class is gone)."""
    cls = load_algorithm(setup.class_path)
    context = OnboardContext(
        node_id=setup.node_id,
        group=setup.group,
        camp=setup.camp,
        vehicle=setup.vehicle,
        group_node_ids=setup.group_node_ids,
        rate_hz=setup.rate_hz,
        seed=setup.seed,
        config=validate_config(cls, setup.config),
        formation=setup.formation,
        origin=setup.origin,
        camp_node_ids=setup.camp_node_ids,
    )
    return OnboardRunner(cls, context, setup.timeout_s, setup.watchdog, setup.safe_mode, start_time_s)
