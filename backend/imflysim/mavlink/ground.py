"""The ground link under the MAVLink endpoints: each datagram between a node and a ground station crosses the radio.

When the scenario models the ground link (a ``datalink`` section with ``ground_stations``;
docs/datalink.md), every datagram between a node's endpoint and the ground — on its GCS,
offboard and console links alike: one SiK pair per vehicle carries them all — passes a
:class:`GroundGate`, which asks the data link's
:class:`~imflysim.datalink.ground.GroundLink` what becomes of it: dropped (out of range,
the radio's buffer full, lost to noise, terrain or jamming), or delivered at a simulated
arrival time (the radio's queue, airtime, TDM windows, propagation). A datagram that
arrives later than the current simulated time waits in the gate until the simulation gets
there, so delays follow simulated time (×k runs keep the same latency in simulated seconds).

Two gates, one per direction, each where its datagrams are: the MAVLink I/O thread's for
what ground stations send the node (``UP``), the telemetry streamer's (another process)
for what the node sends (``DOWN``). The ground link's state — pairing, distance, levels both
ways, connection, both radios' SiK filters — has one owner, the coordinator
(``sim/datalink.py``), which updates it every :data:`~imflysim.sim.datalink.GROUND_UPDATE_S`
of simulated time; each update is a frozen
:class:`~imflysim.datalink.ground.GroundLinkState` that the snapshot carries
(``Snapshot.ground_link``). The UP gate follows the snapshot's (:meth:`GroundGate.follow`) and
posts it on to the streamer in parts of :data:`STATE_PART_NODES` nodes
(:meth:`GroundGate.follow_part`), so no gate computes a level of its own and none can call a
link up that the coordinator has lost. What each gate owns is its direction's radio queue,
sequence numbers and counters (built from the scenario: :class:`GroundSetup`, plain picklable
data); the draws are keyed per node, direction and datagram, so which process decides
changes nothing.

The ground radio's RADIO_STATUS (what a SiK radio puts on its serial port, ids 51/68) is
sent by the streamer from its gate's figures (:func:`radio_status_message`). The node's own
radio reports to its autopilot the same way, and PX4 slows its streams while that radio's
buffer fills (:func:`px4_rate_mult`): the streamer scales every stream of the node's links
but HEARTBEAT (PX4's constant-rate stream) by it, once a second.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from imflysim.datalink.ground import Direction, GroundLink, GroundLinkState
from imflysim.datalink.sik import RadioSide
from imflysim.schema.scenario import Scenario

SIK_SYSTEM_ID = 51
"""SiK's RADIO_STATUS system id (``'3'``), as QGroundControl recognises it."""
SIK_COMPONENT_ID = 68
"""SiK's RADIO_STATUS component id (``'D'``)."""
STATE_PART_NODES = 100
"""Nodes per part of a ground-link state posted to the streamer (≈ 300 bytes a node pickled: a part stays
well below the control channel's 64 KB message)."""


@dataclass(frozen=True)
class GroundSetup:
    """What a gate needs to build its ground link anywhere (picklable): the scenario."""

    scenario: Scenario

    @staticmethod
    def of(scenario: Scenario | None) -> GroundSetup | None:
        """The setup of ``scenario``'s ground link, ``None`` when it is not modelled (the links stay ideal)."""
        if scenario is None or scenario.datalink is None or not scenario.datalink.models_ground_link:
            return None
        return GroundSetup(scenario)

    def build(self) -> GroundLink:
        """The ground link of every node of the scenario (its stations, radios and lanes; its state comes from
        the owner, :meth:`GroundGate.follow`)."""
        from imflysim.sim.simulation import terrain_of

        return GroundLink.from_scenario(self.scenario, None, terrain_of(self.scenario))


REPORT_NODES = 20
"""Nodes per :class:`RadioReport` (a SiK queue holds at most ≈ 90 datagrams: a report stays under 64 KB pickled)."""


@dataclass(frozen=True)
class RadioReport:
    """What one gate's radios hold, for the other side: per node that changed, the sending radio's queue
    (``(end time, bytes)`` per datagram) and the receiving radio's receive errors. Each direction's queue and
    errors have one owner, the gate that decides that direction's datagrams; the other gate mirrors them."""

    direction: Direction
    queues: tuple[tuple[int, tuple[tuple[float, int], ...]], ...]
    rx_errors: tuple[tuple[int, int], ...]


class GroundGate:
    """One direction of the nodes' MAVLink datagrams through the ground link: the owner's state, this side's queues."""

    def __init__(self, setup: GroundSetup, direction: Direction):
        self.link = setup.build()
        self.direction = direction
        self.time_s = 0.0
        """The simulated time of the latest snapshot the gate has seen."""
        self._held: list[tuple[float, int, Any]] = []
        self._tie = itertools.count()
        self.passed = 0
        self.dropped = 0
        self.delayed = 0
        self._reported: dict[int, tuple[tuple[float, int], ...]] = {}
        """Per node, the queue :meth:`reports` last reported."""
        self._reported_errors: dict[int, int] = {}
        """Per node, the receive errors :meth:`reports` last reported."""
        self._parts: list[GroundLinkState] = []
        """The parts of a state still coming (:meth:`follow_part`)."""

    def tick(self, time_s: float) -> None:
        """A new snapshot at ``time_s``: the gate's clock (held datagrams and queues follow it)."""
        self.time_s = float(time_s)

    @property
    def state(self) -> GroundLinkState:
        """The owner's state the gate decides by (the initial, unconnected one before the first)."""
        return self.link.state

    def follow(self, state: GroundLinkState | None) -> None:
        """The owner's latest state (``Snapshot.ground_link``): this gate decides every datagram by it from now on."""
        if state is not None and state is not self.link.state:
            self.link.follow(state)

    def follow_part(self, part: GroundLinkState) -> None:
        """A part of the owner's state (the streamer's gate gets them over its control channel, in node order):
        followed once the last part of its update has come. Parts of an update left incomplete are dropped."""
        if self._parts and (part.sequence != self._parts[0].sequence or part.first_node == 0):
            self._parts = []  # a new update began: the old one's parts will not be completed
        self._parts.append(part)
        if part.first_node + len(part) == len(self.link.nodes):
            parts, self._parts = self._parts, []
            self.link.follow(GroundLinkState.join(parts))

    def send(self, node: int, size_bytes: int) -> float | None:
        """A datagram of node ``node`` now: its arrival time (simulated s), or ``None`` if it is lost."""
        if not 0 <= node < len(self.link.nodes):
            return self.time_s  # not a node of the scenario's ground link (an external endpoint): ideal
        transfer = self.link.transmit(node, self.direction, size_bytes, self.time_s)
        if not transfer.delivered:
            self.dropped += 1
            return None
        self.passed += 1
        return transfer.arrival_time_s

    def hold(self, arrival_s: float, item: Any) -> None:
        """Keep ``item`` (a datagram and where it goes) until the simulation reaches ``arrival_s``."""
        self.delayed += 1
        heapq.heappush(self._held, (arrival_s, next(self._tie), item))

    def release(self) -> list[Any]:
        """The held items whose arrival time has come, in arrival order."""
        held, out = self._held, []
        while held and held[0][0] <= self.time_s:
            out.append(heapq.heappop(held)[2])
        return out

    @property
    def waiting(self) -> int:
        return len(self._held)

    def connected(self, node: int) -> bool:
        return 0 <= node < len(self.link.nodes) and self.link.connected[node]

    def reports(self, nodes_per_report: int = REPORT_NODES) -> list[RadioReport]:
        """What this direction's radios hold that changed since the last call, in reports of at most
        ``nodes_per_report`` nodes: what the other side's gate mirrors (:meth:`mirror`), so its RADIO_STATUS
        reads this radio's real fill and receive errors."""
        receiving = self._receiving
        errors = self.link.sik[receiving].rx_errors
        queues, counts = [], []
        for node in range(len(self.link.nodes)):
            entries = self.link.queue_of(node, self.direction, self.time_s)
            if entries != self._reported.get(node, ()):
                queues.append((node, entries))
                self._reported[node] = entries
            if errors[node] != self._reported_errors.get(node, 0):
                counts.append((node, errors[node]))
                self._reported_errors[node] = errors[node]
        out = []
        for lo in range(0, max(len(queues), len(counts)), nodes_per_report):
            out.append(
                RadioReport(
                    self.direction, tuple(queues[lo : lo + nodes_per_report]), tuple(counts[lo : lo + nodes_per_report])
                )
            )
        return out

    def mirror(self, report: RadioReport) -> None:
        """The other gate's :class:`RadioReport`: its sending radios' queues and its receiving radios' errors."""
        if report.direction == self.direction:
            raise ValueError(f"a gate mirrors the other direction's radios, not its own ({report.direction.name})")
        side = RadioSide.GROUND if report.direction == Direction.DOWN else RadioSide.AIR
        for node, entries in report.queues:
            if 0 <= node < len(self.link.nodes):
                self.link.mirror_queue(node, report.direction, entries)
        for node, count in report.rx_errors:
            if 0 <= node < len(self.link.nodes):
                self.link.sik[side].rx_errors[node] = count

    @property
    def _receiving(self) -> RadioSide:
        """The radio that receives this direction's datagrams (and counts their receive errors)."""
        return RadioSide.GROUND if self.direction == Direction.DOWN else RadioSide.AIR

    def radio_status(self, node: int) -> dict[str, dict]:
        """Both radios' RADIO_STATUS of node ``node`` as this side knows them (its own queue and errors, the
        other side's as last mirrored), ``{"air": …, "ground": …}``; safe to call from another thread (it
        retries while the gate's thread changes a queue under it)."""
        for _ in range(3):
            try:
                return {
                    side.name.lower(): vars(self.link.radio_status(node, side, self.time_s, drain=False))
                    for side in RadioSide
                }
            except RuntimeError:  # a queue changed while it was read
                continue
        raise RuntimeError(f"node {node}'s radio queues kept changing while they were read")

    def rows(self) -> list[dict]:
        """This direction's rows of ``GET /api/datalink/links`` (the other direction's lanes are unused here)."""
        src_is_node = self.direction == Direction.DOWN
        node_ids = set(self.link.node_ids)
        return [r for r in self.link.link_stats() if (r["src"] in node_ids) == src_is_node]


RADIO_BUFFER_CRITICAL_LOW_PERCENTAGE = 25
RADIO_BUFFER_LOW_PERCENTAGE = 35
RADIO_BUFFER_HALF_PERCENTAGE = 50
"""PX4's thresholds on a radio's ``txbuf`` (``mavlink_main.h``)."""


def px4_rate_mult(mult: float, txbuf_pct: int) -> float:
    """PX4's stream-rate multiplier after one RADIO_STATUS (``Mavlink::update_radio_status``): −20 %
    below the critical level, −2.5 % below the low one, +2.5 % above half, kept in 0.01…1."""
    if txbuf_pct < RADIO_BUFFER_CRITICAL_LOW_PERCENTAGE:
        mult *= 0.80
    elif txbuf_pct < RADIO_BUFFER_LOW_PERCENTAGE:
        mult *= 0.975
    elif txbuf_pct > RADIO_BUFFER_HALF_PERCENTAGE:
        mult *= 1.025
    return min(max(mult, 0.01), 1.0)


def radio_status_message(gate: GroundGate, node: int) -> mav.MAVLink_radio_status_message:
    """The RADIO_STATUS the ground radio paired with node ``node`` puts on its serial port now."""
    s = gate.link.radio_status(node, RadioSide.GROUND, gate.time_s)
    return mav.MAVLink_radio_status_message(
        s.rssi, s.remrssi, s.txbuf, s.noise, s.remnoise, min(s.rxerrors, 0xFFFF), min(s.fixed, 0xFFFF)
    )
