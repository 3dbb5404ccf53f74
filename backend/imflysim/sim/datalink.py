"""The data link in the running simulation: the coordinator's side of the shards' outboxes and inboxes.

The shards' nodes send data-link messages (their onboard algorithms, or a
:class:`~imflysim.sim.boundary.SendMessage` command); each shard hands them over in its
sample's ``outbox``. At every stepping boundary :class:`SimulationLink` takes the
outboxes of all shards, gives the router (:class:`~imflysim.datalink.network.DataLink`,
built from the scenario's ``datalink`` section) the nodes' positions from the snapshot,
routes the messages, and keeps what arrived by the boundary, split per shard, for the
shards' next step (their ``inbox``). With no data-link model (no ``datalink`` section, or
``enabled: false``) delivery is ideal: every addressed node on the sender's channel (camps apart
unless the scenario shares a channel, as with the radio) gets the message at the next boundary.

Timing is quantised to the snapshot period: a message is routed at the first boundary
after it goes on the air, with the positions of that boundary's snapshot, and what arrived
by a boundary is in the receivers' inbox during the next period (docs/datalink.md). With a
radio model, a message sent at a boundary goes on the air at a point of the following
snapshot period drawn for it (uniform, counter-based: sender and sequence number): the
nodes' radios are not synchronised to the simulation's boundaries, and without the spread
every message of a boundary would overlap every other on the air (ALOHA: all collide).

It also owns the scenario's **ground link** state, the one copy of it (a
:class:`~imflysim.datalink.ground.GroundLink` updated from the snapshots every
:data:`GROUND_UPDATE_S` of simulated time): which station each node is paired with, the
levels both ways, connected or lost, both radios' SiK filters. Each update is a frozen
:class:`~imflysim.datalink.ground.GroundLinkState` that the snapshot carries
(``Snapshot.ground_link``) to the MAVLink service, whose gates decide the datagrams by it
(``mavlink/ground.py``): they never compute levels of their own, so no side can report a link
up that another has lost. Its changes, and jammers switched at run time, are the data link's
**events** (:meth:`SimulationLink.events_after`: the WebSocket stream and the referee read them).

The router is used on the stepping thread; readers on other threads (REST) go through
:meth:`SimulationLink.read`, which holds the same lock.
"""

from __future__ import annotations

import collections
import logging
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from imflysim.datalink.ground import GroundLink, GroundLinkState, LinkEvent
from imflysim.datalink.messages import Deliveries, OutgoingMessage, StepResult
from imflysim.datalink.network import DataLink
from imflysim.datalink.positions import NodePositions
from imflysim.datalink.randomness import combine, combine_array, key_of, uniform_array
from imflysim.datalink.terrain import Ground
from imflysim.physics.terrain import Heightmap
from imflysim.schema.scenario import Scenario
from imflysim.sim.boundary import SendMessage

log = logging.getLogger(__name__)

T = TypeVar("T")

GROUND_UPDATE_S = 0.1
"""Simulated seconds between two updates of the ground links' levels (they change slowly)."""
EVENT_LOG = 512
"""Data-link events kept for readers that poll (:meth:`SimulationLink.events_after`)."""


@dataclass(frozen=True)
class JammerSwitched:
    """A jammer forced on or off, or back to its schedule (``active`` ``None``), at ``time_s``."""

    time_s: float
    jammer: str
    active: bool | None


DatalinkEvent = LinkEvent | JammerSwitched


def event_row(event: DatalinkEvent) -> dict:
    """An event as the stream sends it (JSON): ``kind`` ``link`` or ``jammer``."""
    match event:
        case LinkEvent():
            return {
                "kind": "link",
                "time_s": event.time_s,
                "node_id": event.node_id,
                "station": event.station,
                "state": event.state.value,
            }
        case JammerSwitched():
            return {"kind": "jammer", "time_s": event.time_s, "jammer": event.jammer, "active": event.active}
    raise TypeError(f"not a data-link event: {event!r}")


class SimulationLink:
    """The scenario's data link, run by the lockstep coordinator (``Simulation``)."""

    def __init__(
        self,
        scenario: Scenario,
        shard_indices: Sequence[np.ndarray],
        terrain: Heightmap | None,
        snapshot_period_s: float,
    ):
        o = scenario.origin
        self.origin = (o.lat_deg, o.lon_deg, o.alt_m)
        self.ground = Ground(terrain, scenario.terrain_elevation_m)
        """The ground under the radios: the simulation's own heightmap (GeoTIFF, PNG, .npy) or flat."""
        self.router = DataLink.from_scenario(scenario, terrain)
        self.node_ids = self.router.node_ids
        self._shard_indices = [np.asarray(ix, dtype=np.int64) for ix in shard_indices]
        self._shard_of = np.full(len(self.node_ids), -1, dtype=np.int64)
        """Node index → its shard (what splits the deliveries among the shards' inboxes)."""
        for k, ix in enumerate(self._shard_indices):
            self._shard_of[ix] = k
        self._lock = threading.Lock()
        self.snapshot_period_s = float(snapshot_period_s)
        self._unsent: list[OutgoingMessage] = []
        """Messages from the shards' samples not routed yet (those of ``apply_pending`` wait for the next step)."""
        self._on_air: list[OutgoingMessage] = []
        """Messages given their time on the air, waiting for the boundary after it."""
        self._spread_key = combine(int(scenario.seed) & 0xFFFFFFFFFFFFFFFF, key_of("datalink"), key_of("send time"))
        self._node_keys = np.array([key_of(i) for i in self.node_ids], dtype=np.uint64)
        self._sequence = np.zeros(len(self.node_ids), dtype=np.int64)
        self._empty = Deliveries.empty(self.node_ids)
        self.inboxes: list[Deliveries] = [self._empty] * len(self._shard_indices)
        """What each shard's nodes get at its next step."""
        self.last: StepResult | None = None
        """The router's result at the latest boundary."""
        self.ground_link = GroundLink.from_scenario(scenario, None, terrain)
        """The nodes' ground links as the coordinator sees them (levels, pairing, connection)."""
        self._ground_due_s = 0.0
        self._events: collections.deque[tuple[int, DatalinkEvent]] = collections.deque(maxlen=EVENT_LOG)
        self._event_seq = 0
        self.on_jammer: list[Callable[[str, bool | None], None]] = []
        """Told of every jammer switch (the MAVLink service's ground links follow)."""

    @property
    def ground_state(self) -> GroundLinkState | None:
        """The ground links' latest state (``None`` when not modelled): one frozen record per update, which
        the snapshot carries to the MAVLink gates, so every side sees the same pairing, levels and connection."""
        return None if self.ground_link.ideal else self.ground_link.state

    @property
    def modelled(self) -> bool:
        """Whether any part of the data link is modelled (inter-UAV radio or ground link)."""
        return not self.router.ideal or not self.ground_link.ideal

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

    def take_unsent(self) -> list[OutgoingMessage]:
        """The messages collected so far, no longer kept here (what a later :meth:`route` of this boundary takes)."""
        messages, self._unsent = self._unsent, []
        return messages

    def update_ground(self, time_s: float, snapshot) -> None:
        """The ground links' update of boundary ``time_s`` when one is due (what :meth:`route` does with
        ``ground=True``), on its own: the snapshot carries its state."""
        if self.ground_link.ideal or time_s < self._ground_due_s:
            return
        try:
            with self._lock:
                self._ground_due_s = time_s + GROUND_UPDATE_S
                for event in self.ground_link.update(time_s, self.positions(snapshot)):
                    self._log(event)
        except Exception:  # as in route: a bug here must not stop the simulation
            log.exception("data link: the ground links' update at %.3f s failed", time_s)

    def route(
        self, time_s: float, snapshot, messages: list[OutgoingMessage] | None = None, ground: bool = True
    ) -> StepResult | None:
        """Route ``messages`` (``None``: every message collected so far) at boundary ``time_s`` (positions from
        ``snapshot``), update the ground links if due (``ground``), and split what arrived by then into
        :attr:`inboxes`. A failure is logged and drops this boundary's messages; the simulation goes on."""
        if messages is None:
            messages = self.take_unsent()
        if not self.router.ideal and (messages or self._on_air):
            messages = self._due(time_s, messages)
        try:
            with self._lock:
                positions = None
                if messages and not self.router.ideal:
                    positions = self.positions(snapshot)
                    self.router.update_positions(positions)
                result = self.router.step(time_s, messages)
                self.last = result
                if ground and not self.ground_link.ideal and time_s >= self._ground_due_s:
                    self._ground_due_s = time_s + GROUND_UPDATE_S
                    where = positions if positions is not None else self.positions(snapshot)
                    for event in self.ground_link.update(time_s, where):
                        self._log(event)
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
            shard = self._shard_of[deliveries.receiver]
            self.inboxes = [deliveries.select(shard == k) for k in range(len(self._shard_indices))]
        return result

    def _due(self, time_s: float, messages: list[OutgoingMessage]) -> list[OutgoingMessage]:
        """Give each new message its time on the air (``send time + u·period``); the ones on the air
        by ``time_s``, in order, and keep the others for a later boundary."""
        index, period = self.router.index, self.snapshot_period_s
        waiting = self._on_air
        if messages:
            # each message's draw keyed by its sender and the sender's sequence number (vectorised: the same
            # SplitMix64 draws as ``uniform(combine(spread, node key, seq))`` one at a time)
            sender = np.fromiter((index[m.sender] for m in messages), dtype=np.int64, count=len(messages))
            order = np.argsort(sender, kind="stable")
            ranked = sender[order]
            starts = np.flatnonzero(np.concatenate(([True], ranked[1:] != ranked[:-1])))
            rank = np.empty(len(messages), dtype=np.int64)
            rank[order] = np.arange(len(messages)) - np.repeat(starts, np.diff(np.append(starts, len(messages))))
            seq = self._sequence[sender] + rank
            np.add.at(self._sequence, sender, 1)
            u = uniform_array(combine_array(self._spread_key, self._node_keys[sender], seq.astype(np.uint64)))
            for m, air_s in zip(messages, (np.array([m.time_s for m in messages]) + u * period).tolist()):
                waiting.append(OutgoingMessage(m.sender, m.payload, air_s, m.kind, m.destination, m.size_bytes))
        due = [m for m in waiting if m.time_s <= time_s]
        self._on_air = [m for m in waiting if m.time_s > time_s] if len(due) < len(waiting) else []
        return due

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
        """``fn(router)`` under the router's lock (statistics for REST)."""
        with self._lock:
            return fn(self.router)

    def read_ground(self, fn: Callable[[GroundLink], T]) -> T:
        """``fn(ground link)`` under the lock."""
        with self._lock:
            return fn(self.ground_link)

    @property
    def jammer_names(self) -> list[str]:
        return self.router.jamming.names

    def jammers(self, time_s: float) -> list[dict]:
        """Each jammer: where, its kind, its reach, whether it is on at ``time_s`` and whether it is forced."""
        with self._lock:
            field = self.router.jamming
            active = field.active(time_s)
            return [
                {
                    "name": j.name,
                    "kind": "zone" if j.radius_m is not None else "transmitter",
                    "lat_deg": j.site.lat_deg,
                    "lon_deg": j.site.lon_deg,
                    "alt_amsl_m": j.site.alt_amsl_m,
                    "north_m": j.site.north_m,
                    "east_m": j.site.east_m,
                    "down_m": j.site.down_m,
                    "radius_m": j.radius_m,
                    "eirp_dbm": j.eirp_dbm,
                    "active": bool(on),
                    "forced": field.overrides[j.name],
                }
                for j, on in zip(field.jammers, active)
            ]

    def stations(self) -> list[dict]:
        """Each ground station: name, where its antenna is, the camps it serves."""
        camps = self.ground_link.camps
        return [
            {
                "name": st.name,
                "lat_deg": st.site.lat_deg,
                "lon_deg": st.site.lon_deg,
                "alt_amsl_m": st.site.alt_amsl_m,
                "north_m": st.site.north_m,
                "east_m": st.site.east_m,
                "down_m": st.site.down_m,
                "camps": sorted(camps[c] for c in st.camps),
            }
            for st in self.ground_link.stations
        ]

    def switch_jammer(self, name: str, active: bool | None, time_s: float) -> None:
        """Force jammer ``name`` on or off, or back to its schedule (``None``), for the inter-UAV
        radio and the ground links alike; KeyError (naming the jammers) if there is none such."""
        with self._lock:
            self.router.switch_jammer(name, active)  # raises first: nothing changes for an unknown name
            self.ground_link.switch_jammer(name, active)
            self._ground_due_s = 0.0  # the levels follow at the next boundary
            self._log(JammerSwitched(time_s, name, active))
        for fn in list(self.on_jammer):
            try:
                fn(name, active)
            except Exception:  # a follower's bug must not undo the switch
                log.exception("data link: jammer switch listener failed")

    # -- events ---------------------------------------------------------------------------------
    def _log(self, event: DatalinkEvent) -> None:
        self._event_seq += 1
        self._events.append((self._event_seq, event))

    def events_after(self, seq: int) -> tuple[int, list[DatalinkEvent]]:
        """The events logged after sequence number ``seq`` (the oldest may have gone) and the latest number."""
        with self._lock:
            return self._event_seq, [e for k, e in self._events if k > seq]
