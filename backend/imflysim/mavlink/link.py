"""A link: one UDP socket of a node's MAVLink endpoint, with its peer and counters.

Each node has three links (ports in ``imflysim.ports``), as PX4 runs several MAVLink
instances: the GCS link, bound on 18570+i and streaming to 14550 (QGroundControl); the
offboard/API link, bound on 14580+i, HEARTBEAT only to 14540+i until a client talks
(MAVSDK); and the built-in console's link, bound on 15060+i, silent until the console
talks to it. So each client has a link of its own and a clean, complete stream.

**Latching, as PX4 does** (``mavlink_receiver.cpp``): a link talks to its default remote
until a client sends it a valid MAVLink message; it then latches onto that client's
address and answers it, and only it, from then on — a second sender's messages are still
handled (PX4 does) but the answers go to the latched client, and the second sender is
counted (``rx_other``). PX4 never re-latches; neither do the GCS and offboard links. The
console link gives up a client that has been silent for :data:`CONSOLE_RELATCH_S` (the
console heartbeats every second; a restarted console comes from new ports).

Sockets are non-blocking and only the MAVLink I/O thread touches them. A send that
would block is dropped and counted, never waited for; a datagram that does not parse
as MAVLink (bad CRC, garbage) is counted in ``rx_malformed``, dropped, and never latches.
When the node signs (``signing.py``), only a message verified with its key latches a link, and
the messages its signing refuses are counted (``rx_unsigned``, ``rx_bad_signature``,
``rx_replayed``) and dropped.
"""

from __future__ import annotations

import enum
import socket
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mav

from imflysim.mavlink import px4, wire
from imflysim.mavlink.decode import decode_datagram
from imflysim.mavlink.udp import send_datagram


def encode(msg, mav_link: mav.MAVLink) -> bytes:
    """``msg.pack(mav_link)`` for MAVLink 2, byte for byte, at a third of the cost.

    pymavlink's message ``pack`` builds the payload with the message's own struct, then
    its generic ``_pack`` frames it through header objects and a CRC object; telemetry
    for a swarm frames thousands of messages a second, so the framing is done here
    (``wire.frame``, shared with the telemetry builders' ``wire.encode``): MAVLink 2 header,
    payload with trailing zeros stripped (at least one byte), CRC-16/MCRF4XX over header,
    payload and the message's CRC_EXTRA. A link that signs
    (``mav_link.signing.sign_outgoing``) sets the signed flag in the header and appends the
    signature with its key, link id and timestamp, which counts up by one (``signing.sign_frame``).
    """
    msg_id = msg._header.msgId
    id_bytes = bytes((msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16))

    def frame(_mav, crc_extra, payload, force_mavlink1=False):
        return wire.frame(payload, id_bytes, bytes((crc_extra,)), mav_link)

    msg._pack = frame  # the message's own pack() builds the payload, then calls this framing
    try:
        return msg.pack(mav_link)
    finally:
        del msg._pack


MAX_DATAGRAM = 1400
"""Messages are batched per link into datagrams of at most this many bytes (as PX4 does)."""
CONSOLE_RELATCH_S = 3.0
"""The console link latches onto a new client once the latched one has been silent this long."""


class LinkKind(enum.StrEnum):
    """Which of a node's links (module docstring)."""

    GCS = "gcs"
    OFFBOARD = "offboard"
    CONSOLE = "console"


LINK_KINDS = tuple(LinkKind)
"""A node's links, in their order on the endpoint and in the streamer's link ids."""


@dataclass
class LinkCounters:
    rx_datagrams: int = 0
    rx_messages: int = 0
    rx_malformed: int = 0
    rx_unknown: int = 0
    rx_own: int = 0
    tx_messages: int = 0
    tx_datagrams: int = 0
    tx_dropped: int = 0
    rx_other: int = 0
    """Datagrams from a client other than the latched one (handled; answered to the latched one)."""
    rx_unsigned: int = 0
    """Unsigned messages refused (the node signs; ``signing.py``)."""
    rx_bad_signature: int = 0
    """Signed messages refused: not signed with the node's key, or altered."""
    rx_replayed: int = 0
    """Signed messages refused for their timestamp (replayed, a stale new stream, too many streams)."""
    rx_radio_dropped: int = 0
    """Datagrams from the ground the ground link lost (``mavlink/ground.py``; the streamer counts the other way)."""
    tx_radio_dropped: int = 0
    """Datagrams to the ground the ground link lost (counted by the streamer, which sends)."""

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(eq=False)
class Link:
    kind: LinkKind
    system_id: int
    sock: socket.socket
    local_port: int
    default_remote: tuple[str, int] | None
    """Where the link talks before a client latches (``None``: nowhere, the console link)."""
    rates_hz: dict[str, float]
    """Streams once the link is live (see :attr:`live`)."""
    stream_before_peer: bool
    """GCS link: stream to the default remote from the start (QGC only listens)."""
    heartbeat_before_peer: bool = False
    """Offboard link: only HEARTBEAT until a client has talked to it (MAVSDK finds it so)."""
    relatch_after_s: float | None = None
    """``None``: the first client keeps the link for good (PX4); else a client silent this
    long gives it up to the next one that talks."""
    peer: tuple[str, int] | None = None
    """The latched client."""
    peer_rx_s: float = 0.0
    """``time.monotonic()`` when the latched client last sent a valid datagram."""
    last_rx_s: float | None = None
    """``time.monotonic()`` when a client's datagram last parsed to messages here."""
    counters: LinkCounters = field(default_factory=LinkCounters)
    intervals_s: dict[str, float] = field(default_factory=dict)
    due: dict[str, float] = field(default_factory=dict)
    next_due: float = 0.0
    out: list[bytes] = field(default_factory=list)
    out_len: int = 0
    tx: mav.MAVLink = None  # type: ignore[assignment]
    param_queue: list = field(default_factory=list)
    upload: object | None = None  # missions.Upload in progress
    download: object | None = None  # missions.Download: the items a client is reading
    uploaded: object | None = None  # missions.Finished: the upload this link completed last
    owner: object = None  # the NodeEndpoint
    phase: float = 0.0
    """Where in its interval each stream starts (0..1), so the nodes' datagrams spread out."""
    link_id: int = -1
    configured: bool = False
    """(Streamer) the link has had its first stream settings."""
    sink: object = None
    """Where finished datagrams go instead of the socket (the telemetry streamer, which
    sends them with the link's sequence numbers): ``sink(link_id, data)``."""

    def __post_init__(self):
        self.tx = mav.MAVLink(None, srcSystem=self.system_id, srcComponent=px4.COMPONENT_ID)

    @property
    def live(self) -> bool:
        return self.stream_before_peer or self.peer is not None

    @property
    def destination(self) -> tuple[str, int] | None:
        return self.peer or self.default_remote

    def latch(self, addr: tuple[str, int], now: float) -> bool:
        """A valid datagram came from ``addr`` at ``now``: True when the link latched onto it
        (its first client, or a new one after the latched client's silence where allowed)."""
        self.last_rx_s = now
        if addr == self.peer:
            self.peer_rx_s = now
            return False
        if self.peer is None or (self.relatch_after_s is not None and now - self.peer_rx_s > self.relatch_after_s):
            self.peer, self.peer_rx_s = addr, now
            return True
        self.counters.rx_other += 1
        return False

    # -- sending (I/O thread only) ----------------------------------------------------
    def queue(self, msg, sender: mav.MAVLink | None = None) -> None:
        """Encode ``msg`` (a pymavlink message, or a ``wire.Outgoing``: the telemetry builders') into this link's
        pending datagram; ``sender``: another system's or component's ids in its header (a message routed from
        elsewhere: ``tunnel.py``)."""
        tx = self.tx if sender is None else sender
        data = wire.encode(msg, tx) if type(msg) is wire.Outgoing else encode(msg, tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        if self.out_len + len(data) > MAX_DATAGRAM:
            self.flush()
        self.out.append(data)
        self.out_len += len(data)
        self.counters.tx_messages += 1

    def flush(self) -> None:
        if not self.out:
            return
        data = b"".join(self.out) if len(self.out) > 1 else self.out[0]
        self.out.clear()
        self.out_len = 0
        if self.sink is not None:
            self.sink(self.link_id, data)
            return
        destination = self.destination
        if destination is None:  # nobody to talk to yet (a console link before its console)
            self.counters.tx_dropped += 1
            return
        try:
            self.transmit(data, destination)
            self.counters.tx_datagrams += 1
        except OSError:  # EAGAIN/ENOBUFS (slow reader), ECONNREFUSED (nobody there), …
            self.counters.tx_dropped += 1

    def transmit(self, data: bytes, destination: tuple[str, int]) -> None:
        """One datagram out on the socket (``udp.send_datagram``: the GIL kept, for the I/O thread beside the
        simulation's); raises :class:`OSError` as ``sendto`` does."""
        send_datagram(self.sock, data, destination)

    def send(self, *msgs) -> None:
        """Queue ``msgs`` (pymavlink messages) and send what is pending."""
        for msg in msgs:
            self.queue(msg)
        self.flush()

    # -- receiving ----------------------------------------------------------------------
    def parse(self, data: bytes) -> list:
        """Messages in one datagram; malformed bytes are counted and dropped."""
        c = self.counters
        c.rx_datagrams += 1
        decoded = decode_datagram(data)
        c.rx_malformed += decoded.malformed
        c.rx_unknown += decoded.unknown
        c.rx_messages += len(decoded.messages)
        return decoded.messages
