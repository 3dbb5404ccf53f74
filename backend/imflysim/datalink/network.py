"""The inter-UAV data link: every message between nodes passes through :class:`DataLink`.

The router runs where the lockstep coordinator runs. Each snapshot period the
coordinator gives it the nodes' positions (:meth:`DataLink.update_positions`) and the
messages the shards' onboard algorithms sent (:meth:`DataLink.step`), and gets back what
arrived by then (:class:`~imflysim.datalink.messages.StepResult`) to hand to the
receiving shards. What happens to a message:

1. **Queue.** The sender's radio sends its messages one after the other: a message
   starts when the radio is free, and is dropped (``queue``) if it does not fit behind
   the bytes still waiting (``queue_limit_bytes``).
2. **Air.** It occupies its channel for its airtime (modem: frames, overhead, rate).
   Every node on the channel within the sender's hard range hears it (spatial grid);
   the addressed ones (broadcast: all; camp/group: members; unicast: the one) try to
   receive it. An addressee beyond range gets a ``range`` drop, one on another channel a
   ``channel`` drop.
3. **Link budget** per hearer: TX power + antenna gains (patterns towards each other) −
   path loss (the air-to-air model) + shadowing (per link, symmetric, smooth in time) −
   terrain (line of sight).
4. **Medium: unslotted ALOHA with capture.** A reception is decided once every
   transmission that could overlap it is known (its end is past). Its SINR counts the
   thermal noise, the active jammers, and the full power of every other transmission on
   the channel that overlaps it in time at that receiver (a receiver that transmits
   meanwhile hears nothing: half duplex). The packet survives with ``1 − PER(SINR)``,
   one counter-based uniform per (message, receiver).
5. **Cause.** A loss is put down to the first impairment, in the order thermal noise
   (``snr``), terrain (``line_of_sight``), jamming (``jamming``), other transmissions
   (``collision``), whose addition makes the same uniform fall below the PER.
6. **Arrival** at ``end + distance/c + base_latency_s``: latency = queueing + airtime
   + propagation + base.

Deterministic per seed and independent of the order messages arrive in (docs/datalink.md).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.datalink.jamming import JammingField
from imflysim.datalink.kernels import decide_receptions, hearers, overlap_power_mw
from imflysim.datalink.messages import (
    CAUSE_CODE,
    Deliveries,
    Drops,
    MessageBatch,
    MessageKind,
    OutgoingMessage,
    StepResult,
)
from imflysim.datalink.modulation import SNR_MIN_DB, SNR_STEP_DB
from imflysim.datalink.positions import NodePositions
from imflysim.datalink.propagation import SPEED_OF_LIGHT_MPS, path_loss_db, pattern_db
from imflysim.datalink.radio import Radio
from imflysim.datalink.randomness import combine, combine_array, key_of, normal_array, uniform_array
from imflysim.datalink.shadowing import LinkShadowing
from imflysim.datalink.spatial import SpatialGrid
from imflysim.datalink.statistics import LinkTable
from imflysim.datalink.terrain import LineOfSight
from imflysim.physics.terrain import Heightmap
from imflysim.schema.datalink import AntennaPattern, DatalinkSpec, DropCause, LineOfSightMode

_SNR, _LOS, _JAM, _COLLISION = (
    CAUSE_CODE[c] for c in (DropCause.SNR, DropCause.LINE_OF_SIGHT, DropCause.JAMMING, DropCause.COLLISION)
)
_QUEUE, _RANGE, _CHANNEL = CAUSE_CODE[DropCause.QUEUE], CAUSE_CODE[DropCause.RANGE], CAUSE_CODE[DropCause.CHANNEL]
_DECIDE_CAUSES = np.array([_SNR, _LOS, _JAM, _COLLISION], dtype=np.int64)
"""The causes of a loss in the order they are tried (``kernels.decide_receptions``)."""
_TIME_EPS_S = 1e-9


@dataclass(frozen=True)
class DatalinkNode:
    """What the data link knows of a node: its id, camp and group."""

    node_id: str
    camp: str
    group: str


class _Columns:
    """A growable table of equal-length numpy columns."""

    def __init__(self, **dtypes):
        self.dtypes = dtypes
        self.data = {name: np.zeros(0, dtype=dt) for name, dt in dtypes.items()}

    def __len__(self) -> int:
        return len(next(iter(self.data.values())))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def __setitem__(self, name: str, values: np.ndarray) -> None:
        self.data[name] = np.asarray(values, dtype=self.dtypes[name])

    def append(self, **columns) -> None:
        """Append rows: each column an array or a tuple of arrays (joined in order)."""
        for name, dtype in self.dtypes.items():
            parts = columns[name] if isinstance(columns[name], tuple) else (columns[name],)
            self.data[name] = np.concatenate((self.data[name], *parts)).astype(dtype, copy=False)

    def keep(self, rows) -> None:
        """Keep the rows of a boolean mask (usually a few of many: one scan, then small gathers) or a slice."""
        if not isinstance(rows, slice):
            rows = np.flatnonzero(rows)
        for name in self.dtypes:
            self.data[name] = self.data[name][rows]


class DataLink:
    """The radio between the nodes of a scenario (built with :meth:`from_scenario`)."""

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
        if not nodes:
            raise ValueError("a data link needs at least one node")
        self.spec = spec
        self.ideal = not (spec.enabled and spec.inter_uav.enabled)
        self._quiet: StepResult | None = None
        """An ideal step without messages (nothing arrives, nothing is dropped): its result, made once."""
        self.origin = origin
        self.seed = int(seed)
        self.node_ids = tuple(n.node_id for n in nodes)
        if len(set(self.node_ids)) != len(self.node_ids):
            raise ValueError("node ids must be unique")
        self.index = {node_id: k for k, node_id in enumerate(self.node_ids)}
        self.camps = tuple(camps)
        self.groups = tuple(dict.fromkeys(n.group for n in nodes))
        unknown = sorted({n.camp for n in nodes} - set(self.camps))
        if unknown:
            raise ValueError(f"nodes name camps {unknown} that are not in {list(self.camps)}")
        self.count = len(nodes)
        self.node_keys = np.array([key_of(i) for i in self.node_ids], dtype=np.uint64)
        self.camp_of = np.array([self.camps.index(n.camp) for n in nodes], dtype=np.int64)
        self.group_of = np.array([self.groups.index(n.group) for n in nodes], dtype=np.int64)
        channel_of_camp = spec.channel_of_camp(list(self.camps))
        self.channel_of = np.array([channel_of_camp[n.camp] for n in nodes], dtype=np.int64)
        self.radios: list[Radio] = []
        radio_keys: dict[tuple[str, int], int] = {}
        radio_of = []
        for n, channel in zip(nodes, self.channel_of):
            radio_spec = spec.inter_uav_radio(n.group)
            key = (radio_spec.model_dump_json(), int(channel))
            if key not in radio_keys:
                radio_keys[key] = len(self.radios)
                self.radios.append(Radio.build(radio_spec, int(channel)))
            radio_of.append(radio_keys[key])
        self.radio_of = np.array(radio_of, dtype=np.int64)
        self.max_range_m = np.array([r.max_range_m for r in self.radios])
        self.same_radios = (
            len(
                {
                    (r.spec.tx_power_dbm, r.spec.antenna, r.noise_mw, r.max_range_m, r.spec.base_latency_s)
                    for r in self.radios
                }
            )
            == 1
        )
        """Radios that differ only in channel: their parameters are scalars on the hot path."""
        self.frequency_hz = np.array([r.frequency_hz for r in self.radios])
        self.gain_dbi = np.array([r.spec.antenna.gain_dbi for r in self.radios])
        antennas = [r.spec.antenna for r in self.radios]
        self.antennas = list(dict.fromkeys(antennas))
        """The distinct antennas (a pattern is computed once per antenna, not per radio)."""
        self.antenna_of = np.array([self.antennas.index(a) for a in antennas], dtype=np.int64)
        modems = [r.modem for r in self.radios]
        self.modems = list(dict.fromkeys(modems))
        """The distinct modems (channels of one radio share one: frame timing is computed once)."""
        self.modem_of = np.array([self.modems.index(m) for m in modems], dtype=np.int64)
        curves = [r.modem.curve for r in self.radios]
        self.curves = list(dict.fromkeys(curves))
        """The distinct error curves (the modulations on the air)."""
        self.curve_of = np.array([self.curves.index(c) for c in curves], dtype=np.int64)
        self._curve_tables = np.stack([c.log_survival for c in self.curves])
        """Each curve's ``log(1 − p)`` table, a row per curve (what ``kernels.decide_receptions`` reads)."""
        self.noise_mw = np.array([r.noise_mw for r in self.radios])
        self.tx_power_dbm = np.array([r.spec.tx_power_dbm for r in self.radios])
        self.base_latency_s = np.array([r.spec.base_latency_s for r in self.radios])
        self.queue_limit_bytes = np.array([r.spec.queue_limit_bytes for r in self.radios])
        self.propagation = spec.inter_uav.propagation
        elevation = origin[2] if flat_elevation_m is None else flat_elevation_m
        self.line_of_sight = LineOfSight(spec.line_of_sight, heightmap, elevation)
        self.jamming = JammingField(spec.jammers, origin, self.line_of_sight, spec.ground_link.propagation)
        base = combine(self.seed & 0xFFFFFFFFFFFFFFFF, key_of("datalink"))
        self._per_key = combine(base, key_of("per"))
        self._shadow_key = combine(base, key_of("shadowing"))
        self._message_key = combine(base, key_of("message"))
        correlation_s = self.propagation.shadowing_correlation_s
        self.shadowing = (
            LinkShadowing(self._shadow_key, self.node_keys, correlation_s)
            if self.propagation.shadowing_sigma_db > 0 and correlation_s > 0
            else None
        )
        """Each link's shadowing, smooth in time; ``None``: none, or a new draw per packet."""
        self.time_s = 0.0
        self.positions: NodePositions | None = None
        self.grid: SpatialGrid | None = None
        self.jamming_mw = np.zeros((len(self.jamming.jammers), self.count))
        self.sequence = np.zeros(self.count, dtype=np.int64)
        self.busy_until_s = np.full(self.count, -np.inf)
        self.last_size = np.zeros(self.count, dtype=np.int64)
        self._pending: dict[int, deque[tuple[float, int]]] = {}
        self._payloads: list[bytes] = []
        """Payloads of messages ``_payload_base …`` in uid order (old ones are dropped from the front)."""
        self._payload_base = 0
        self._messages = _Columns(
            tx=np.int64, start=float, end=float, send=float, size=np.int64, units=float, tx_key=np.uint64
        )
        """What each message on the air (uid ``_payload_base …``) is: sender, times, size, error units, key."""
        self._next_uid = 0
        self._air = _Columns(
            uid=np.int64, rx=np.int64, rssi_dbm=float, addressed=bool, los_loss_db=float, blocked=bool, distance=float
        )
        """Receptions on the air (decided or not) that can still overlap an undecided one."""
        self._own = _Columns(rx=np.int64, start=float, end=float)
        """The senders' own transmissions, for half duplex."""
        self._outbox = _Columns(
            uid=np.int64,
            tx=np.int64,
            rx=np.int64,
            send=float,
            receive=float,
            rssi_dbm=float,
            snr_db=float,
            seq=np.int64,
        )
        self.links = LinkTable(self.node_ids)
        self.messages_sent = np.zeros(self.count, dtype=np.int64)
        self.bytes_sent = np.zeros(self.count, dtype=np.int64)
        self.queue_drops = np.zeros(self.count, dtype=np.int64)
        self.messages_received = np.zeros(self.count, dtype=np.int64)

    # ----------------------------------------------------------------------------------------------------------
    # building

    @staticmethod
    def from_scenario(scenario, heightmap: Heightmap | None = None) -> DataLink:
        """The data link of a validated :class:`~imflysim.schema.scenario.Scenario` over the scenario's
        terrain (``heightmap``: the simulation's; ``None``: flat at its terrain elevation)."""
        spec = scenario.datalink if scenario.datalink is not None else DatalinkSpec(enabled=False)
        nodes = [DatalinkNode(i, g.camp, g.name) for g in scenario.groups for i in g.node_ids()]
        o = scenario.origin
        return DataLink(
            spec,
            nodes,
            [c.name for c in scenario.camps],
            (o.lat_deg, o.lon_deg, o.alt_m),
            scenario.seed,
            heightmap,
            scenario.terrain_elevation_m,
        )

    def batch(self, messages: Sequence[OutgoingMessage]) -> MessageBatch:
        """Resolve messages into a :class:`MessageBatch` (ValueError naming the bad one)."""
        n = len(messages)
        sender = np.empty(n, dtype=np.int64)
        kind = np.empty(n, dtype=np.int8)
        destination = np.full(n, -1, dtype=np.int64)
        size = np.empty(n, dtype=np.int64)
        time_s = np.empty(n)
        for k, m in enumerate(messages):
            where = f"message {k} from {m.sender!r}"
            if m.sender not in self.index:
                raise ValueError(f"{where}: no such node")
            sender[k] = self.index[m.sender]
            kind[k] = int(m.kind)
            if m.kind == MessageKind.UNICAST:
                if m.destination not in self.index:
                    raise ValueError(f"{where}: unicast to {m.destination!r}, which is not a node")
                destination[k] = self.index[m.destination]
            elif m.kind == MessageKind.CAMP:
                if m.destination not in self.camps:
                    raise ValueError(f"{where}: camp {m.destination!r} does not exist ({', '.join(self.camps)})")
                destination[k] = self.camps.index(m.destination)
            elif m.kind == MessageKind.GROUP:
                if m.destination not in self.groups:
                    raise ValueError(f"{where}: group {m.destination!r} does not exist ({', '.join(self.groups)})")
                destination[k] = self.groups.index(m.destination)
            elif m.destination is not None:
                raise ValueError(f"{where}: a broadcast has no destination (got {m.destination!r})")
            size[k] = len(m.payload) if m.size_bytes is None else m.size_bytes
            if size[k] < 0:
                raise ValueError(f"{where}: size_bytes {size[k]} is negative")
            time_s[k] = m.time_s
        return MessageBatch(sender, kind, destination, size, time_s, tuple(bytes(m.payload) for m in messages))

    # ----------------------------------------------------------------------------------------------------------
    # inputs

    def update_positions(self, positions: NodePositions) -> None:
        """The nodes' positions (the latest snapshot); NaN rows are nodes that neither send nor hear."""
        if len(positions) != self.count:
            raise ValueError(f"positions for {len(positions)} nodes, the data link has {self.count}")
        self.positions = positions
        cell_m = float(self.max_range_m.max()) / 2
        self.grid = SpatialGrid(positions.north_m, positions.east_m, self.channel_of, cell_m, reach=2)
        if self.jamming:
            jam = np.zeros((len(self.jamming.jammers), self.count))
            for r, radio in enumerate(self.radios):
                m = self.radio_of == r
                jam[:, m] = self.jamming.power_mw(
                    radio,
                    positions.north_m[m],
                    positions.east_m[m],
                    positions.down_m[m],
                    positions.lat_deg[m],
                    positions.lon_deg[m],
                    positions.alt_amsl_m[m],
                    positions.height_agl_m[m],
                )
            self.jamming_mw = np.nan_to_num(jam)

    def switch_jammer(self, name: str, active: bool | None) -> None:
        """Force a jammer on or off, or back to its schedule (``None``); KeyError if unknown."""
        self.jamming.switch(name, active)

    # ----------------------------------------------------------------------------------------------------------
    # the step

    def step(self, time_s: float, messages: MessageBatch | Sequence[OutgoingMessage] = ()) -> StepResult:
        """Take the messages sent since the last step (``send time`` in ``[last step, time_s]``),
        decide every reception that has ended by ``time_s``, return what has arrived by then."""
        if not math.isfinite(time_s) or time_s < self.time_s - _TIME_EPS_S:
            raise ValueError(f"step time {time_s} s is before the previous step ({self.time_s} s)")
        if self.ideal and not len(messages):
            # nothing sent: the same (empty) deliveries and drops every boundary, made once (a one-node
            # environment stepped for learning paid ≈ 10 % of its step here: docs/benchmarks.md §17)
            if self._quiet is None:
                self._quiet = self._ideal_step(self.batch(()))
            self.time_s = float(time_s)
            return StepResult(self.time_s, self._quiet.deliveries, self._quiet.drops)
        batch = messages if isinstance(messages, MessageBatch) else self.batch(messages)
        if len(batch):
            if self.positions is None and not self.ideal:
                raise ValueError("update_positions() before the first step with messages")
            early = batch.time_s < self.time_s - _TIME_EPS_S
            late = batch.time_s > time_s + _TIME_EPS_S
            bad = np.flatnonzero(early | late | ~np.isfinite(batch.time_s))
            if bad.size:
                k = int(bad[0])
                raise ValueError(
                    f"message {k} from {self.node_ids[batch.sender[k]]!r}: send time {batch.time_s[k]} s "
                    f"is outside this step ({self.time_s} s … {time_s} s)"
                )
        prev = self.time_s
        self.time_s = float(time_s)
        if self.ideal:
            return self._ideal_step(batch)
        drops: list[tuple[np.ndarray, ...]] = []
        if len(batch):
            self._transmit(batch, drops)
        self._decide(drops)
        self._prune(prev)
        return StepResult(self.time_s, self._due(), self._drops(drops))

    # -- 1, 2: queue and air --------------------------------------------------------------------------------------

    def _transmit(self, batch: MessageBatch, drops: list) -> None:
        assert self.positions is not None and self.grid is not None, "update_positions() comes first"
        n = len(batch)
        order = np.lexsort((np.arange(n), batch.time_s, batch.sender))
        sender, kind = batch.sender[order], batch.kind[order]
        dest, size, send = batch.destination[order], batch.size_bytes[order], batch.time_s[order]
        payloads = list(map(batch.payloads.__getitem__, order.tolist()))
        # sequence numbers per sender, in send order
        starts = np.flatnonzero(np.concatenate(([True], sender[1:] != sender[:-1])))
        counts = np.diff(np.append(starts, n))
        rank = np.arange(n) - np.repeat(starts, counts)
        seq = self.sequence[sender] + rank
        np.add.at(self.sequence, sender, 1)
        tx_key = combine_array(self._message_key, self.node_keys[sender], seq.astype(np.uint64))
        radio = self.radio_of[sender]
        if len(self.modems) == 1:
            units, airtime = self.modems[0].units_and_airtime(size)
        else:
            units, airtime = np.zeros(n), np.zeros(n)
            modem = self.modem_of[radio]
            for k in np.unique(modem):
                m = modem == k
                units[m], airtime[m] = self.modems[k].units_and_airtime(size[m])
        start, accepted = self._schedule(sender, send, size, airtime, np.repeat(counts, counts))
        end = start + airtime
        uid = self._next_uid + np.arange(n)
        self._next_uid += n
        valid = np.isfinite(self.positions.north_m[sender])
        np.add.at(self.messages_sent, sender, 1)
        np.add.at(self.bytes_sent, sender, size)
        all_accepted = bool(accepted.all())
        if not all_accepted:
            np.add.at(self.queue_drops, sender, ~accepted)
        # hearers: same channel, within the sender's range (senders without a position send into the void)
        placed = np.flatnonzero(valid)
        p = self.positions
        placed_senders = sender[placed]
        reach = np.full(placed.size, self.max_range_m[0]) if self.same_radios else self.max_range_m[radio[placed]]
        lo, counts = self.grid.runs(placed_senders)
        rows, node, dn, de, dd, distance = hearers(
            lo, counts, self.grid.members, placed_senders, p.north_m, p.east_m, p.down_m, reach, False
        )
        if placed.size < n:
            rows = placed[rows]
        broadcast_only = not (kind != MessageKind.BROADCAST).any()
        addressed_all = None if broadcast_only else self._addressed(kind[rows], dest[rows], node)
        # unicast addressees that do not hear it
        uni = np.flatnonzero((kind == MessageKind.UNICAST) & valid)
        if uni.size:
            heard = np.zeros(n, dtype=bool)
            heard[rows[addressed_all & (kind[rows] == MessageKind.UNICAST)]] = True
            missing = uni[~heard[uni]]
            if missing.size:
                target = dest[missing]
                other_channel = self.channel_of[target] != self.channel_of[sender[missing]]
                cause = np.where(other_channel, _CHANNEL, _RANGE)
                tp = np.isfinite(p.north_m[target])
                far = np.where(
                    tp,
                    np.sqrt(
                        (p.north_m[target] - p.north_m[sender[missing]]) ** 2
                        + (p.east_m[target] - p.east_m[sender[missing]]) ** 2
                        + (p.down_m[target] - p.down_m[sender[missing]]) ** 2
                    ),
                    np.nan,
                )
                self._record_drops(
                    drops, sender[missing], target, send[missing], send[missing], cause, size[missing], far
                )
        addressed = np.ones(rows.size, dtype=bool) if addressed_all is None else addressed_all
        if not all_accepted:
            # queue drops: every addressed hearer of a message that never went on the air
            went = accepted[rows]
            lost = ~went if addressed_all is None else addressed_all & ~went
            if lost.any():
                r = rows[lost]
                self._record_drops(
                    drops, sender[r], node[lost], send[r], send[r], np.full(r.size, _QUEUE), size[r], distance[lost]
                )
            keep = np.flatnonzero(went)
            rows, node, dn, de, dd, distance, addressed = (
                a[keep] for a in (rows, node, dn, de, dd, distance, addressed)
            )
        if rows.size:
            rssi, los_loss, blocked = self._budget(sender[rows], node, dn, de, dd, distance, start[rows], tx_key[rows])
        else:
            rssi = los_loss = np.zeros(0)
            blocked = np.zeros(0, dtype=bool)
        self._air.append(
            uid=uid[rows],
            rx=node,
            rssi_dbm=rssi,
            addressed=addressed,
            los_loss_db=los_loss,
            blocked=blocked,
            distance=distance,
        )
        self._messages.append(tx=sender, start=start, end=end, send=send, size=size, units=units, tx_key=tx_key)
        # the senders' own transmissions (half duplex: a node hears nothing while it transmits)
        own = np.flatnonzero(accepted & valid)
        self._own.append(rx=sender[own], start=start[own], end=end[own])
        self._payloads.extend(payloads)  # uids are consecutive, in this order

    def _addressed(self, kind: np.ndarray, dest: np.ndarray, node: np.ndarray) -> np.ndarray:
        """Whether each hearer is an addressee of its message."""
        if not (kind != MessageKind.BROADCAST).any():
            return np.ones(node.size, dtype=bool)
        return np.select(
            [kind == MessageKind.BROADCAST, kind == MessageKind.CAMP, kind == MessageKind.GROUP],
            [np.ones(node.size, dtype=bool), self.camp_of[node] == dest, self.group_of[node] == dest],
            node == dest,
        )

    def _schedule(
        self, sender: np.ndarray, send: np.ndarray, size: np.ndarray, airtime: np.ndarray, per_sender: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Start times and acceptance by each sender's FIFO transmit queue (messages sorted by
        sender, then time). A lone message to an idle radio starts at once (vectorised); the
        rest go through the sender's queue of ``(end time, bytes)`` not yet sent."""
        start = np.maximum(send, self.busy_until_s[sender])
        accepted = np.ones(len(sender), dtype=bool)
        limit = self.queue_limit_bytes[self.radio_of[sender]]
        simple = (per_sender == 1) & (self.busy_until_s[sender] <= send)
        fits = size <= limit
        accepted[simple] = fits[simple]
        done = simple & fits
        self.busy_until_s[sender[done]] = send[done] + airtime[done]
        self.last_size[sender[done]] = size[done]
        for k in np.flatnonzero(~simple):
            s, t = int(sender[k]), float(send[k])
            queue = self._pending.setdefault(s, deque())
            while queue and queue[0][0] <= t:
                queue.popleft()
            last_end = float(self.busy_until_s[s])
            if last_end > t and (not queue or queue[-1][0] < last_end):
                queue.append((last_end, int(self.last_size[s])))  # the last lone message, still going out
            if sum(q[1] for q in queue) + int(size[k]) > int(limit[k]):
                accepted[k] = False
                continue
            begin = max(t, last_end)
            start[k] = begin
            self.busy_until_s[s] = begin + float(airtime[k])
            self.last_size[s] = size[k]
            queue.append((float(self.busy_until_s[s]), int(size[k])))
        return start, accepted

    # -- 3: link budget -----------------------------------------------------------------------------------------

    def _budget(
        self, tx: np.ndarray, rx: np.ndarray, dn, de, dd, distance, start_s, tx_key
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Received power (dBm, terrain loss included), terrain loss and blocking per hearer."""
        p = self.positions
        assert p is not None, "update_positions() comes first"
        single = len(self.radios) == 1
        tx_radio = None if single else self.radio_of[tx]
        rx_radio = None if single or self.same_radios else self.radio_of[rx]
        frequency = self.frequency_hz[0] if single else self.frequency_hz[tx_radio]
        horizontal = np.sqrt(dn * dn + de * de)
        loss = path_loss_db(self.propagation, frequency, distance, horizontal, p.height_agl_m[tx], p.height_agl_m[rx])
        if self.same_radios:
            rssi = (self.tx_power_dbm[0] + 2.0 * self.gain_dbi[0]) - loss
        else:
            rssi = self.tx_power_dbm[tx_radio] + self.gain_dbi[tx_radio] + self.gain_dbi[rx_radio] - loss
        if len(self.antennas) == 1 and self.antennas[0].pattern in (AntennaPattern.DIPOLE, AntennaPattern.OMNI):
            # one antenna type, symmetric in elevation: the receiver sees the sender's relative gain
            rssi += 2.0 * pattern_db(self.antennas[0], dn, de, dd, horizontal, distance)
        else:
            rssi += self._pattern(self.antenna_of[self.radio_of[tx]], dn, de, dd, horizontal, distance)
            rssi += self._pattern(self.antenna_of[self.radio_of[rx]], -dn, -de, -dd, horizontal, distance)
        los_loss = np.zeros(tx.size)
        blocked = np.zeros(tx.size, dtype=bool)
        if self.line_of_sight.enabled:
            # over flat ground the profile needs heights only
            north_a, east_a, north_b, east_b = (
                (p.north_m[tx], p.east_m[tx], p.north_m[rx], p.east_m[rx])
                if self.line_of_sight.heightmap is not None
                else (None,) * 4
            )
            ob = self.line_of_sight.obstruction(
                north_a, east_a, p.alt_amsl_m[tx], north_b, east_b, p.alt_amsl_m[rx], distance, frequency
            )
            los_loss, blocked = ob.loss_db, ob.blocked
        sigma = self.propagation.shadowing_sigma_db
        if sigma > 0:
            if self.shadowing is not None:
                z = self.shadowing(tx, rx, start_s)
            else:
                z = normal_array(combine_array(self._shadow_key, tx_key, self.node_keys[rx]))
            rssi += sigma * z
        return rssi - los_loss, los_loss, blocked

    def _pattern(self, antenna: np.ndarray, dn, de, dd, horizontal, distance) -> np.ndarray:
        """Relative antenna gain (dB) of each entry's antenna towards its direction."""
        if len(self.antennas) == 1:
            return pattern_db(self.antennas[0], dn, de, dd, horizontal, distance)
        out = np.empty(len(antenna))
        for a in np.unique(antenna):
            m = antenna == a
            out[m] = pattern_db(self.antennas[a], dn[m], de[m], dd[m], horizontal[m], distance[m])
        return out

    # -- 4, 5: decisions ----------------------------------------------------------------------------------------

    def _decide(self, drops: list) -> None:
        air = self._air
        if not len(air):
            return
        msg = self._messages
        at = air["uid"] - self._payload_base  # each entry's row in the message table
        start_all, end_all = msg["start"][at], msg["end"][at]
        ready = air["addressed"] & (end_all <= self.time_s + _TIME_EPS_S)
        if not ready.any():
            return
        due = slice(None) if ready.all() else np.flatnonzero(ready)
        own = self._own
        interference = _overlap_interference(
            np.concatenate((air["rx"], own["rx"])),
            np.concatenate((start_all, own["start"])),
            np.concatenate((end_all, own["end"])),
            np.concatenate((air["rssi_dbm"], np.full(len(own), np.inf))),
        )
        interference = interference[: len(air)][due]
        m = at[due]
        tx, rx = msg["tx"][m], air["rx"][due]
        rssi = air["rssi_dbm"][due]
        n_due = len(tx)
        thermal = np.full(n_due, self.noise_mw[0]) if self.same_radios else self.noise_mw[self.radio_of[rx]]
        active = self.jamming.active(self.time_s) if self.jamming else np.zeros(0, dtype=bool)
        jam = (active[:, None] * self.jamming_mw[:, rx]).sum(axis=0) if active.any() else np.zeros(n_due)
        u = uniform_array(combine_array(self._per_key, msg["tx_key"][m], self.node_keys[rx]))
        units = msg["units"][m]
        block_mode = self.line_of_sight.spec.mode == LineOfSightMode.BLOCK
        blocked = air["blocked"][due] if block_mode else np.zeros(n_due, dtype=bool)
        curve = np.zeros(n_due, dtype=np.int64) if len(self.curves) == 1 else self.curve_of[self.radio_of[tx]]
        sinr, cause = decide_receptions(
            rssi,
            air["los_loss_db"][due],
            thermal,
            jam,
            interference,
            u,
            units,
            blocked,
            curve,
            self._curve_tables,
            SNR_MIN_DB,
            1.0 / SNR_STEP_DB,
            _DECIDE_CAUSES,
        )
        delivered = cause < 0
        distance = air["distance"][due]
        base = self.base_latency_s[0] if self.same_radios else self.base_latency_s[self.radio_of[tx]]
        end = end_all[due]
        receive = end + distance / SPEED_OF_LIGHT_MPS + base
        send = msg["send"][m]
        size = msg["size"][m]
        self.links.record(tx, rx, end, cause, size, receive - send, rssi, sinr, distance)
        lost = ~delivered
        if lost.any():
            drops.append((tx[lost], rx[lost], send[lost], end[lost], cause[lost]))
        ok = delivered
        self._outbox.append(
            uid=air["uid"][due][ok],
            tx=tx[ok],
            rx=rx[ok],
            send=send[ok],
            receive=receive[ok],
            rssi_dbm=rssi[ok],
            snr_db=sinr[ok],
            seq=air["uid"][due][ok],
        )
        air["addressed"] = air["addressed"] & ~ready

    def _prune(self, prev_time_s: float) -> None:
        air = self._air
        if not len(air):
            self._own.keep(self._own["end"] > self.time_s)
            wanted = self._outbox["uid"]
            self._forget_messages(int(wanted.min()) if wanted.size else self._next_uid)
            return
        waiting = air["addressed"]
        at = air["uid"] - self._payload_base
        horizon = min(float(self._messages["start"][at[waiting]].min()) if waiting.any() else self.time_s, self.time_s)
        air.keep(waiting | (self._messages["end"][at] > horizon))
        self._own.keep(self._own["end"] > horizon)
        # payloads are kept in message order; drop those older than every message still wanted
        still_wanted = [int(a.min()) for a in (air["uid"], self._outbox["uid"]) if a.size]
        oldest = min(still_wanted) if still_wanted else self._next_uid
        self._forget_messages(oldest)

    def _forget_messages(self, oldest: int) -> None:
        """Drop the payloads and records of messages older than uid ``oldest``."""
        drop = oldest - self._payload_base
        del self._payloads[:drop]
        self._messages.keep(slice(drop, None))
        self._payload_base = oldest

    def _due(self) -> Deliveries:
        box = self._outbox
        due = box["receive"] <= self.time_s + _TIME_EPS_S
        rows = slice(None) if due.all() else np.flatnonzero(due)
        uids = box["uid"][rows]
        first = int(uids.min()) if uids.size else self._payload_base
        last = int(uids.max()) + 1 if uids.size else first
        payloads = tuple(self._payloads[first - self._payload_base : last - self._payload_base])
        out = Deliveries(
            self.node_ids,
            box["tx"][rows],
            box["rx"][rows],
            uids - first,
            box["send"][rows],
            box["receive"][rows],
            box["rssi_dbm"][rows],
            box["snr_db"][rows],
            payloads,
        )
        np.add.at(self.messages_received, out.receiver, 1)
        box.keep(~due)
        return out

    def _record_drops(self, drops: list, tx, rx, send, time_s, cause, size, distance) -> None:
        nan = np.full(len(tx), np.nan)
        self.links.record(tx, rx, time_s, cause, size, nan, nan, nan, distance)
        drops.append((tx, rx, send, time_s, cause))

    def _drops(self, drops: list) -> Drops:
        if not drops:
            z = np.zeros(0, dtype=np.int64)
            return Drops(self.node_ids, z, z, z.astype(float), z.astype(float), z.astype(np.int8))
        tx, rx, send, time_s, cause = (np.concatenate(c) for c in zip(*drops))
        order = np.lexsort((rx, tx, time_s))
        return Drops(self.node_ids, tx[order], rx[order], send[order], time_s[order], cause[order].astype(np.int8))

    def _ideal_step(self, batch: MessageBatch) -> StepResult:
        """No model: every addressed node on the sender's channel gets every message at once. The channel plan
        holds as with the radio (camps apart unless the scenario shares a channel: docs/datalink.md), and a
        unicast to a node on another channel is a ``channel`` drop."""
        rows = np.repeat(np.arange(len(batch)), self.count)
        node = np.tile(np.arange(self.count), len(batch))
        sender = batch.sender[rows]
        addressed = (node != sender) & self._addressed(batch.kind[rows], batch.destination[rows], node)
        same_channel = self.channel_of[node] == self.channel_of[sender]
        drops: list[tuple[np.ndarray, ...]] = []
        off = np.flatnonzero(addressed & ~same_channel & (batch.kind[rows] == MessageKind.UNICAST))
        if off.size:
            r = rows[off]
            self._record_drops(
                drops,
                batch.sender[r],
                node[off],
                batch.time_s[r],
                batch.time_s[r],
                np.full(off.size, _CHANNEL),
                batch.size_bytes[r],
                np.full(off.size, np.nan),
            )
        keep = addressed & same_channel
        rows, node = rows[keep], node[keep]
        nan = np.full(rows.size, np.nan)
        np.add.at(self.messages_sent, batch.sender, 1)
        np.add.at(self.messages_received, node, 1)
        self.links.record(
            batch.sender[rows],
            node,
            batch.time_s[rows],
            np.full(rows.size, -1),
            batch.size_bytes[rows],
            np.zeros(rows.size),
            nan,
            nan,
            nan,
        )
        deliveries = Deliveries(
            self.node_ids,
            batch.sender[rows],
            node,
            rows.astype(np.int64),
            batch.time_s[rows],
            batch.time_s[rows],
            nan,
            nan,
            batch.payloads,
        )
        return StepResult(self.time_s, deliveries, self._drops(drops))

    # ----------------------------------------------------------------------------------------------------------
    # statistics

    def link_stats(self, node_id: str | None = None, camp: str | None = None) -> list[dict]:
        """Links as the issue's ``GET /api/datalink/links`` rows, optionally of one node or camp
        (links with that node or a node of that camp at either end)."""
        src, dst = self.links.endpoints()
        mask = np.ones(len(src), dtype=bool)
        if node_id is not None:
            if node_id not in self.index:
                raise KeyError(f"no node {node_id!r}")
            k = self.index[node_id]
            mask &= (src == k) | (dst == k)
        if camp is not None:
            if camp not in self.camps:
                raise KeyError(f"no camp {camp!r} ({', '.join(self.camps)})")
            c = self.camps.index(camp)
            mask &= (self.camp_of[src] == c) | (self.camp_of[dst] == c)
        return self.links.links(mask)

    def node_stats(self, node_id: str) -> dict:
        """One node's data-link figures (``GET /api/datalink/nodes/{node_id}``)."""
        if node_id not in self.index:
            raise KeyError(f"no node {node_id!r}")
        k = self.index[node_id]
        radio = self.radios[self.radio_of[k]]
        return {
            "node_id": node_id,
            "camp": self.camps[self.camp_of[k]],
            "channel": int(self.channel_of[k]),
            "frequency_hz": radio.frequency_hz,
            "messages_sent": int(self.messages_sent[k]),
            "bytes_sent": int(self.bytes_sent[k]),
            "queue_drops": int(self.queue_drops[k]),
            "messages_received": int(self.messages_received[k]),
            **self.links.endpoint_summary(k),
        }


def _overlap_interference(rx: np.ndarray, start: np.ndarray, end: np.ndarray, level_dbm: np.ndarray) -> np.ndarray:
    """For each entry, the summed power (mW) of the other entries at the same receiver that
    overlap it in time (``level_dbm`` +inf: the receiver's own transmission, which drowns all).

    Entries are sorted by (receiver, start) — one float key, ``rx · span + start``, with
    ``span`` longer than the times involved — and the entries after ``i`` that overlap it are
    a contiguous run (they start before ``i`` ends): one compiled pass over the runs
    (``kernels.overlap_power_mw``) finds all pairs and computes powers for those only."""
    n = len(rx)
    if n == 0:
        return np.zeros(0)
    t0 = float(start.min())
    span = float(end.max()) - t0 + 1.0
    order = np.argsort(rx * span + (start - t0))
    out = np.empty(n)
    out[order] = overlap_power_mw(rx[order], start[order], end[order], level_dbm[order])
    return out
