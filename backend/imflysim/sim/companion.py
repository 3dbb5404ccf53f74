"""A node's outside companion computer: what the data link delivered to it and what its camera detects, kept for
the REST/WebSocket API (``/api/nodes/{id}/messages``, ``/detections``, ``/companion``; docs/swarm.md).

The onboard slot runs a node's swarm algorithm in its shard; an algorithm in another process — any language —
flies the node over its MAVLink endpoint (Offboard, as a companion computer talks to PX4) and exchanges data-link
messages and reads detections here. Sending is the boundary's :class:`~imflysim.sim.boundary.SendMessage` (the
same path as the onboard slot's ``Send``, so the data link's loss, latency and camps apply); receiving is this
module's :class:`CompanionBoard`, which the :class:`~imflysim.sim.simulation.Simulation` hands every boundary's
routed deliveries and snapshot, on the stepping thread.

**An inbox opens when a client first asks for it** (:meth:`CompanionBoard.open`: any of the routes above) and
lives for the run: keeping every delivery of every node would cost the swarm's receptions (≈ 53,000 a second for
100 followers, docs/benchmarks.md §14) to serve the few nodes someone flies from outside. Each node keeps its
last :data:`INBOX_LIMIT` deliveries and its last :data:`DETECTION_LIMIT` detection fixes, numbered per node from
1 (``seq``); a reader passes the last ``seq`` it has (``since``) and learns how many it ``missed`` when the bounded
inbox dropped some before it came back. Detections are those of the node's group's first camera
(``swarm/detections.py``: the same counter-based noise as the onboard slot's, so the same fix comes out), one fix
per snapshot in which it sees anything.

Readers (REST, the WebSocket) are on other threads: every read takes the board's lock, and :attr:`version` grows
with every boundary that added something, so a pusher can wait for news without reading.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass

import numpy as np

from imflysim.datalink.messages import Deliveries
from imflysim.sim.node import NodeStatus
from imflysim.swarm.detections import DetectionSensor, detect, node_keys
from imflysim.swarm.observation import Detection

INBOX_LIMIT = 1024
"""Deliveries kept per node (the oldest go first)."""
DETECTION_LIMIT = 256
"""Detection fixes kept per node (one per snapshot that saw something)."""
READ_LIMIT = 1000
"""The most entries one read returns (``limit``)."""


@dataclass(frozen=True)
class InboxMessage:
    """One data-link delivery to the node, numbered in its inbox."""

    seq: int
    sender: str
    payload: bytes
    send_time_s: float
    receive_time_s: float
    rssi_dbm: float
    snr_db: float


@dataclass(frozen=True)
class DetectionFix:
    """What the node's camera saw at one snapshot (``time_s``, simulated), numbered per node."""

    seq: int
    time_s: float
    detections: tuple[Detection, ...]


@dataclass(frozen=True)
class Page:
    """One read: the entries after ``since`` (at most ``limit``), the cursor to pass next, and how many entries
    after ``since`` the bounded inbox had already dropped (``missed``)."""

    entries: tuple
    cursor: int
    missed: int


class _Box:
    """A bounded, numbered list of entries (one node's inbox or its detections)."""

    def __init__(self, limit: int):
        self.entries: collections.deque = collections.deque(maxlen=limit)
        self.last_seq = 0

    def next_seq(self) -> int:
        self.last_seq += 1
        return self.last_seq

    def page(self, since: int, limit: int) -> Page:
        since = min(since, self.last_seq)  # a cursor from another run: from now on
        first = self.entries[0].seq if self.entries else self.last_seq + 1
        out = tuple(e for e in self.entries if e.seq > since)[:limit]
        return Page(out, out[-1].seq if out else since, max(0, first - since - 1))


class CompanionBoard:
    """Every node's companion inbox and detections (see the module docstring)."""

    def __init__(self, scenario, nodes):
        self.node_ids = [n.node_id for n in nodes]
        self.node_camps = [n.camp for n in nodes]
        self.seed = int(scenario.seed)
        self.keys = node_keys(self.node_ids)
        index = {n.node_id: n.index for n in nodes}
        self.sensors: dict[int, DetectionSensor] = {}
        """Node index → its camera as a detector (its group's first camera; a node without one detects nothing)."""
        for g in scenario.groups:
            if g.cameras:
                sensor = DetectionSensor.from_camera(g.cameras[0])
                for node_id in g.node_ids():
                    self.sensors[index[node_id]] = sensor
        self._lock = threading.Lock()
        self._open = np.zeros(len(self.node_ids), dtype=bool)
        self._inboxes: dict[int, _Box] = {}
        self._detections: dict[int, _Box] = {}
        self.version = 0
        """Grows with every boundary that added a delivery or a detection to an open inbox."""

    def has_camera(self, index: int) -> bool:
        return index in self.sensors

    def open(self, index: int) -> None:
        """Start keeping node ``index``'s deliveries and detections (no-op when open already)."""
        with self._lock:
            if not self._open[index]:
                self._open[index] = True
                self._inboxes[index] = _Box(INBOX_LIMIT)
                self._detections[index] = _Box(DETECTION_LIMIT)

    @property
    def any_open(self) -> bool:
        return bool(self._inboxes)

    def record(self, deliveries: Deliveries | None, snapshot) -> None:
        """One boundary: the deliveries routed at it (to every node) and the snapshot; stepping thread only."""
        if not self._inboxes:
            return
        with self._lock:
            added = False
            if deliveries is not None and len(deliveries):
                rows = np.nonzero(self._open[deliveries.receiver])[0]
                for i in rows.tolist():
                    d = deliveries[i]
                    box = self._inboxes[int(deliveries.receiver[i])]
                    box.entries.append(
                        InboxMessage(
                            box.next_seq(), d.sender, d.payload, d.send_time_s, d.receive_time_s, d.rssi_dbm, d.snr_db
                        )
                    )
                added = len(rows) > 0
            watching = [k for k in self._detections if k in self.sensors]
            if watching:
                added = self._detect(watching, snapshot) or added
            if added:
                self.version += 1

    def _detect(self, watching: list[int], snapshot) -> bool:
        alive = snapshot.status == NodeStatus.ACTIVE
        found_any = False
        by_sensor: dict[int, list[int]] = {}
        for k in watching:
            by_sensor.setdefault(id(self.sensors[k]), []).append(k)
        for members in by_sensor.values():
            found = detect(
                snapshot.ned_m,
                snapshot.quat_wxyz,
                np.array(members, dtype=np.int64),
                self.sensors[members[0]],
                snapshot.time_s,
                self.seed,
                self.keys,
                alive,
            )
            if not len(found):
                continue
            for i in np.unique(found.observer).tolist():
                seen = found.observation(int(i), self.node_ids, self.node_camps)
                fixes = self._detections[int(i)]
                fixes.entries.append(DetectionFix(fixes.next_seq(), float(snapshot.time_s), tuple(seen)))
                found_any = True
        return found_any

    def messages(self, index: int, since: int = 0, limit: int = READ_LIMIT) -> Page:
        """Node ``index``'s deliveries after ``since`` (it opens the inbox: an unopened one is empty)."""
        self.open(index)
        with self._lock:
            return self._inboxes[index].page(since, limit)

    def detections(self, index: int, since: int = 0, limit: int = READ_LIMIT) -> Page:
        """Node ``index``'s detection fixes after ``since`` (it opens the inbox)."""
        self.open(index)
        with self._lock:
            return self._detections[index].page(since, limit)

    def latest_seq(self, index: int) -> tuple[int, int]:
        """The last message and detection numbers of node ``index`` (0, 0 for an unopened one)."""
        with self._lock:
            box, fixes = self._inboxes.get(index), self._detections.get(index)
            return (box.last_seq if box else 0, fixes.last_seq if fixes else 0)
