"""What travels through the data link: outgoing messages in, deliveries and drops out.

All plain frozen data that pickles, so messages can come from shards in other processes
and results go back to them. A shard hands the router :class:`OutgoingMessage` objects
(or a columnar :class:`MessageBatch`); each step returns a :class:`StepResult`: the
:class:`Deliveries` that arrived by then and the :class:`Drops` decided by then, both
columnar (one numpy array per field, one row per receiver) because a broadcast in a
large swarm has hundreds of receivers. ``deliveries[i]`` or iteration gives one
:class:`Delivery` at a time. A receiver's share reads as a sequence of :class:`Delivery` without
making one object per reception (:class:`ReceivedMessages`: what an onboard algorithm's
``Observation.messages`` is in the simulation); :meth:`Deliveries.by_receiver` splits a step's
deliveries among their receivers in one sort.
"""

from __future__ import annotations

import enum
import functools
from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from imflysim.schema.datalink import DropCause

DROP_CAUSES: tuple[DropCause, ...] = tuple(DropCause)
"""Drop causes in code order (``Drops.cause`` holds indices into this tuple)."""
CAUSE_CODE: dict[DropCause, int] = {c: k for k, c in enumerate(DROP_CAUSES)}


class MessageKind(enum.IntEnum):
    BROADCAST = 0
    """Every node on the sender's channel that receives it."""
    CAMP = 1
    """Multicast to the nodes of a camp (``destination``: the camp's name)."""
    GROUP = 2
    """Multicast to the nodes of a node group (``destination``: the group's name)."""
    UNICAST = 3
    """One node (``destination``: its node id)."""


@dataclass(frozen=True)
class OutgoingMessage:
    """A message a node's onboard algorithm sends at simulated ``time_s``."""

    sender: str
    payload: bytes
    time_s: float
    kind: MessageKind = MessageKind.BROADCAST
    destination: str | None = None
    size_bytes: int | None = None
    """Bytes on the air; ``None`` = ``len(payload)``."""


@dataclass(frozen=True)
class MessageBatch:
    """Many messages as columns (node and group indices resolved): what a shard can send cheaply."""

    sender: np.ndarray
    """Node index of each sender (int64)."""
    kind: np.ndarray
    """:class:`MessageKind` values (int8)."""
    destination: np.ndarray
    """Node index (unicast), camp or group index (multicast), −1 (broadcast) (int64)."""
    size_bytes: np.ndarray
    time_s: np.ndarray
    payloads: tuple[bytes, ...]

    def __len__(self) -> int:
        return len(self.payloads)

    @staticmethod
    def empty() -> MessageBatch:
        z = np.zeros(0, dtype=np.int64)
        return MessageBatch(z, z.astype(np.int8), z, z, z.astype(float), ())


@dataclass(frozen=True)
class Delivery:
    sender: str
    receiver: str
    payload: bytes
    send_time_s: float
    receive_time_s: float
    rssi_dbm: float
    snr_db: float
    """Signal to noise plus interference (jamming and overlapping transmissions)."""


@dataclass(frozen=True)
class Deliveries:
    """Messages that arrived (each row with its arrival time); ``payload`` indexes ``payloads``."""

    node_ids: tuple[str, ...]
    sender: np.ndarray
    receiver: np.ndarray
    payload: np.ndarray
    send_time_s: np.ndarray
    receive_time_s: np.ndarray
    rssi_dbm: np.ndarray
    snr_db: np.ndarray
    payloads: tuple[bytes, ...]

    def __len__(self) -> int:
        return len(self.sender)

    @staticmethod
    def empty(node_ids: tuple[str, ...] = ()) -> Deliveries:
        z = np.zeros(0, dtype=np.int64)
        return Deliveries(node_ids, z, z, z, z.astype(float), z.astype(float), z.astype(float), z.astype(float), ())

    def __getitem__(self, i: int) -> Delivery:
        return Delivery(
            self.node_ids[self.sender[i]],
            self.node_ids[self.receiver[i]],
            self.payloads[self.payload[i]],
            float(self.send_time_s[i]),
            float(self.receive_time_s[i]),
            float(self.rssi_dbm[i]),
            float(self.snr_db[i]),
        )

    def __iter__(self) -> Iterator[Delivery]:
        return (self[i] for i in range(len(self)))

    def for_receiver(self, node_index: int) -> Deliveries:
        """The rows received by one node (what its shard hands its onboard algorithm)."""
        return self.select(self.receiver == node_index)

    def by_receiver(self) -> list[tuple[int, Deliveries]]:
        """``(receiver's node index, its rows)`` for every receiver, by node index; each receiver's rows in
        their order here (as :meth:`for_receiver` gives them), from one stable sort: the rows are reordered
        once and each receiver's share is a slice of that (views, no copies)."""
        n = len(self)
        if n == 0:
            return []
        receiver = self.receiver
        if n > 1 and bool(np.any(receiver[1:] < receiver[:-1])):
            ordered = self.select(np.argsort(receiver, kind="stable"))
        else:
            ordered = self
        receiver = ordered.receiver
        starts = np.flatnonzero(np.concatenate(([True], receiver[1:] != receiver[:-1])))
        ends = [*starts[1:].tolist(), n]
        return [(int(receiver[a]), ordered.select(slice(a, b))) for a, b in zip(starts.tolist(), ends)]

    @staticmethod
    def concatenate(parts: Sequence[Deliveries]) -> Deliveries:
        """The rows of ``parts`` in order, as one table (the parts share ``node_ids``; their payload tables
        are laid end to end and the indices into them moved along)."""
        if len(parts) == 1:
            return parts[0]
        if not parts:
            return Deliveries.empty()
        offsets = np.cumsum([0] + [len(p.payloads) for p in parts[:-1]])
        return Deliveries(
            parts[0].node_ids,
            np.concatenate([p.sender for p in parts]),
            np.concatenate([p.receiver for p in parts]),
            np.concatenate([p.payload + int(o) for p, o in zip(parts, offsets.tolist())]),
            np.concatenate([p.send_time_s for p in parts]),
            np.concatenate([p.receive_time_s for p in parts]),
            np.concatenate([p.rssi_dbm for p in parts]),
            np.concatenate([p.snr_db for p in parts]),
            tuple(b for p in parts for b in p.payloads),
        )

    def select(self, mask: np.ndarray | slice) -> Deliveries:
        return Deliveries(
            self.node_ids,
            self.sender[mask],
            self.receiver[mask],
            self.payload[mask],
            self.send_time_s[mask],
            self.receive_time_s[mask],
            self.rssi_dbm[mask],
            self.snr_db[mask],
            self.payloads,
        )


@functools.lru_cache(maxsize=256)
def _sender_flags(node_ids: tuple[str, ...], senders: frozenset[str]) -> np.ndarray:
    """Per node index: whether the node is one of ``senders`` (cached: a follower asks with the same set
    at every step)."""
    return np.fromiter((n in senders for n in node_ids), dtype=bool, count=len(node_ids))


class ReceivedMessages(Sequence[Delivery]):
    """One receiver's deliveries since its previous step, as columns, read as a tuple of :class:`Delivery`.

    ``len``, indexing (slices give a tuple), iteration, ``==`` with a tuple or list of deliveries: each
    :class:`Delivery` is made when it is read. :attr:`columns` is the array form (a :class:`Deliveries`,
    ``payload`` indexing ``payloads``), and :meth:`from_senders` gives the deliveries of some senders
    only, making objects for those alone. ``parts`` are the tables the receiver's shard handed over, in
    order (one per snapshot boundary); they are joined when :attr:`columns` is first read."""

    __slots__ = ("_columns", "_parts", "_length")

    def __init__(self, parts: Sequence[Deliveries]):
        self._parts: tuple[Deliveries, ...] = tuple(p for p in parts if p.sender.size)
        self._columns: Deliveries | None = None
        self._length = sum(p.sender.size for p in self._parts)

    @property
    def columns(self) -> Deliveries:
        """Every delivery as one columnar table, in arrival order."""
        if self._columns is None:
            self._columns = Deliveries.concatenate(self._parts) if self._parts else Deliveries.empty()
        return self._columns

    def __len__(self) -> int:
        return self._length

    def __getitem__(self, i):
        if isinstance(i, slice):
            return tuple(self[k] for k in range(*i.indices(self._length)))
        k = int(i)
        if k < 0:
            k += self._length
        if not 0 <= k < self._length:
            raise IndexError(f"delivery {i} of {self._length}")
        for part in self._parts:
            if k < len(part):
                return part[k]
            k -= len(part)
        raise IndexError(f"delivery {i} of {self._length}")  # not reached

    def __iter__(self) -> Iterator[Delivery]:
        for part in self._parts:
            yield from part

    def __eq__(self, other) -> bool:
        if isinstance(other, ReceivedMessages | tuple | list):
            return len(self) == len(other) and tuple(self) == tuple(other)
        return NotImplemented

    def __hash__(self) -> int:
        return hash(tuple(self))

    def __repr__(self) -> str:
        return f"ReceivedMessages({len(self)} deliveries)"

    def __reduce__(self):
        return (ReceivedMessages, (self._parts,))

    def from_senders(self, senders: Collection[str]) -> tuple[Delivery, ...]:
        """The deliveries from ``senders`` (node ids), in arrival order: ``tuple(d for d in self if d.sender
        in senders)``, with objects made for those only."""
        wanted = frozenset(senders)
        out: list[Delivery] = []
        for part in self._parts:
            flags = _sender_flags(part.node_ids, wanted)
            for k in flags[part.sender].nonzero()[0].tolist():
                out.append(part[k])
        return tuple(out)


@dataclass(frozen=True)
class Drop:
    sender: str
    receiver: str
    send_time_s: float
    time_s: float
    cause: DropCause


@dataclass(frozen=True)
class Drops:
    """Receptions that failed, with their cause (an index into :data:`DROP_CAUSES`)."""

    node_ids: tuple[str, ...]
    sender: np.ndarray
    receiver: np.ndarray
    send_time_s: np.ndarray
    time_s: np.ndarray
    cause: np.ndarray

    def __len__(self) -> int:
        return len(self.sender)

    def __getitem__(self, i: int) -> Drop:
        return Drop(
            self.node_ids[self.sender[i]],
            self.node_ids[self.receiver[i]],
            float(self.send_time_s[i]),
            float(self.time_s[i]),
            DROP_CAUSES[self.cause[i]],
        )

    def __iter__(self) -> Iterator[Drop]:
        return (self[i] for i in range(len(self)))

    def count(self, cause: DropCause) -> int:
        return int(np.count_nonzero(self.cause == CAUSE_CODE[cause]))


@dataclass(frozen=True)
class StepResult:
    time_s: float
    deliveries: Deliveries
    drops: Drops
