"""The data link in the running simulation: the coordinator's side of the shards' outboxes and inboxes.

The shards' nodes send data-link messages (their onboard algorithms, or a
:class:`~imflysim.sim.boundary.SendMessage` command); each shard hands them over in its
sample's ``outbox``. At every stepping boundary :class:`SimulationLink` takes the
outboxes of all shards, gives the router (:class:`~imflysim.datalink.network.DataLink`,
built from the scenario's ``datalink`` section) the nodes' positions from the snapshot,
routes the messages, and keeps what arrived by the boundary, split per shard, for the
shards' next step (their ``inbox``). With no data-link model (no ``datalink`` section, or
``enabled: false``) delivery is ideal: every addressed node gets the message at the next
boundary.

Timing is quantised to the snapshot period: a message sent during a period is routed at
its end with the positions of that boundary's snapshot, and what arrived by a boundary is
in the receivers' inbox during the next period (docs/datalink.md).

The router is used on the stepping thread; readers on other threads (REST) go through
:meth:`SimulationLink.read`, which holds the same lock.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np

from imflysim.datalink.messages import Deliveries, OutgoingMessage, StepResult
from imflysim.datalink.network import DataLink
from imflysim.datalink.positions import NodePositions
from imflysim.datalink.terrain import CallableHeightmap, FlatTerrain
from imflysim.datalink.terrain import Heightmap as DatalinkHeightmap
from imflysim.frames import geodetic_to_ned
from imflysim.physics.terrain import Heightmap
from imflysim.schema.scenario import Scenario
from imflysim.sim.boundary import SendMessage

log = logging.getLogger(__name__)

T = TypeVar("T")


def ground_of(terrain: Heightmap | None, origin: tuple[float, float, float], elevation_m: float) -> DatalinkHeightmap:
    """The ground under the radios as the data link reads it (heights by lat/lon): the scenario's
    heightmap (NED about ``origin``) or flat ground at ``elevation_m``."""
    if terrain is None:
        return FlatTerrain(elevation_m)

    def height_amsl_m(lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        north, east, _ = geodetic_to_ned(lat_deg, lon_deg, np.zeros(np.shape(lat_deg)), *origin)
        return np.asarray(terrain.elevation_m(north, east), dtype=float)

    return CallableHeightmap(height_amsl_m)


class SimulationLink:
    """The scenario's data link, run by the lockstep coordinator (``Simulation``)."""

    def __init__(self, scenario: Scenario, shard_indices: Sequence[np.ndarray], terrain: Heightmap | None):
        o = scenario.origin
        self.origin = (o.lat_deg, o.lon_deg, o.alt_m)
        self.ground = ground_of(terrain, self.origin, scenario.terrain_elevation_m)
        self.router = DataLink.from_scenario(scenario, None if terrain is None else self.ground)
        self.node_ids = self.router.node_ids
        self._shard_indices = [np.asarray(ix, dtype=np.int64) for ix in shard_indices]
        self._lock = threading.Lock()
        self._unsent: list[OutgoingMessage] = []
        """Messages from the shards' samples not routed yet (those of ``apply_pending`` wait for the next step)."""
        self._empty = Deliveries.empty(self.node_ids)
        self.inboxes: list[Deliveries] = [self._empty] * len(self._shard_indices)
        """What each shard's nodes get at its next step."""
        self.last: StepResult | None = None
        """The router's result at the latest boundary."""

    def check(self, node_index: int, message: SendMessage) -> None:
        """Raise ValueError (saying what and where) if node ``node_index`` cannot send ``message``."""
        if not isinstance(message.payload, bytes | bytearray):
            raise ValueError(f"node {self.node_ids[node_index]!r}: a message payload is bytes, not {message.payload!r}")
        probe = OutgoingMessage(
            self.node_ids[node_index],
            bytes(message.payload),
            0.0,
            message.kind,
            message.destination,
            message.size_bytes,
        )
        self.router.batch([probe])

    def collect(self, outboxes: Sequence[tuple[OutgoingMessage, ...]]) -> None:
        """Keep the messages of the shards' samples for the next :meth:`route`."""
        for outbox in outboxes:
            self._unsent.extend(outbox)

    def route(self, time_s: float, snapshot) -> StepResult | None:
        """Route every message collected so far at boundary ``time_s`` (positions from ``snapshot``)
        and split what arrived by then into :attr:`inboxes`. A failure is logged and drops this
        boundary's messages; the simulation goes on."""
        messages, self._unsent = self._unsent, []
        try:
            with self._lock:
                if messages and not self.router.ideal:
                    self.router.update_positions(self.positions(snapshot))
                result = self.router.step(time_s, messages)
                self.last = result
        except Exception:  # a routing bug must not stop the simulation
            log.exception("data link: routing %d messages at %.3f s failed", len(messages), time_s)
            self.inboxes = [self._empty] * len(self._shard_indices)
            return None
        deliveries = result.deliveries
        if not len(deliveries):
            self.inboxes = [self._empty] * len(self._shard_indices)
        elif len(self._shard_indices) == 1:
            self.inboxes = [deliveries]
        else:
            self.inboxes = [deliveries.select(np.isin(deliveries.receiver, ix)) for ix in self._shard_indices]
        return result

    def positions(self, snapshot) -> NodePositions:
        """The nodes' positions of ``snapshot`` (crashed and lost nodes included: they still have a radio)."""
        ned = snapshot.ned_m
        return NodePositions.from_frames(
            ned[:, 0],
            ned[:, 1],
            ned[:, 2],
            snapshot.col("lat_deg"),
            snapshot.col("lon_deg"),
            snapshot.col("alt_amsl_m"),
            self.ground,
        )

    def read(self, fn: Callable[[DataLink], T]) -> T:
        """``fn(router)`` under the router's lock (statistics for REST, switching a jammer)."""
        with self._lock:
            return fn(self.router)
