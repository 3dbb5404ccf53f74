"""A console link: the ground station's MAVLink connection to one node.

The console's links share a few UDP sockets (:class:`LinkSocket`, one per 16 links),
bound to ephemeral local ports on its host; a link sends through its socket to its
node's address (a built-in node's console port 15060+i+offset, or any PX4 endpoint
added by address), and each datagram that arrives goes to the link of its sender. A
node's link latches onto the first client that talks to it (as PX4 does), so the
console's first heartbeat makes the node's console link stream to this socket; the
GCS port (18570+i → 14550) stays the user's ground station's, and the console never
needs the shared port 14550 (tests and several consoles run side by side). One socket
for 16 nodes is one readiness event and one final empty read per wake-up, not 16.

The link decodes everything it receives, keeps the node's :class:`Telemetry` up to
date, and hands messages to operations that :meth:`NodeLink.listen` for them; a text
sent as STATUSTEXT chunks (PX4's ``id``/``chunk_seq``) is handed on whole, once.
Only the console's event loop touches a link. Datagrams from addresses no link has are
counted (``LinkSocket.strays``) and dropped; messages from another system id are
ignored; undecodable bytes are counted.

A link given the node's signing key (``mavlink/signing.py``) signs everything it sends
(link id :data:`SIGNING_LINK_ID`) and accepts from the node only what is signed with that key,
and unsigned RADIO_STATUS, as QGroundControl does on a signed link; what it refuses is counted
(``signing_counters``).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import time
from collections.abc import Iterator

from pymavlink.dialects.v20 import common as mav

from imflysim.console.telemetry import TelemetryState
from imflysim.mavlink.decode import decode_datagram
from imflysim.mavlink.link import encode
from imflysim.mavlink.signing import GCS_UNSIGNED_ALLOWED, SigningCounters, SigningState, configure_outgoing, keep_up
from imflysim.mavlink.statustext import StatustextAssembler

SIK_SYSTEM_ID = 51
"""The system id SiK telemetry radios send RADIO_STATUS with (``'3'``)."""
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mav.MAV_COMP_ID_MISSIONPLANNER  # 190, as QGroundControl
MAX_DATAGRAM = 1400
CONNECTED_WITHIN_S = 3.0
SIGNING_LINK_ID = 200
"""The link id in the console's signatures. A node keeps one replay table for all its links (as
PX4 does), keyed by (link id, system, component): QGroundControl and MAVProxy use small link ids
with the same GCS ids (255/190), so the console's stream stays apart from theirs."""


class NodeLink:
    """The console's link to one node (see module docstring)."""

    def __init__(
        self,
        node_id: str,
        camp: str,
        address: tuple[str, int],
        system_id: int | None = None,
        component_id: int = 1,
        group: str = "",
        external: bool = False,
        signing_key: bytes | None = None,
    ):
        self.node_id = node_id
        self.camp = camp
        self.group = group
        self.external = external
        self.address = address
        self.system_id = system_id
        self.component_id = component_id
        self.telemetry = TelemetryState()
        self.socket: LinkSocket | None = None
        """The console socket this link sends through (set by :meth:`LinkSocket.attach`)."""
        self.param_types: dict[str, int] = {}
        """MAV_PARAM_TYPE of every parameter seen, so sets are encoded right (PX4: int32 bytewise)."""
        self.last_heartbeat: float | None = None
        self.radio: tuple[float, object] | None = None
        """(monotonic time, RADIO_STATUS) the ground radio last reported for this node (SiK's system id)."""
        self.rx_messages = 0
        self.rx_malformed = 0
        self.tx_messages = 0
        self._listeners: list[tuple[frozenset[str], Inbox]] = []
        self._tx = mav.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self._locks: dict[str, asyncio.Lock] = {}
        self._texts = StatustextAssembler()
        self.signing = SigningState(None, GCS_UNSIGNED_ALLOWED)
        """How the link checks what the node sends (no key: everything accepted)."""
        self.signing_counters = SigningCounters()
        self.set_signing_key(signing_key)
        self.closed = False

    def set_signing_key(self, key: bytes | None) -> None:
        """Sign with ``key`` and accept only what the node signs with it (``None``: no signing)."""
        self.signing.set_key(key)
        configure_outgoing(self._tx.signing, key, SIGNING_LINK_ID)

    def lock(self, microservice: str) -> asyncio.Lock:
        """One exchange per microservice (``param``, ``mission``, ``command``) and node at a time."""
        lock = self._locks.get(microservice)
        if lock is None:
            lock = self._locks[microservice] = asyncio.Lock()
        return lock

    # -- state -----------------------------------------------------------------------
    @property
    def target_system(self) -> int:
        return self.system_id or 0

    def link_state(self, now: float | None = None) -> str:
        if self.last_heartbeat is None:
            return "waiting"
        now = time.monotonic() if now is None else now
        return "connected" if now - self.last_heartbeat <= CONNECTED_WITHIN_S else "lost"

    def heartbeat_age_s(self, now: float | None = None) -> float | None:
        if self.last_heartbeat is None:
            return None
        return (time.monotonic() if now is None else now) - self.last_heartbeat

    @property
    def address_text(self) -> str:
        return f"{self.address[0]}:{self.address[1]}"

    # -- receiving (LinkSocket hands over this node's datagrams) ---------------------------
    def datagram_received(self, data: bytes) -> None:
        decoded = decode_datagram(data)
        self.rx_malformed += decoded.malformed + decoded.unknown
        msgs = decoded.messages
        if self.signing.key is not None:
            msgs, _ = self.signing.admit(msgs, self.signing_counters)
        for msg in msgs:
            self._receive(msg, msg._type)

    def _receive(self, msg, mtype: str) -> None:
        src = msg.get_srcSystem()
        if mtype == "RADIO_STATUS" and src == SIK_SYSTEM_ID:  # the telemetry radio, not the vehicle
            self.radio = (time.monotonic(), msg)
            return
        if mtype == "HEARTBEAT":
            if msg.autopilot == mav.MAV_AUTOPILOT_INVALID:
                return  # another GCS or a peripheral, not the vehicle
            if self.system_id is None:
                self.system_id = src
                self.component_id = msg.get_srcComponent()
            if src == self.system_id:
                self.last_heartbeat = time.monotonic()
        if self.system_id is not None and src != self.system_id:
            return
        self.rx_messages += 1
        if mtype == "STATUSTEXT":  # chunks become one text
            for text in self._texts.add(msg, time.monotonic()):
                self._deliver(text, mtype)
            return
        if self._texts.pending:  # a text whose last chunk never came
            for text in self._texts.expire(time.monotonic()):
                self._deliver(text, "STATUSTEXT")
        self._deliver(msg, mtype)

    def _deliver(self, msg, mtype: str) -> None:
        self.telemetry.update(msg, mtype)
        for types, inbox in self._listeners:
            if mtype in types:
                inbox.put(msg)

    # -- sending --------------------------------------------------------------------------
    def send(self, *msgs) -> None:
        """Send messages, packed into as few datagrams as fit (PX4 parses a byte stream)."""
        transport = self.socket.transport if self.socket is not None else None
        if transport is None or self.closed:
            return
        chunk: list[bytes] = []
        size = 0
        if self._tx.signing.sign_outgoing:
            keep_up(self._tx.signing)
        for msg in msgs:
            data = encode(msg, self._tx)
            self._tx.seq = (self._tx.seq + 1) % 256
            if chunk and size + len(data) > MAX_DATAGRAM:
                transport.sendto(b"".join(chunk), self.address)
                chunk, size = [], 0
            chunk.append(data)
            size += len(data)
        if chunk:
            transport.sendto(b"".join(chunk), self.address)
        self.tx_messages += len(msgs)

    def send_heartbeat(self) -> None:
        self.send(
            mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3)
        )

    @contextlib.contextmanager
    def listen(self, *types: str) -> Iterator[Inbox]:
        """Messages of ``types`` from the node, from now until the block ends."""
        entry = (frozenset(types), Inbox())
        self._listeners.append(entry)
        try:
            yield entry[1]
        finally:
            self._listeners.remove(entry)

    def close(self) -> None:
        self.closed = True
        if self.socket is not None:
            self.socket.detach(self)


class LinkSocket(asyncio.DatagramProtocol):
    """One of the console's UDP sockets: its links send through it, and each datagram
    goes to the link whose address sent it (module docstring)."""

    def __init__(self):
        self.transport: asyncio.DatagramTransport | None = None
        self._by_address: dict[tuple, NodeLink] = {}
        self.strays = 0

    def connection_made(self, transport) -> None:
        self.transport = transport

    def connection_lost(self, exc) -> None:
        self.transport = None

    def error_received(self, exc) -> None:  # ICMP port unreachable: a node is not there (yet)
        pass

    def datagram_received(self, data: bytes, addr) -> None:
        link = self._by_address.get(addr if len(addr) == 2 else tuple(addr[:2]))
        if link is None:
            self.strays += 1
            return
        link.datagram_received(data)

    @property
    def link_count(self) -> int:
        return len(self._by_address)

    def link_at(self, address: tuple) -> NodeLink | None:
        return self._by_address.get(address)

    def attach(self, link: NodeLink) -> None:
        """Route ``link.address``'s datagrams to ``link`` and let it send (one link per address:
        the service checks)."""
        self._by_address[link.address] = link
        link.socket = self

    def detach(self, link: NodeLink) -> None:
        if self._by_address.get(link.address) is link:
            del self._by_address[link.address]
        link.socket = None

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


class Inbox:
    """The messages one operation listens for, in arrival order (:meth:`NodeLink.listen`).

    A deque and at most one waiting future: an exchange waits for every answer, and
    ``asyncio.Queue`` with ``wait_for`` costs a task and its wake-ups per message —
    the console's largest cost when it talks to a hundred nodes at once.
    """

    __slots__ = ("_items", "_waiter")

    def __init__(self):
        self._items: collections.deque = collections.deque()
        self._waiter: asyncio.Future | None = None

    def put(self, msg) -> None:
        self._items.append(msg)
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    async def next(self, timeout_s: float):
        """The next message, or ``None`` after ``timeout_s`` of silence."""
        if self._items:
            return self._items.popleft()
        loop = asyncio.get_running_loop()
        waiter = self._waiter = loop.create_future()
        timer = loop.call_later(max(timeout_s, 0.0), _expire, waiter)
        try:
            await waiter
        finally:
            timer.cancel()
            self._waiter = None
        return self._items.popleft() if self._items else None


def _expire(waiter: asyncio.Future) -> None:
    if not waiter.done():
        waiter.set_result(None)
