"""The ground link: each node's MAVLink datagrams to and from its ground station, one at a time.

Each node has a ground radio paired with a radio at a ground station (SiK style: one
pair per vehicle, on its own net id and hopping pattern, so pairs do not collide with
each other — the pair's two ends share the air by TDM instead). :meth:`GroundLink.update`
runs once per snapshot, vectorised over nodes × stations: geometry, path loss (the
air-to-ground model), antenna patterns, terrain, shadowing, jamming at both ends; each
node is served by the station of its camp it hears best. It caches, per node and
direction, in plain lists, the per-unit survival of the three counterfactual levels
(thermal noise only; with terrain; with jamming). :meth:`GroundLink.transmit` then
decides one datagram in plain Python (no numpy: it runs for every MAVLink datagram):

- **range**: no serving station within the hard range;
- **queue**: the sending radio's buffer (``queue_limit_bytes``, SiK: its 1850-byte serial
  buffer) cannot take it behind the bytes not yet sent;
- **airtime**: ``units_and_airtime`` of the modem; with ``tdm`` the bytes go out only in
  the sender's own windows (SiK: the node's radio in ``[kT, kT+W)``, the station's in
  ``[kT+W+S, kT+2W+S)``, ``T = 2(W+S)``), spanning windows as SiK splits serial data;
- **loss**: one counter-based uniform per datagram against ``PER = 1 − (1−p)^units`` at
  each level; the cause is the first level that loses it (``snr``, ``line_of_sight``,
  ``jamming``);
- **arrival**: end of airtime + distance/c + ``base_latency_s``.

Both radios' SiK figures (``sik.SikRadios``) follow the link at each update and the
datagrams' receive errors, so :meth:`GroundLink.radio_status` gives RADIO_STATUS as the
radio would. The object holds
only its nodes' state, keyed by node id: a shard can own the ground link of its nodes
and get the same draws as the coordinator would.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.datalink.jamming import JammingField
from imflysim.datalink.messages import CAUSE_CODE, DROP_CAUSES
from imflysim.datalink.network import DatalinkNode
from imflysim.datalink.positions import NodePositions
from imflysim.datalink.propagation import SPEED_OF_LIGHT_MPS, antenna_gain_dbi, mw_to_dbm, path_loss_db
from imflysim.datalink.radio import Radio
from imflysim.datalink.randomness import MASK64, combine, correlated_normal_array, key_of, mix, normal, pair_key
from imflysim.datalink.sik import RadioSide, RadioStatus, SikFigures, SikRadios, rssi_register_array, txbuf_percent
from imflysim.datalink.sites import SitePosition, site_position
from imflysim.datalink.statistics import LinkCounters
from imflysim.datalink.terrain import LineOfSight
from imflysim.physics.terrain import Heightmap
from imflysim.schema.datalink import DatalinkSpec, DropCause, LineOfSightMode

_SNR, _LOS, _JAM = CAUSE_CODE[DropCause.SNR], CAUSE_CODE[DropCause.LINE_OF_SIGHT], CAUSE_CODE[DropCause.JAMMING]
_QUEUE, _RANGE = CAUSE_CODE[DropCause.QUEUE], CAUSE_CODE[DropCause.RANGE]
_HEARTBEAT_BYTES = 21  # a MAVLink 2 HEARTBEAT datagram: what "connected" is judged by
_TO_UNIT = 2.0**-53
_CONNECTED_BELOW_PER = 0.5


class Direction(enum.IntEnum):
    DOWN = 0
    """Node → station (telemetry)."""
    UP = 1
    """Station → node (commands, the ground station's heartbeats)."""


class LinkState(enum.StrEnum):
    CONNECTED = "connected"
    LOST = "lost"


@dataclass(frozen=True)
class LinkEvent:
    """A node's ground link changed: a heartbeat-sized datagram now gets through (or not) both ways."""

    time_s: float
    node_id: str
    station: str | None
    state: LinkState


@dataclass(frozen=True, slots=True)
class GroundTransfer:
    """What became of one datagram: its arrival time, or why it was dropped."""

    delivered: bool
    arrival_time_s: float
    cause: DropCause | None
    station: str | None


_UNREACHABLE = GroundTransfer(False, math.nan, DropCause.RANGE, None)

_PER_NODE = {
    "station_of": 0,
    "distance_m": 0,
    "connected": 0,
    "blocked": 0,
    "rssi_dbm": 1,
    "snr_db": 1,
    "levels_snr_db": 2,
    "log_survive": 2,
    "delay_s": 1,
}
"""The per-node columns of :class:`GroundLinkState` and how deep each is nested (per direction, per level)."""


def _cut(column, depth: int, lo: int, hi: int):
    return column[lo:hi] if depth == 0 else tuple(_cut(c, depth - 1, lo, hi) for c in column)


def _glue(columns: list, depth: int):
    return sum(columns, ()) if depth == 0 else tuple(_glue(list(c), depth - 1) for c in zip(*columns))


def _frozen(column, depth: int):
    return tuple(column) if depth == 0 else tuple(_frozen(c, depth - 1) for c in column)


@dataclass(frozen=True)
class GroundLinkState:
    """Every node's ground link after one :meth:`GroundLink.update` by its one owner (the coordinator's):
    the station each node is paired with, the distance, the levels both ways (per direction: the level at
    the receiving end, the SNR with jamming, the three counterfactual SNRs and their per-unit
    ``log(1 − p)``: thermal noise only, with terrain, with jamming too), the delay, whether the link is
    up, and both ends' SiK filters. Read-only and picklable: a new one per update, which every other
    copy (the MAVLink gates, in the I/O thread and in the streamer process) takes as it is
    (:meth:`GroundLink.follow`), so no copy can see another pairing, level or connection. A long state
    travels in :meth:`part` s of nodes ``first_node …`` (control messages have a size limit) and is put
    back together with :meth:`join`."""

    sequence: int
    """The owner's update number (0: before the first update)."""
    time_s: float
    station_of: tuple[int, ...]
    distance_m: tuple[float, ...]
    connected: tuple[bool, ...]
    blocked: tuple[bool, ...]
    rssi_dbm: tuple[tuple[float, ...], ...]
    snr_db: tuple[tuple[float, ...], ...]
    levels_snr_db: tuple[tuple[tuple[float, ...], ...], ...]
    log_survive: tuple[tuple[tuple[float, ...], ...], ...]
    delay_s: tuple[tuple[float, ...], ...]
    sik: tuple[SikFigures, SikFigures]
    """Per :class:`~imflysim.datalink.sik.RadioSide`: the nodes' radios (air) and their stations' (ground)."""
    first_node: int = 0
    """The first node of a :meth:`part` (0 for a whole state)."""

    def __len__(self) -> int:
        return len(self.station_of)

    def part(self, lo: int, hi: int) -> GroundLinkState:
        """Nodes ``lo … hi−1`` of this state."""
        columns = {name: _cut(getattr(self, name), depth, lo, hi) for name, depth in _PER_NODE.items()}
        sik = (self.sik[0].part(lo, hi), self.sik[1].part(lo, hi))
        return GroundLinkState(self.sequence, self.time_s, **columns, sik=sik, first_node=self.first_node + lo)

    @staticmethod
    def join(parts: Sequence[GroundLinkState]) -> GroundLinkState:
        """One state from its parts, in node order (ValueError if they are not one update's, end to end)."""
        parts = list(parts)
        if not parts or any(p.sequence != parts[0].sequence for p in parts):
            raise ValueError("the parts of a ground-link state come from one update")
        at = 0
        for p in parts:
            if p.first_node != at:
                raise ValueError(f"ground-link state part at node {p.first_node}, expected {at}")
            at += len(p)
        columns = {name: _glue([getattr(p, name) for p in parts], depth) for name, depth in _PER_NODE.items()}
        sik = (SikFigures.join([p.sik[0] for p in parts]), SikFigures.join([p.sik[1] for p in parts]))
        return GroundLinkState(parts[0].sequence, parts[0].time_s, **columns, sik=sik)


class _Levels:
    """An update's working copy of the state's per-node columns (lists), frozen into the next state."""

    def __init__(self, state: GroundLinkState):
        self.station_of: list[int] = list(state.station_of)
        self.distance_m: list[float] = list(state.distance_m)
        self.connected: list[bool] = list(state.connected)
        self.blocked: list[bool] = list(state.blocked)
        self.rssi_dbm: tuple[list[float], ...] = tuple(list(c) for c in state.rssi_dbm)
        self.snr_db: tuple[list[float], ...] = tuple(list(c) for c in state.snr_db)
        self.levels_snr_db: tuple[tuple[list[float], ...], ...] = tuple(
            tuple(list(c) for c in d) for d in state.levels_snr_db
        )
        self.log_survive: tuple[tuple[list[float], ...], ...] = tuple(
            tuple(list(c) for c in d) for d in state.log_survive
        )
        self.delay_s: tuple[list[float], ...] = tuple(list(c) for c in state.delay_s)

    def freeze(self, sequence: int, time_s: float, sik: tuple[SikFigures, SikFigures]) -> GroundLinkState:
        columns = {name: _frozen(getattr(self, name), depth) for name, depth in _PER_NODE.items()}
        return GroundLinkState(sequence, time_s, **columns, sik=sik)


@dataclass(frozen=True)
class GroundStation:
    name: str
    site: SitePosition
    radio: Radio
    camps: frozenset[int]
    key: int


class _Lane:
    """One direction of one node's ground link: the sending radio's queue and timing, the
    draws' key, the counters. (Its levels are the ground link's lists, refreshed by ``update``.)"""

    def __init__(self, direction: Direction, key: int):
        self.direction = direction
        self.key = key
        """Prefix of this lane's per-datagram draws (seed, stream, node, direction)."""
        self.station = -1
        """The station the lane is set up for (it follows the node's on the first datagram after a change)."""
        self.station_name: str | None = None
        self.radio: Radio | None = None
        """The sending radio."""
        self.queue_limit_bytes = 0
        self.tdm_window_s = 0.0
        """0: no TDM."""
        self.tdm_period_s = 0.0
        self.tdm_offset_s = 0.0
        self.frames: dict[int, tuple[float, float]] = {}
        """Error units and airtime by datagram size, for the sending radio."""
        self.detect_units = 0.0
        self.busy_until_s = -math.inf
        self.queue: deque[tuple[float, int]] = deque()
        self.backlog_bytes = 0
        self.sequence = 0
        self.unreachable = 0
        self.counters: LinkCounters | None = None
        self.counters_by_station: dict[int, LinkCounters] = {}

    def serve(self, station: int, name: str, radio: Radio) -> None:
        """Route this lane through ``station``, sending with ``radio``."""
        if radio is not self.radio:
            self.frames = {}
        self.station, self.station_name, self.radio = station, name, radio
        spec = radio.spec
        self.queue_limit_bytes = spec.queue_limit_bytes
        if spec.tdm is None:
            self.tdm_window_s = self.tdm_period_s = self.tdm_offset_s = 0.0
        else:
            self.tdm_window_s = spec.tdm.window_s
            self.tdm_period_s = 2.0 * (spec.tdm.window_s + spec.tdm.silence_s)
            self.tdm_offset_s = 0.0 if self.direction == Direction.DOWN else spec.tdm.window_s + spec.tdm.silence_s
        self.detect_units = radio.modem.detect_units()
        self.counters = self.counters_by_station.get(station)  # made with the first datagram

    def new_counters(self) -> LinkCounters:
        self.counters = self.counters_by_station[self.station] = LinkCounters()
        return self.counters

    def frame(self, size_bytes: int) -> tuple[float, float]:
        got = self.frames.get(size_bytes)
        if got is None:
            assert self.radio is not None, "serve() comes first"
            got = self.frames[size_bytes] = self.radio.modem.units_and_airtime_scalar(size_bytes)
        return got


class _NodeLink:
    """One node's ground link: its id, camp, ground radio and two lanes."""

    def __init__(self, node: DatalinkNode, camp: int, radio: Radio, per_key: int):
        self.node_id = node.node_id
        self.camp = camp
        self.radio = radio
        self.key = key_of(node.node_id)
        self.lanes = (
            _Lane(Direction.DOWN, combine(per_key, self.key, int(Direction.DOWN))),
            _Lane(Direction.UP, combine(per_key, self.key, int(Direction.UP))),
        )


class GroundLink:
    """The ground links of some (or all) nodes of a scenario (:meth:`from_scenario`)."""

    def __init__(
        self,
        spec: DatalinkSpec,
        nodes: Sequence[DatalinkNode],
        camps: Sequence[str],
        origin: tuple[float, float, float],
        seed: int,
        heightmap: Heightmap | None = None,
        flat_elevation_m: float | None = None,
    ):
        self.spec = spec
        self.ideal = not spec.models_ground_link
        self.origin = origin
        self.camps = tuple(camps)
        self.node_ids = tuple(n.node_id for n in nodes)
        self.index = {node_id: k for k, node_id in enumerate(self.node_ids)}
        elevation = origin[2] if flat_elevation_m is None else flat_elevation_m
        self.line_of_sight = LineOfSight(spec.line_of_sight, heightmap, elevation)
        self.propagation = spec.ground_link.propagation
        self.jamming = JammingField(spec.jammers, origin, self.line_of_sight, self.propagation)
        radios: dict[str, Radio] = {}

        def built(radio_spec) -> Radio:
            key = radio_spec.model_dump_json()
            if key not in radios:
                radios[key] = Radio.build(radio_spec)
            return radios[key]

        self.stations = tuple(
            GroundStation(
                s.name,
                site_position(s.position, s.antenna_height_m, origin, self.line_of_sight.ground),
                built(s.radio or spec.ground_link.radio),
                frozenset(range(len(self.camps)))
                if s.camps is None
                else frozenset(self.camps.index(c) for c in s.camps),
                key_of(s.name),
            )
            for s in spec.ground_stations
        )
        base = combine(int(seed) & MASK64, key_of("datalink"), key_of("ground"))
        self._per_key = combine(base, key_of("per"))
        self._shadow_key = combine(base, key_of("shadowing"))
        self.nodes = [
            _NodeLink(n, self.camps.index(n.camp), built(spec.ground_radio(n.group)), self._per_key) for n in nodes
        ]
        self.time_s = 0.0
        self.station_jamming_mw = np.zeros(len(self.stations))
        self.station_noise_dbm = np.array([s.radio.noise_dbm for s in self.stations])
        self.station_noise_mw = np.array([s.radio.noise_mw for s in self.stations])
        self.station_radios = list(dict.fromkeys(s.radio for s in self.stations))
        self.station_radio_of = np.array([self.station_radios.index(s.radio) for s in self.stations], dtype=np.int64)
        self.station_base_latency_s = np.array([s.radio.spec.base_latency_s for s in self.stations])
        self.station_heartbeat_units = np.array(
            [s.radio.modem.units_and_airtime_scalar(_HEARTBEAT_BYTES)[0] for s in self.stations]
        )
        n = len(self.nodes)
        node_noise = rssi_register_array(np.array([link.radio.noise_dbm for link in self.nodes]))
        self.sik = (SikRadios(node_noise), SikRadios(node_noise))
        """Per RadioSide: the SiK figures of the nodes' radios (air) and of their stations' (ground): the
        filters (the owner's, run by :meth:`update`) and the receive errors of the datagrams decided here."""
        nan, zero = (math.nan,) * n, (0.0,) * n
        self.state = GroundLinkState(
            0,
            0.0,
            (-1,) * n,
            nan,
            (False,) * n,
            (False,) * n,
            (nan, nan),
            (nan, nan),
            ((nan,) * 3, (nan,) * 3),
            ((zero,) * 3, (zero,) * 3),
            (zero, zero),
            (self.sik[0].figures(), self.sik[1].figures()),
        )
        """The links as the latest update left them: this copy's own (:meth:`update`), or its owner's
        (:meth:`follow`). Read-only: what every datagram is decided by (plain tuples, read one at a time)."""

    # the state's columns, as this copy sees them
    @property
    def station_of(self) -> tuple[int, ...]:
        return self.state.station_of

    @property
    def distance_m(self) -> tuple[float, ...]:
        return self.state.distance_m

    @property
    def connected(self) -> tuple[bool, ...]:
        return self.state.connected

    @property
    def blocked(self) -> tuple[bool, ...]:
        return self.state.blocked

    @property
    def rssi_dbm(self) -> tuple[tuple[float, ...], ...]:
        """Per direction: the level at the receiving end."""
        return self.state.rssi_dbm

    @property
    def snr_db(self) -> tuple[tuple[float, ...], ...]:
        """Per direction: the SNR with jamming at the receiving end."""
        return self.state.snr_db

    @property
    def levels_snr_db(self) -> tuple[tuple[tuple[float, ...], ...], ...]:
        """Per direction, per level (thermal noise only, with terrain, with jamming too): the SNR."""
        return self.state.levels_snr_db

    @property
    def log_survive(self) -> tuple[tuple[tuple[float, ...], ...], ...]:
        """Per direction, per level: log(1 − unit error)."""
        return self.state.log_survive

    @property
    def delay_s(self) -> tuple[tuple[float, ...], ...]:
        """Per direction: propagation plus the sending radio's base latency."""
        return self.state.delay_s

    def follow(self, state: GroundLinkState) -> None:
        """Take the owner's state (a copy that decides datagrams but does not update: the MAVLink gates).
        ValueError, changing nothing, if it is not a whole state of this link's nodes."""
        if state.first_node != 0 or len(state) != len(self.nodes):
            raise ValueError(
                f"a ground-link state of nodes {state.first_node}…{state.first_node + len(state) - 1}, "
                f"this ground link has {len(self.nodes)}"
            )
        self.state = state
        self.time_s = state.time_s

    @staticmethod
    def from_scenario(
        scenario, node_ids: Sequence[str] | None = None, heightmap: Heightmap | None = None
    ) -> GroundLink:
        """The ground links of a scenario's nodes (or of ``node_ids``, e.g. one shard's)."""
        spec = scenario.datalink if scenario.datalink is not None else DatalinkSpec(enabled=False)
        nodes = [DatalinkNode(i, g.camp, g.name) for g in scenario.groups for i in g.node_ids()]
        if node_ids is not None:
            wanted = set(node_ids)
            unknown = sorted(wanted - {n.node_id for n in nodes})
            if unknown:
                raise ValueError(f"no nodes {unknown} in scenario {scenario.name!r}")
            nodes = [n for n in nodes if n.node_id in wanted]
        o = scenario.origin
        return GroundLink(
            spec,
            nodes,
            [c.name for c in scenario.camps],
            (o.lat_deg, o.lon_deg, o.alt_m),
            scenario.seed,
            heightmap,
            scenario.terrain_elevation_m,
        )

    def switch_jammer(self, name: str, active: bool | None) -> None:
        self.jamming.switch(name, active)

    # ----------------------------------------------------------------------------------------------------------
    # once per snapshot

    def update(self, time_s: float, positions: NodePositions) -> list[LinkEvent]:
        """Recompute every node's link to its best station at ``time_s``; returns the link changes."""
        if len(positions) != len(self.nodes):
            raise ValueError(f"positions for {len(positions)} nodes, this ground link has {len(self.nodes)}")
        self.time_s = float(time_s)
        if self.ideal or not self.nodes:
            return []
        active = self.jamming.active(time_s) if self.jamming else np.zeros(0, dtype=bool)
        for k, st in enumerate(self.stations):
            if active.any():
                s = st.site
                power = self.jamming.power_mw(
                    st.radio,
                    np.array([s.north_m]),
                    np.array([s.east_m]),
                    np.array([s.down_m]),
                    np.array([s.lat_deg]),
                    np.array([s.lon_deg]),
                    np.array([s.alt_amsl_m]),
                    np.array([s.height_agl_m]),
                )[:, 0]
                self.station_jamming_mw[k] = float(power[active].sum())
            else:
                self.station_jamming_mw[k] = 0.0
        events = []
        by_radio: dict[int, list[int]] = {}
        for i, link in enumerate(self.nodes):
            by_radio.setdefault(id(link.radio), []).append(i)
        w = _Levels(self.state)
        for members in by_radio.values():
            events += self._update_group(w, np.array(members), positions, active)
        self.state = w.freeze(self.state.sequence + 1, self.time_s, (self.sik[0].figures(), self.sik[1].figures()))
        return events

    def _update_group(
        self, w: _Levels, members: np.ndarray, positions: NodePositions, active: np.ndarray
    ) -> list[LinkEvent]:
        """Nodes sharing one ground radio: their levels to every station, the best station each."""
        radio = self.nodes[members[0]].radio
        p = positions
        north, east, down = p.north_m[members], p.east_m[members], p.down_m[members]
        valid = np.isfinite(north) & np.isfinite(east) & np.isfinite(down)
        camps = np.array([self.nodes[i].camp for i in members])
        keys = np.array([self.nodes[i].key for i in members], dtype=np.uint64)
        n_st = len(self.stations)
        shape = (n_st, len(members))
        rssi = {d: np.full(shape, -np.inf) for d in Direction}
        los = np.zeros(shape)
        blocked = np.zeros(shape, dtype=bool)
        distance = np.full(shape, np.inf)
        for k, st in enumerate(self.stations):
            s = st.site
            dn, de, dd = north - s.north_m, east - s.east_m, down - s.down_m
            d = np.sqrt(dn * dn + de * de + dd * dd)
            loss = path_loss_db(
                self.propagation,
                radio.frequency_hz,
                d,
                np.sqrt(dn * dn + de * de),
                np.full(d.shape, s.height_agl_m),
                p.height_agl_m[members],
            )
            ob = self.line_of_sight.obstruction(
                np.full(d.shape, s.north_m),
                np.full(d.shape, s.east_m),
                np.full(d.shape, s.alt_amsl_m),
                p.north_m[members],
                p.east_m[members],
                p.alt_amsl_m[members],
                d,
                radio.frequency_hz,
            )
            gains = antenna_gain_dbi(st.radio.spec.antenna, dn, de, dd) + antenna_gain_dbi(
                radio.spec.antenna, -dn, -de, -dd
            )
            shadow: float | np.ndarray = 0.0
            prop = self.propagation
            if prop.shadowing_sigma_db > 0 and prop.shadowing_correlation_s > 0:
                shadow = prop.shadowing_sigma_db * correlated_normal_array(
                    self._shadow_key,
                    pair_key(keys, np.full(keys.shape, st.key, dtype=np.uint64)),
                    np.full(keys.shape, self.time_s),
                    prop.shadowing_correlation_s,
                )
            common = gains - loss - ob.loss_db + shadow
            serves = np.array([c in st.camps for c in camps]) & valid
            reach = serves & (d <= min(radio.max_range_m, st.radio.max_range_m))
            rssi[Direction.DOWN][k] = np.where(reach, radio.spec.tx_power_dbm + common, -np.inf)
            rssi[Direction.UP][k] = np.where(reach, st.radio.spec.tx_power_dbm + common, -np.inf)
            los[k], blocked[k], distance[k] = ob.loss_db, ob.blocked, np.where(reach, d, np.inf)
        best = np.argmax(rssi[Direction.DOWN], axis=0) if n_st else np.zeros(len(members), dtype=np.int64)
        cols = np.arange(len(members))
        has = np.isfinite(rssi[Direction.DOWN][best, cols]) if n_st else np.zeros(len(members), dtype=bool)
        jam_node = np.zeros(len(members))
        if active.any():
            jam = self.jamming.power_mw(
                radio,
                north,
                east,
                down,
                p.lat_deg[members],
                p.lon_deg[members],
                p.alt_amsl_m[members],
                p.height_agl_m[members],
            )
            jam_node = np.nan_to_num(jam[active].sum(axis=0))
        # the chosen station's levels, vectorised over the nodes
        pick = best, cols
        distance_m = np.where(has, distance[pick], np.nan)
        blocked_now = blocked[pick] & (self.line_of_sight.spec.mode == LineOfSightMode.BLOCK)
        st_noise_dbm = self.station_noise_dbm[best] if n_st else np.zeros(len(members))
        st_noise_mw = self.station_noise_mw[best] if n_st else np.zeros(len(members))
        rise = {
            Direction.UP: mw_to_dbm(radio.noise_mw + jam_node) - radio.noise_dbm,
            Direction.DOWN: (mw_to_dbm(st_noise_mw + self.station_jamming_mw[best]) - st_noise_dbm)
            if n_st
            else np.zeros(len(members)),
        }
        columns = {}
        for d in Direction:
            level = np.where(has, rssi[d][pick], -300.0)  # (no station: the row is not used)
            snr_los = level - (st_noise_dbm if d == Direction.DOWN else radio.noise_dbm)
            levels = np.stack([snr_los + los[pick], snr_los, snr_los - rise[d]], axis=1)
            survive = np.empty_like(levels)
            senders = np.zeros(len(members), dtype=np.int64) if d == Direction.DOWN else self.station_radio_of[best]
            for r in np.unique(senders):
                sender = radio if d == Direction.DOWN else self.station_radios[r]
                m = senders == r
                survive[m] = sender.modem.curve.log_survival_at(levels[m])
                survive[m & blocked_now, 1:] = -np.inf
            columns[d] = (level, levels, survive)
        heartbeat = [
            np.full(len(members), radio.modem.units_and_airtime_scalar(_HEARTBEAT_BYTES)[0]),
            self.station_heartbeat_units[best] if n_st else np.zeros(len(members)),
        ]
        connected = has & np.all(
            [-np.expm1(heartbeat[d] * columns[d][2][:, 2]) < _CONNECTED_BELOW_PER for d in Direction], axis=0
        )
        # SiK figures of both ends: noise readings; RSSI while the link is up (TDM packets both ways)
        receiving = {Direction.DOWN: RadioSide.GROUND, Direction.UP: RadioSide.AIR}
        for d in Direction:
            end_noise = (st_noise_dbm if d == Direction.DOWN else np.full(len(members), radio.noise_dbm)) + rise[d]
            heard = has if d == Direction.DOWN else np.ones(len(members), dtype=bool)
            self.sik[receiving[d]].sample_noise(members[heard], rssi_register_array(end_noise[heard]))
        up = members[connected]
        for d in Direction:
            self.sik[receiving[d]].hear(up, rssi_register_array(columns[d][0][connected]), self.time_s)
        self.sik[RadioSide.AIR].learn_remote(up, self.sik[RadioSide.GROUND])
        self.sik[RadioSide.GROUND].learn_remote(up, self.sik[RadioSide.AIR])
        was = np.array([w.connected[i] for i in members.tolist()])
        station = np.where(has, best, -1)
        if len(members) == len(self.nodes):
            w.station_of[:], w.distance_m[:] = station.tolist(), distance_m.tolist()
            w.blocked[:], w.connected[:] = blocked_now.tolist(), connected.tolist()
        else:
            for i, k, dist, blk, now in zip(
                members.tolist(), station.tolist(), distance_m.tolist(), blocked_now.tolist(), connected.tolist()
            ):
                w.station_of[i], w.distance_m[i], w.blocked[i], w.connected[i] = k, dist, blk, now
        for d in Direction:
            level, levels, survive = columns[d]
            sender_base = (
                np.full(len(members), radio.spec.base_latency_s)
                if d == Direction.DOWN
                else self.station_base_latency_s[best]
                if n_st
                else np.zeros(len(members))
            )
            values = (
                level.tolist(),
                levels[:, 2].tolist(),
                *levels.T.tolist(),
                *survive.T.tolist(),
                (distance_m / SPEED_OF_LIGHT_MPS + sender_base).tolist(),
            )
            tables = (w.rssi_dbm[d], w.snr_db[d], *w.levels_snr_db[d], *w.log_survive[d], w.delay_s[d])
            whole = len(members) == len(self.nodes)  # one radio for every node: members are 0 … n−1
            for table, column in zip(tables, values):
                if whole:
                    table[:] = column
                else:
                    for i, v in zip(members.tolist(), column):
                        table[i] = v
        events = []
        for col in np.flatnonzero(connected != was).tolist():
            i = int(members[col])
            k = w.station_of[i]
            events.append(
                LinkEvent(
                    self.time_s,
                    self.nodes[i].node_id,
                    self.stations[k].name if k >= 0 else None,
                    LinkState.CONNECTED if w.connected[i] else LinkState.LOST,
                )
            )
        return events

    # ----------------------------------------------------------------------------------------------------------
    # once per datagram

    def transmit(self, node: int, direction: Direction, size_bytes: int, time_s: float) -> GroundTransfer:
        """Send one datagram of ``size_bytes`` between node ``node`` (index in this ground link)
        and its station at ``time_s``; what became of it."""
        if self.ideal:
            return GroundTransfer(True, time_s, None, None)
        link = self.nodes[node]
        lane = link.lanes[direction]
        state = self.state
        station = state.station_of[node]
        if station < 0:
            lane.unreachable += 1
            return _UNREACHABLE
        if lane.station != station:
            st = self.stations[station]
            lane.serve(station, st.name, link.radio if direction == Direction.DOWN else st.radio)
        queue = lane.queue
        while queue and queue[0][0] <= time_s:
            lane.backlog_bytes -= queue.popleft()[1]
        counters = lane.counters or lane.new_counters()
        distance_m = state.distance_m[node]
        if lane.backlog_bytes + size_bytes > lane.queue_limit_bytes:
            counters.record(time_s, _QUEUE, size_bytes, math.nan, math.nan, math.nan, distance_m)
            return GroundTransfer(False, math.nan, DropCause.QUEUE, lane.station_name)
        units, airtime = lane.frame(size_bytes)
        begin = time_s if time_s > lane.busy_until_s else lane.busy_until_s
        if lane.tdm_window_s:
            end = _tdm_finish(begin, airtime, lane.tdm_window_s, lane.tdm_period_s, lane.tdm_offset_s)
        else:
            end = begin + airtime
        lane.busy_until_s = end
        queue.append((end, size_bytes))
        lane.backlog_bytes += size_bytes
        seq = lane.sequence
        lane.sequence = seq + 1
        u = (mix(lane.key ^ seq) >> 11) * _TO_UNIT
        survive = state.log_survive[direction]
        clean, los, jam = survive[0][node], survive[1][node], survive[2][node]
        prop = self.propagation
        if prop.shadowing_sigma_db > 0 and prop.shadowing_correlation_s == 0:
            assert lane.radio is not None, "a lane sends only once served"
            shift = prop.shadowing_sigma_db * normal(combine(self._shadow_key, lane.key, seq))
            clean, los, jam = _log_survival(
                lane.radio.modem.curve,
                [levels[node] + shift for levels in state.levels_snr_db[direction]],
                state.blocked[node],
            )
        if u >= -math.expm1(units * jam):  # the PER with everything; the levels below only for a loss
            latency = end + state.delay_s[direction][node] - time_s
            counters.record(
                time_s,
                -1,
                size_bytes,
                latency,
                state.rssi_dbm[direction][node],
                state.snr_db[direction][node],
                distance_m,
            )
            return GroundTransfer(True, time_s + latency, None, lane.station_name)
        cause = _SNR if u < -math.expm1(units * clean) else _LOS if u < -math.expm1(units * los) else _JAM
        counters.record(time_s, cause, size_bytes, math.nan, math.nan, math.nan, distance_m)
        if lane.detect_units and u >= -math.expm1(lane.detect_units * jam):  # seen, but its CRC fails
            self.sik[RadioSide.GROUND if direction == Direction.DOWN else RadioSide.AIR].corrupted(node)
        return GroundTransfer(False, math.nan, DROP_CAUSES[cause], lane.station_name)

    # ----------------------------------------------------------------------------------------------------------
    # figures

    def queue_of(self, node: int, direction: Direction, time_s: float) -> tuple[tuple[float, int], ...]:
        """What one direction's sending radio still holds at ``time_s``: ``(end time, bytes)`` per datagram."""
        lane = self.nodes[node].lanes[direction]
        queue = lane.queue
        while queue and queue[0][0] <= time_s:
            lane.backlog_bytes -= queue.popleft()[1]
        return tuple(queue)

    def mirror_queue(self, node: int, direction: Direction, entries: tuple[tuple[float, int], ...]) -> None:
        """Take another copy's queue of one direction (:meth:`queue_of`) for this one's figures: a copy
        that never sends that way (the MAVLink side of the other direction) reports the real buffer fill."""
        link = self.nodes[node]
        lane = link.lanes[direction]
        station = self.state.station_of[node]
        if station >= 0 and lane.station != station:
            st = self.stations[station]
            lane.serve(station, st.name, link.radio if direction == Direction.DOWN else st.radio)
        lane.queue = deque((float(end), int(size)) for end, size in entries)
        lane.backlog_bytes = sum(size for _, size in lane.queue)

    def radio_status(self, node: int, side: RadioSide, time_s: float, drain: bool = True) -> RadioStatus:
        """RADIO_STATUS of one end of a node's ground link at ``time_s`` (SiK scaling, ``sik.py``);
        ``drain`` False: the queue is read, not changed (a reader on another thread)."""
        link = self.nodes[node]
        lane = link.lanes[Direction.DOWN if side == RadioSide.AIR else Direction.UP]  # what this end sends
        queue = lane.queue
        if drain:
            while queue and queue[0][0] <= time_s:
                lane.backlog_bytes -= queue.popleft()[1]
            backlog = lane.backlog_bytes
        else:
            backlog = sum(size for end, size in queue if end > time_s)
        radio = lane.radio if lane.radio is not None else link.radio
        txbuf = txbuf_percent(backlog, radio.spec.queue_limit_bytes)
        errors = self.sik[side]
        return self.state.sik[side].status(node, txbuf, errors.rx_errors[node], errors.corrected_packets[node], time_s)

    def link_stats(self, node_id: str | None = None, camp: str | None = None) -> list[dict]:
        """Ground links as ``GET /api/datalink/links`` rows (down: node → station, up: station → node)."""
        rows = []
        for link in self.nodes:
            if node_id is not None and link.node_id != node_id:
                continue
            if camp is not None and self.camps[link.camp] != camp:
                continue
            for k in sorted(set(link.lanes[0].counters_by_station) | set(link.lanes[1].counters_by_station)):
                name = self.stations[k].name
                for lane, (src, dst) in zip(link.lanes, ((link.node_id, name), (name, link.node_id))):
                    counters = lane.counters_by_station.get(k)
                    if counters is not None:
                        rows.append(counters.row(src, dst))
        return rows

    def node_stats(self, node_id: str) -> dict:
        """One node's ground link: station, distance, levels, connection and both radios' RADIO_STATUS."""
        if node_id not in self.index:
            raise KeyError(f"no node {node_id!r} in this ground link")
        i = self.index[node_id]
        k = self.station_of[i]
        down, up = self.nodes[i].lanes

        def level(x: float) -> float | None:
            return None if not math.isfinite(x) else round(x, 2)

        rssi = [level(self.rssi_dbm[d][i]) if k >= 0 else None for d in Direction]
        snr = [level(self.snr_db[d][i]) if k >= 0 else None for d in Direction]
        return {
            "node_id": node_id,
            "station": self.stations[k].name if k >= 0 else None,
            "connected": self.connected[i],
            "distance_m": level(self.distance_m[i]) if k >= 0 else None,
            "downlink": {"rssi_dbm": rssi[Direction.DOWN], "snr_db": snr[Direction.DOWN]},
            "uplink": {"rssi_dbm": rssi[Direction.UP], "snr_db": snr[Direction.UP]},
            "unreachable": {"down": down.unreachable, "up": up.unreachable},
            "radio_status": {side.name.lower(): vars(self.radio_status(i, side, self.time_s)) for side in RadioSide},
        }


def _tdm_finish(begin_s: float, airtime_s: float, window_s: float, period_s: float, offset_s: float) -> float:
    """When ``airtime_s`` of sending that starts at ``begin_s`` ends, sending only in the windows
    ``[k·period + offset, k·period + offset + window)``."""
    k = math.floor((begin_s - offset_s) / period_s)
    t, remaining = begin_s, airtime_s
    while True:
        window_start = k * period_s + offset_s
        window_end = window_start + window_s
        if t < window_end:
            t = max(t, window_start)
            available = window_end - t
            if remaining <= available:
                return t + remaining
            remaining -= available
        k += 1


def _log_survival(curve, levels_snr_db, blocked: bool) -> tuple[float, float, float]:
    """log(1 − unit error) at the three levels (thermal, terrain, jamming); a blocked path loses all."""
    clean, los, jam = (curve.log_survival_scalar(x) for x in levels_snr_db)
    if blocked:
        los = jam = -math.inf
    return clean, los, jam
