"""The running data link, fed to the referee's overlays: ground stations, jamming zones, links by quality.

Every :data:`FEED_S` of simulated time :class:`DatalinkFeed` reads the coordinator's data
link (``sim/datalink.py``, under its lock) and replaces the overlays' inputs
(``overlays.py``), which the layers draw (each with its checkbox in the panel):

- **ground stations**, where their antennas are, in their camp's colour (a station that
  serves several camps is drawn white);
- **jamming zones**: a zone jammer's sphere as a cylinder of its radius; a transmitter's
  reach — where its power at a receiver of the ground-link radio equals that radio's noise
  floor, in free space — as its radius; drawn strong while the jammer is on, faint while off;
- **links**: each node's ground link (node → its station) with the probability that a
  heartbeat-sized datagram gets through both ways as its quality, and every inter-UAV link
  that carried traffic since the last feed with the share of its receptions that arrived
  (quality 1: all arrived, 0: all lost). At most :data:`MAX_LINKS` are drawn (the most recent).
"""

from __future__ import annotations

import math

from imflysim.datalink.ground import Direction
from imflysim.datalink.radio import Radio
from imflysim.referee.overlays import GroundStation, JammingZone, LinkEdge, Overlays

FEED_S = 0.5
"""Simulated seconds between two feeds."""
MAX_LINKS = 3000
SPEED_OF_LIGHT_MPS = 299_792_458.0


def _enu(north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
    return (float(east_m), float(north_m), float(-down_m))


class DatalinkFeed:
    """Feeds one referee's overlays from the running simulation's data link."""

    def __init__(self) -> None:
        self._link: object | None = None
        self._due_s = -math.inf
        self._previous: dict[tuple[int, int], tuple[int, int]] = {}
        """Per inter-UAV link (src, dst): (delivered, dropped) at the last feed."""
        self.feeds = 0

    def feed(self, overlays: Overlays, link, time_s: float) -> bool:
        """Replace the overlays' data-link inputs from ``link`` (a :class:`~imflysim.sim.datalink.SimulationLink`,
        or ``None``: nothing to show) when due. Returns whether it fed. A data link with nothing modelled
        (ideal) feeds nothing: the overlays stay free for other feeders."""
        if link is not None and not link.modelled:
            link = None
        if link is not self._link:  # another simulation (a reset, another scenario): start over
            self._link, self._due_s, self._previous = link, -math.inf, {}
            if link is None:
                overlays.set_ground_stations([])
                overlays.set_jamming_zones([])
                overlays.set_links([])
                return True
        if link is None or time_s < self._due_s:
            return False
        self._due_s = time_s + FEED_S
        stations = [
            GroundStation(
                s["name"], _enu(s["north_m"], s["east_m"], s["down_m"]), s["camps"][0] if len(s["camps"]) == 1 else None
            )
            for s in link.stations()
        ]
        overlays.set_ground_stations(stations)
        overlays.set_jamming_zones(self._zones(link, time_s))
        edges = self._ground_edges(link) + self._inter_uav_edges(link)
        overlays.set_links(edges[-MAX_LINKS:])
        self.feeds += 1
        return True

    @staticmethod
    def _zones(link, time_s: float) -> list[JammingZone]:
        zones = []
        radio = None
        for j in link.jammers(time_s):
            if j["radius_m"] is not None:
                radius = float(j["radius_m"])
            else:  # free space: EIRP + G_rx − 20·log10(4πd/λ) = the ground-link radio's noise floor
                if radio is None:
                    radio = Radio.build(link.ground_link.spec.ground_link.radio)
                wavelength_m = SPEED_OF_LIGHT_MPS / radio.frequency_hz
                margin_db = j["eirp_dbm"] + radio.spec.antenna.gain_dbi - radio.noise_dbm
                radius = wavelength_m / (4 * math.pi) * 10 ** (margin_db / 20)
            radius = min(max(radius, 1.0), 1e6)
            zones.append(
                JammingZone(
                    j["name"],
                    _enu(j["north_m"], j["east_m"], j["down_m"]),
                    radius,
                    ceiling_m=min(max(radius, 50.0), 1000.0),
                    strength=1.0 if j["active"] else 0.05,
                )
            )
        return zones

    @staticmethod
    def _ground_edges(link) -> list[LinkEdge]:
        def read(ground) -> list[LinkEdge]:
            if ground.ideal:
                return []
            edges = []
            for i, k in enumerate(ground.station_of):
                if k < 0:
                    continue
                units = float(ground.station_heartbeat_units[k])
                down = ground.log_survive[Direction.DOWN][2][i]
                up = ground.log_survive[Direction.UP][2][i]
                quality = math.exp(units * (down + up))  # P(a heartbeat gets through) down × up
                if not math.isfinite(quality):  # no level (a node without a position): drawn lost
                    quality = 0.0
                edges.append(LinkEdge(ground.node_ids[i], ground.stations[k].name, min(max(quality, 0.0), 1.0)))
            return edges

        return link.read_ground(read)

    def _inter_uav_edges(self, link) -> list[LinkEdge]:
        def read(router) -> tuple:
            table = router.links
            src, dst = table.endpoints()
            n = len(src)
            return src.copy(), dst.copy(), table.delivered[:n].copy(), table.dropped[:n].sum(axis=1), router.node_ids

        src, dst, delivered, dropped, names = link.read(read)
        previous, edges = self._previous, []
        current: dict[tuple[int, int], tuple[int, int]] = {}
        for s, d, ok, lost in zip(src.tolist(), dst.tolist(), delivered.tolist(), dropped.tolist()):
            key = (s, d)
            current[key] = (ok, lost)
            ok0, lost0 = previous.get(key, (0, 0))
            total = (ok - ok0) + (lost - lost0)
            if total > 0 and s != d:
                edges.append(LinkEdge(names[s], names[d], (ok - ok0) / total))
        self._previous = current
        return edges
