"""A UDP relay between the console and one node that delays, holds or duplicates datagrams on cue.

Load makes a node's answers lag by seconds and makes both sides' timers fire, so requests and
items cross and repeat; this relay produces the same situations on an idle machine, on cue and
in order, so the mission protocol can be tested against them deterministically. The console
talks to :attr:`FaultyLink.port` (added as an external node); the relay forwards to the node's
console port from a socket of its own, which the node's link latches onto.

What it does is given per direction (:data:`TO_NODE`, :data:`TO_CONSOLE`):

- ``hold(direction, seconds, when)``: once a datagram for which ``when(messages)`` is true comes by
  in that direction, that datagram and everything after it in that direction wait until
  ``seconds`` after it arrived, then go on in their order (a lag spike);
- ``delay(direction, seconds)``: every datagram waits ``seconds`` (a slow link);
- ``duplicate(direction)``: every datagram is sent twice;
- ``drop(direction, count, when)``: the next ``count`` datagrams for which ``when(messages)`` is
  true are lost (a lossy link, on cue).

It counts the MAVLink messages it forwarded per type and direction (:attr:`counts`), and stops
forwarding beyond :attr:`limit`.
"""

from __future__ import annotations

import collections
import contextlib
import heapq
import itertools
import select
import socket
import threading
import time

from console_stub import free_stub_endpoints
from imflysim.console import ConsoleService
from imflysim.mavlink.decode import decode_datagram
from imflysim.ports import node_ports

TO_NODE, TO_CONSOLE = "to_node", "to_console"


class FaultyLink:
    def __init__(self, node_port: int, host: str = "127.0.0.1"):
        self.node = (host, node_port)
        self.console: tuple[str, int] | None = None
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the console talks to this
        self._front.bind((host, 0))
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the node answers this
        self._back.bind((host, 0))
        self.port = self._front.getsockname()[1]
        self._lock = threading.Lock()
        self._holds: dict[str, list[tuple[float, object]]] = {TO_NODE: [], TO_CONSOLE: []}
        self._held_until = {TO_NODE: 0.0, TO_CONSOLE: 0.0}
        self._delay = {TO_NODE: 0.0, TO_CONSOLE: 0.0}
        self._copies = {TO_NODE: 1, TO_CONSOLE: 1}
        self._drops: dict[str, list[list]] = {TO_NODE: [], TO_CONSOLE: []}
        """Per direction, ``[datagrams left to drop, when]``."""
        self.dropped = {TO_NODE: 0, TO_CONSOLE: 0}
        """Datagrams dropped per direction."""
        self._queue: list = []  # (release time, order, direction, data)
        self._order = itertools.count()
        self._last_release = {TO_NODE: 0.0, TO_CONSOLE: 0.0}
        self.counts: dict[str, collections.Counter] = {d: collections.Counter() for d in (TO_NODE, TO_CONSOLE)}
        self.limit: int | None = None
        """Forward at most this many messages, then drop everything (a runaway stays bounded)."""
        self.spikes: list[tuple[str, float]] = []
        """(direction, when) of every hold that started."""
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="faulty-link", daemon=True)
        self._thread.start()

    # -- what to do ----------------------------------------------------------------------
    def hold(self, direction: str, seconds: float, when) -> None:
        with self._lock:
            self._holds[direction].append((seconds, when))

    def delay(self, direction: str, seconds: float) -> None:
        with self._lock:
            self._delay[direction] = seconds

    def duplicate(self, direction: str, copies: int = 2) -> None:
        with self._lock:
            self._copies[direction] = copies

    def drop(self, direction: str, count: int, when) -> None:
        with self._lock:
            self._drops[direction].append([count, when])

    def total(self) -> int:
        """MAVLink messages forwarded, both directions."""
        return sum(sum(c.values()) for c in self.counts.values())

    # -- the relay -----------------------------------------------------------------------
    def _arrived(self, direction: str, data: bytes, now: float) -> None:
        msgs = decode_datagram(data).messages
        if self.limit is not None and self.total() >= self.limit:
            return
        with self._lock:
            for rule in self._drops[direction]:
                if rule[0] > 0 and rule[1](msgs):
                    rule[0] -= 1
                    self.dropped[direction] += 1
                    return
            for k, (seconds, when) in enumerate(self._holds[direction]):
                if when(msgs):
                    del self._holds[direction][k]
                    self._held_until[direction] = max(self._held_until[direction], now + seconds)
                    self.spikes.append((direction, now))
                    break
            release = max(now + self._delay[direction], self._held_until[direction], self._last_release[direction])
            self._last_release[direction] = release  # a direction keeps its order
            for _ in range(self._copies[direction]):
                heapq.heappush(self._queue, (release, next(self._order), direction, data))
                self.counts[direction].update(m.get_type() for m in msgs)

    def _run(self) -> None:
        socks = [self._front, self._back]
        while not self._stop:
            now = time.monotonic()
            with self._lock:
                wait = min(0.05, self._queue[0][0] - now) if self._queue else 0.05
            readable, _, _ = select.select(socks, [], [], max(wait, 0.0))
            now = time.monotonic()
            for sock in readable:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self._front:
                    self.console = addr
                    self._arrived(TO_NODE, data, now)
                else:
                    self._arrived(TO_CONSOLE, data, now)
            due = []
            with self._lock:
                while self._queue and self._queue[0][0] <= now:
                    due.append(heapq.heappop(self._queue))
            for _, _, direction, data in due:
                try:
                    if direction == TO_NODE:
                        self._back.sendto(data, self.node)
                    elif self.console is not None:
                        self._front.sendto(data, self.console)
                except OSError:
                    pass

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=5)
        self._front.close()
        self._back.close()


def message(mtype: str, **fields):
    """A ``when`` for :meth:`FaultyLink.hold`: the datagram carries a ``mtype`` message with these fields."""

    def when(msgs) -> bool:
        return any(m.get_type() == mtype and all(getattr(m, k) == v for k, v in fields.items()) for m in msgs)

    return when


@contextlib.contextmanager
def console_through_relay():
    """One stub node, the console reaching it through a :class:`FaultyLink`: yields (console, relay, autopilot)."""
    endpoints, autopilots, offset = free_stub_endpoints(1)
    relay = FaultyLink(node_ports(0, offset).console_local)
    console = ConsoleService(port_offset=offset)
    try:
        console.add_external("n0", "127.0.0.1", relay.port, camp="blue", system_id=1)
        yield console, relay, autopilots[0]
    finally:
        console.close()
        relay.close()
        endpoints.close()
