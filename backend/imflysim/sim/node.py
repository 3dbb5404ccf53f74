"""A node: one simulated UAV — its JSBSim FDM, its environment and its status.

:class:`NodeSpec` is the plain, picklable description a shard builds a node from (so
shards can live in worker processes later); :class:`NodeInfo` is the static part the
API and the referee show. Later issues attach sensors, the autopilot and the MAVLink
endpoint to the node. A node flown by real PX4 carries its :class:`~imflysim.px4sim.lockstep.Px4NodeSetup`
(docs/px4.md); it is marked :attr:`NodeStatus.LOST` when its PX4 stops answering.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imflysim.autopilot.estimator import EstimatorKind
from imflysim.errors import ModelError
from imflysim.physics.environment import Environment
from imflysim.physics.fdm import STATE_SCALE, InitialState, JSBSimFDM
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.px4sim.lockstep import Px4NodeSetup
from imflysim.schema.px4 import AutopilotKind
from imflysim.schema.sensors import SensorsSpec
from imflysim.swarm.setup import OnboardSetup


class NodeStatus(enum.IntEnum):
    ACTIVE = 0
    CRASHED = 1
    LOST = 2
    """Its PX4 stopped answering (lockstep timeout) or disconnected; frozen like a crashed node."""
    OUT = 3
    """Taken out by an engagement (``on_hit: remove``) and frozen; the referee removes it from the scene."""


@dataclass(frozen=True)
class NodeInfo:
    """Static facts about a node (what it is, not where it is)."""

    index: int
    node_id: str
    group: str
    camp: str
    color: str
    model: str
    vehicle_type: str
    link: str
    control_names: tuple[str, ...]
    autopilot: AutopilotKind = AutopilotKind.BUILTIN
    """What flies it: the built-in autopilot, real PX4 (SITL, or HIL when ``link`` is ``hil``), or none."""

    def flown_by(self, builtin_flies: bool) -> AutopilotKind:
        """What flies it in fact: its group's ``autopilot``, except that a built-in group's node whose model has
        no IMFlySim inner loops (``builtin_flies`` false: a stock c172x) flies with none (the referee's SIL/HIL
        column, ``GET /api/nodes``' ``flown_by``)."""
        if self.autopilot is AutopilotKind.BUILTIN and not builtin_flies:
            return AutopilotKind.NONE
        return self.autopilot


@dataclass(frozen=True)
class NodeSpec:
    """Everything needed to build one node, as plain data."""

    info: NodeInfo
    initial: InitialState
    environment: Environment
    seed: int
    trim: bool
    aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR
    autopilot: bool = True
    """Fly with the IMFlySim autopilot when the model carries its inner loops."""
    sensors: SensorsSpec | None = None
    """The node's sensor models (its group's ``sensors`` block); ``None``: no sensors."""
    estimator: EstimatorKind = EstimatorKind.EKF
    """What the autopilot flies on (``truth``: ground truth; the EKF needs ``sensors``)."""
    px4: Px4NodeSetup | None = None
    """Fly with real PX4 through its simulator interface (``autopilot`` is then False)."""
    onboard: OnboardSetup | None = None
    """The node's onboard algorithm (``swarm/setup.py``; run in its shard by ``sim/onboard.py``)."""


class Node:
    """A live node inside a shard: its FDM and whether it still flies."""

    def __init__(self, spec: NodeSpec, dt_s: float):
        self.spec = spec
        self.model = resolve_model(spec.info.model, spec.aircraft_dir)
        self.fdm = JSBSimFDM(self.model, dt_s)
        self.trimmed = self.fdm.initialize(spec.initial, spec.environment, spec.seed, trim=spec.trim)
        self.status = NodeStatus.ACTIVE
        self.crash_reason = ""
        initial = np.asarray(self.fdm.read_raw()) * STATE_SCALE
        if not np.all(np.isfinite(initial)):
            raise ModelError(
                f"node {spec.info.node_id}: JSBSim gives a non-finite initial state for {spec.info.model!r}"
            )

    def crash(self, reason: str, status: NodeStatus = NodeStatus.CRASHED) -> None:
        """Mark the node crashed (or lost); its shard stops stepping it and freezes its state."""
        self.status = status
        self.crash_reason = reason
