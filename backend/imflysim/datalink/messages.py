"""What travels through the data link: outgoing messages in, deliveries and drops out.

All plain frozen data that pickles, so messages can come from shards in other processes
and results go back to them. A shard hands the router :class:`OutgoingMessage` objects
(or a columnar :class:`MessageBatch`); each step returns a :class:`StepResult`: the
:class:`Deliveries` that arrived by then and the :class:`Drops` decided by then, both
columnar (one numpy array per field, one row per receiver) because a broadcast in a
large swarm has hundreds of receivers. ``deliveries[i]`` or iteration gives one
:class:`Delivery` at a time.
"""

from __future__ import annotations

import enum
from collections.abc import Iterator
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

    def select(self, mask: np.ndarray) -> Deliveries:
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
