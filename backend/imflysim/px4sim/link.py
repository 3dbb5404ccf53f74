"""One PX4 node's simulator link: a TCP listener PX4 connects to, and what PX4 sent.

PX4's ``simulator_mavlink`` is the TCP client: instance ``i`` connects to
``localhost:4560+i`` and retries every 0.5 ms until it gets through. Once connected it
sends a HEARTBEAT, asks for HIL_STATE_QUATERNION with SET_MESSAGE_INTERVAL (5000 µs), waits
for the first HIL_SENSOR (its startup script blocks until then) and from then on answers
sensor data with HIL_ACTUATOR_CONTROLS (``mode``: 1 custom | 128 armed; ``flags`` bit 0:
its lockstep scheduler is on).

:class:`Px4Link` owns the sockets and parses what arrives (pymavlink, robust parsing):
a packet that does not decode, or HIL_ACTUATOR_CONTROLS whose controls are not finite or
outside PX4's −1…1, is refused with a log line naming the node, counted, and changes
nothing (a refused answer still counts as PX4's answer for lockstep; the controls keep
their previous values). The lockstep itself is ``lockstep.py``.
"""

from __future__ import annotations

import enum
import logging
import socket
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mav

log = logging.getLogger(__name__)

MODE_FLAG_ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED  # 128
FLAG_LOCKSTEP = 1
"""HIL_ACTUATOR_CONTROLS.flags bit 0: PX4 runs its lockstep scheduler (ENABLE_LOCKSTEP_SCHEDULER)."""
_RECV_BYTES = 65536


class LinkPhase(enum.Enum):
    """Where a PX4 node's link is."""

    CLOSED = "closed"
    """Not listening yet (before the simulation's first step) or closed."""
    LISTENING = "listening"
    """Waiting for PX4 to connect; the node is held (not stepped)."""
    STARTING = "starting"
    """Connected, PX4 is booting: sensor data goes out every frame, nothing is awaited yet."""
    LOCKSTEP = "lockstep"
    """PX4 answered with its lockstep flag: every frame waits for its answer."""
    FREE_RUNNING = "free_running"
    """PX4 answers without the lockstep flag: the latest controls apply, nothing is awaited."""
    LOST = "lost"
    """PX4 stopped answering or closed the connection; the node is frozen."""


@dataclass(frozen=True)
class Px4Controls:
    """One accepted HIL_ACTUATOR_CONTROLS."""

    time_usec: int
    controls: np.ndarray
    armed: bool
    lockstep: bool


class Px4Link:
    """The simulator end of one PX4 instance's TCP connection."""

    def __init__(self, node_id: str, system_id: int, host: str, port: int, used_channels: tuple[int, ...]):
        self.node_id = node_id
        self.host = host
        self.port = port
        self.used_channels = used_channels
        self.phase = LinkPhase.CLOSED
        self.listener: socket.socket | None = None
        self.conn: socket.socket | None = None
        self.mav = mav.MAVLink(None, srcSystem=system_id, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.answers = 0
        """HIL_ACTUATOR_CONTROLS received on this connection (accepted or refused)."""
        self.refused = 0
        """Packets refused (undecodable, or controls out of range)."""
        self.latest: Px4Controls | None = None
        self.heartbeats = 0
        self.state_interval_us: int | None = None
        """HIL_STATE_QUATERNION interval PX4 asked for (``None``: not asked; 0 or less: stop)."""
        self.sent_sensors = 0
        self.lost_reason = ""

    @property
    def where(self) -> str:
        """The link's address, for log lines."""
        return f"TCP {self.port}"

    # -- sockets ---------------------------------------------------------------------
    def open(self) -> None:
        """Start listening (OSError naming the node and port when the port is taken)."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise OSError(
                exc.errno, f"PX4 node {self.node_id}: cannot listen on TCP {self.host}:{self.port} ({exc.strerror})"
            ) from None
        sock.listen(1)
        sock.setblocking(False)
        self.listener = sock
        self.phase = LinkPhase.LISTENING
        log.info("PX4 node %s: waiting for PX4 on TCP %s:%d", self.node_id, self.host, self.port)

    def try_accept(self) -> bool:
        """Accept PX4's connection if it is there (never blocks)."""
        if self.phase is not LinkPhase.LISTENING or self.listener is None:
            return False
        try:
            conn, peer = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return False
        conn.setblocking(True)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn = conn
        self.phase = LinkPhase.STARTING
        log.info("PX4 node %s: PX4 connected from %s:%d", self.node_id, *peer[:2])
        return True

    def send(self, messages) -> None:
        """Send messages to PX4; a broken connection marks the link lost."""
        if self.conn is None:
            return
        data = b"".join(m.pack(self.mav) for m in messages)
        try:
            self.conn.sendall(data)
        except OSError as exc:
            self.lose(f"the connection broke while sending ({exc})")

    def receive(self) -> None:
        """Read what is waiting (call when the socket is readable) and handle each message."""
        if self.conn is None:
            return
        try:
            data = self.conn.recv(_RECV_BYTES)
        except OSError as exc:
            self.lose(f"the connection broke ({exc})")
            return
        if not data:
            self.lose("PX4 closed the connection")
            return
        self.feed(data)

    def feed(self, data: bytes) -> None:
        """Parse bytes PX4 sent and handle each message."""
        try:
            messages = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises on a few malformed headers even when robust
            self.refuse(f"an undecodable packet ({exc})")
            return
        for msg in messages:
            self.handle(msg)

    def close(self) -> None:
        for sock in (self.conn, self.listener):
            if sock is not None:
                try:
                    sock.close()
                except OSError:
                    pass
        self.conn = self.listener = None
        if self.phase is not LinkPhase.LOST:
            self.phase = LinkPhase.CLOSED

    # -- what PX4 says ---------------------------------------------------------------
    def handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.refuse(f"a packet that does not decode ({msg.reason})")
        elif kind == "HEARTBEAT":
            self.heartbeats += 1
        elif kind == "COMMAND_LONG":
            if (
                msg.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL
                and int(msg.param1) == mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
            ):
                self.state_interval_us = int(msg.param2)
        elif kind == "HIL_ACTUATOR_CONTROLS":
            self.answers += 1
            controls = np.array(msg.controls, dtype=float)
            used = controls[list(self.used_channels)]
            if not np.isfinite(used).all() or (np.abs(used) > 1.0 + 1e-6).any():
                bad = {
                    c: float(controls[c])
                    for c in self.used_channels
                    if not np.isfinite(controls[c]) or abs(controls[c]) > 1.0 + 1e-6
                }
                self.refuse(f"HIL_ACTUATOR_CONTROLS with controls outside -1..1 on channels {bad}")
                return
            armed = bool(msg.mode & MODE_FLAG_ARMED)
            self.latest = Px4Controls(
                int(msg.time_usec),
                controls if armed else np.zeros_like(controls),
                armed,
                bool(msg.flags & FLAG_LOCKSTEP),
            )
            if self.phase is LinkPhase.STARTING:
                self.phase = LinkPhase.LOCKSTEP if self.latest.lockstep else LinkPhase.FREE_RUNNING
                log.info(
                    "PX4 node %s: first actuator controls (%s)",
                    self.node_id,
                    "lockstep" if self.latest.lockstep else "no lockstep flag: free running",
                )

    def refuse(self, what: str) -> None:
        self.refused += 1
        if self.refused <= 10 or self.refused % 1000 == 0:
            log.warning(
                "PX4 node %s (%s): refused %s; nothing changed (%d refused so far)",
                self.node_id,
                self.where,
                what,
                self.refused,
            )

    def lose(self, reason: str) -> None:
        if self.phase is LinkPhase.LOST:
            return
        self.phase = LinkPhase.LOST
        self.lost_reason = reason
        log.error("PX4 node %s (%s): lost: %s", self.node_id, self.where, reason)
        if self.conn is not None:
            try:
                self.conn.close()
            except OSError:
                pass
            self.conn = None
