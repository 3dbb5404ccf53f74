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
for what the node sends (``DOWN``). Each builds its own ground link from the scenario
(:class:`GroundSetup`, plain picklable data) and updates it from the same snapshots (every
:data:`~imflysim.sim.datalink.GROUND_UPDATE_S` of simulated time), so their pairing,
levels and connection agree with the coordinator's (``sim/datalink.py``); the draws are
keyed per node, direction and datagram, so which process decides changes nothing.

The ground radio's RADIO_STATUS (what a SiK radio puts on its serial port, ids 51/68) is
sent by the streamer from its gate's figures (:func:`radio_status_message`). The node's own
radio reports to its autopilot the same way, and PX4 slows its streams while that radio's
buffer fills (:func:`px4_rate_mult`): the streamer scales every stream of the node's links
but HEARTBEAT (PX4's constant-rate stream) by it, once a second.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from imflysim.datalink.ground import Direction, GroundLink
from imflysim.datalink.positions import NodePositions
from imflysim.datalink.sik import RadioSide
from imflysim.datalink.terrain import Ground
from imflysim.schema.scenario import Scenario

SIK_SYSTEM_ID = 51
"""SiK's RADIO_STATUS system id (``'3'``), as QGroundControl recognises it."""
SIK_COMPONENT_ID = 68
"""SiK's RADIO_STATUS component id (``'D'``)."""
UPDATE_S = 0.1
"""Simulated seconds between two updates of a gate's levels (the coordinator's GROUND_UPDATE_S)."""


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

    def build(self) -> tuple[GroundLink, Ground]:
        """The ground link of every node of the scenario, and the ground under it (the simulation's heightmap)."""
        from imflysim.sim.simulation import terrain_of

        scenario = self.scenario
        terrain = terrain_of(scenario)
        return GroundLink.from_scenario(scenario, None, terrain), Ground(terrain, scenario.terrain_elevation_m)


class GroundGate:
    """One direction of every node's MAVLink datagrams through the ground link."""

    def __init__(self, setup: GroundSetup, direction: Direction):
        self.link, self.ground = setup.build()
        self.direction = direction
        o = setup.scenario.origin
        self.origin = (o.lat_deg, o.lon_deg, o.alt_m)
        self.time_s = 0.0
        """The simulated time of the latest snapshot the gate has seen."""
        self._due_s = -math.inf
        self._held: list[tuple[float, int, Any]] = []
        self._tie = itertools.count()
        self.passed = 0
        self.dropped = 0
        self.delayed = 0
        self._reported: dict[int, tuple[tuple[float, int], ...]] = {}
        """Per node, the queue :meth:`queues` last reported."""

    def update(self, time_s: float, lat_deg: np.ndarray, lon_deg: np.ndarray, alt_amsl_m: np.ndarray) -> None:
        """A new snapshot at ``time_s`` (the nodes' positions): the gate's clock, and every
        :data:`UPDATE_S` the links' levels."""
        self.time_s = float(time_s)
        if time_s < self._due_s:
            return
        self._due_s = time_s + UPDATE_S
        n = len(self.link.nodes)
        positions = NodePositions.from_geodetic(lat_deg[:n], lon_deg[:n], alt_amsl_m[:n], self.origin, self.ground)
        self.link.update(time_s, positions)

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

    def queues(self) -> dict[int, tuple[tuple[float, int], ...]]:
        """This direction's radio queues that changed since the last call (empty ones that were not):
        what the other process's gate mirrors (:meth:`mirror`) for the RADIO_STATUS ``txbuf``."""
        changed = {}
        for node in range(len(self.link.nodes)):
            entries = self.link.queue_of(node, self.direction, self.time_s)
            if entries != self._reported.get(node, ()):
                changed[node] = entries
                self._reported[node] = entries
        return changed

    def mirror(self, direction: Direction, queues: dict[int, tuple[tuple[float, int], ...]]) -> None:
        """The other gate's queues (:meth:`queues`), so this side's RADIO_STATUS reports that radio's fill."""
        for node, entries in queues.items():
            if 0 <= node < len(self.link.nodes):
                self.link.mirror_queue(node, direction, entries)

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
