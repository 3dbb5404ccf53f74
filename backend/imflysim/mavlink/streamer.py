"""The telemetry streamer: every endpoint's periodic telemetry, built and sent in a
process of its own.

Building and framing a swarm's telemetry is the MAVLink layer's heaviest work (100
nodes at PX4's default GCS rates are ≈ 3,500 messages in ≈ 1,600 datagrams a second).
Done on a thread of the simulation process it competes with JSBSim for the GIL; here
it runs in a child process on another core, and the simulation process only hands it
what it cannot know by itself:

- the latest snapshot's state rows, through shared memory (:class:`SnapshotBoard`,
  written by the MAVLink I/O thread whenever a new snapshot appears);
- each node's autopilot status (mode, armed, battery, home, mission progress) when it
  may have changed and at :data:`STATUS_REFRESH_S` at the latest, as its rows of the snapshot's
  status table (:func:`status_rows`: a few arrays per message for a hundred nodes, where an
  ``AutopilotStatus`` per node cost both processes a build and a pickle each); the streamer
  builds a node's ``AutopilotStatus`` from them when its telemetry first reads it;
- each link's stream settings (destination, message intervals) when they change;
- every datagram the endpoints answer with (PARAM_VALUE, COMMAND_ACK, MISSION_*,
  events): the streamer is the only sender on every socket, so it re-stamps each
  frame with the link's next sequence number (and its checksum) — a GCS sees one
  gap-free sequence per vehicle, as from PX4;
- each node's signing key (with the link's stream settings): the streamer makes every
  datagram's final bytes, so it is where frames are signed — the telemetry it builds and
  the answers it re-stamps, one signing timestamp per link (``signing.py``).

- when the runtime records (docs/recording.md), a directory for the nodes' tlogs and the
  datagrams the I/O thread received: the streamer appends everything each node's links
  send and receive to ``<node>.tlog`` (``imflysim.recording.tlog``), flushed every
  ``tlog.FLUSH_S``.

The sockets stay the I/O thread's for receiving; the streamer gets duplicates of their
descriptors (``socket.send_fds``) and only sends. Control messages travel over a Unix
``SOCK_SEQPACKET`` pair as pickles; the streamer reports its counters and CPU time back
the same way every :data:`REPORT_S`.
"""

from __future__ import annotations

import functools
import heapq
import itertools
import logging
import os
import pickle
import select
import socket
import time
from dataclasses import dataclass
from multiprocessing import shared_memory
from types import SimpleNamespace

import numpy as np
from pymavlink.dialects.v20 import common as mav

from imflysim import children
from imflysim.autopilot.interface import AutopilotStatus
from imflysim.autopilot.status import COLUMNS, AutopilotTable
from imflysim.datalink.ground import Direction, GroundLinkState
from imflysim.datalink.sik import RadioSide
from imflysim.mavlink.crc import crc16
from imflysim.mavlink.ground import (
    SIK_COMPONENT_ID,
    SIK_SYSTEM_ID,
    STATE_PART_NODES,
    GroundGate,
    GroundSetup,
    RadioReport,
    px4_rate_mult,
    radio_status_message,
)
from imflysim.mavlink.link import LINK_KINDS, Link, LinkKind, encode
from imflysim.mavlink.signing import IFLAG_SIGNED, SIGNATURE_LEN, configure_outgoing, keep_up, sign_frame
from imflysim.mavlink.udp import send_datagram, send_message
from imflysim.physics.fdm import STATE_FIELDS
from imflysim.recording import tlog

log = logging.getLogger(__name__)

STREAMER_NICE = 5
"""The streamer's scheduling niceness above the simulation's."""
STATUS_REFRESH_S = 0.5
"""Every node's status reaches the streamer at least this often (HEARTBEAT is 1 Hz)."""
REPORT_S = 0.5
ROUND_S = 0.01
"""Telemetry rounds are at least this far apart."""
COALESCE_S = 0.03
"""A link that fires sends everything due within this window too (fewer datagrams)."""
MAX_FDS_PER_MESSAGE = 99
"""Sockets passed per control message: a multiple of the links per node, so a node's links
travel together."""
STATUS_ROWS_PER_MESSAGE = 128
"""Status table rows per control message (≈ 20 KB pickled: well below MAX_MESSAGE)."""
REPORT_LINKS_PER_MESSAGE = 1000
TX_COUNTERS = ("tx_messages", "tx_datagrams", "tx_dropped", "tx_radio_dropped")
"""What the streamer reports per link (it sends everything; the I/O thread receives)."""
MAX_MESSAGE = 1 << 16
"""Control messages stay below this (one receive buffer of it: under malloc's mmap
threshold, so a receive costs microseconds); big batches are split."""
SEND_BATCH_BYTES = 32 * 1024
"""Queued datagrams are posted once they add up to this much (well below MAX_MESSAGE)."""
GROUND_ROWS_PER_MESSAGE = 100
"""Ground-link rows (``GroundGate.rows``) per report message (each ≈ 300 bytes pickled)."""
RADIO_STATUS_S = 1.0
"""The ground radio's RADIO_STATUS period (SiK sends one per heartbeat it sees, about 1 Hz)."""
_CRC_EXTRA = {msg_id: cls.crc_extra for msg_id, cls in mav.mavlink_map.items()}
_HEADER_LEN = 10


_KIND_SLOT = {kind: k for k, kind in enumerate(LINK_KINDS)}


def link_id(index: int, kind: LinkKind) -> int:
    """A link's number in the streamer: node ``index``'s GCS link is 3i, offboard 3i+1, console 3i+2."""
    return len(LINK_KINDS) * index + _KIND_SLOT[kind]


def link_index(lid: int) -> int:
    """The node index of link id ``lid``."""
    return lid // len(LINK_KINDS)


def restamp(data: bytes, next_seq, signing=None) -> bytes:
    """The MAVLink 2 frames in ``data`` with sequence numbers from ``next_seq()`` and
    their checksums recomputed; signed with ``signing`` (a pymavlink ``MAVLinkSigning``)
    when it signs. Unknown or already signed frames pass unchanged."""
    sign = signing is not None and signing.sign_outgoing
    out = bytearray(data)
    signed: list[bytes] = []
    i = done = 0
    n = len(out)
    while i + _HEADER_LEN + 2 <= n and out[i] == 0xFD:
        plen, incompat = out[i + 1], out[i + 2]
        end = i + _HEADER_LEN + plen + 2 + (SIGNATURE_LEN if incompat & IFLAG_SIGNED else 0)
        if end > n:
            break
        msg_id = out[i + 7] | out[i + 8] << 8 | out[i + 9] << 16
        extra = _CRC_EXTRA.get(msg_id)
        if extra is not None and not incompat & IFLAG_SIGNED:
            out[i + 4] = next_seq()
            if sign:
                out[i + 2] = incompat | IFLAG_SIGNED  # the checksum covers the flag
            body_end = i + _HEADER_LEN + plen
            crc = crc16(bytes(out[i + 1 : body_end]) + bytes((extra,)))
            out[body_end] = crc & 0xFF
            out[body_end + 1] = crc >> 8
            if sign:
                signed.append(bytes(out[done:i]))  # frames passed unchanged before this one
                signed.append(sign_frame(bytes(out[i:end]), signing))
                done = end
        i = end
    if not sign:
        return bytes(out)
    signed.append(bytes(out[done:]))
    return b"".join(signed)


_DERIVED_COLUMNS = tuple(name for name, v in vars(AutopilotTable).items() if isinstance(v, functools.cached_property))
"""The table's columns derived from the others on first read (landed state, MAV_STATE, arming check)."""


def status_rows(table: AutopilotTable, lo: int, hi: int) -> AutopilotTable:
    """Rows ``lo`` to ``hi`` of a status table (row ``lo`` becomes row 0), derived columns included: what the
    streamer gets of the nodes whose status it needs (a table of doubles has its derived columns given, not
    derived, so they travel as they are)."""
    reasons = {i - lo: text for i, text in table.infeasible_reasons.items() if lo <= i < hi}
    part = AutopilotTable(**{name: getattr(table, name)[lo:hi] for name in COLUMNS}, infeasible_reasons=reasons)
    for name in _DERIVED_COLUMNS:
        object.__setattr__(part, name, getattr(table, name)[lo:hi])
    return part


# ----------------------------------------------------------------------------- snapshots
class SnapshotBoard:
    """The latest snapshot's state rows in shared memory, guarded by a sequence count
    (odd while being written): one writer (the I/O thread), one reader (the streamer).
    A board wider than the state rows carries the snapshot's ``sensor_rows`` after them
    (the estimate and the sensor samples the sensor messages are built from)."""

    _HEAD = 7  # float64 slots before the rows: version, frame, time_s, rows, origin lat, lon, alt

    def __init__(self, rows: int, width: int, name: str | None = None):
        self.rows, self.width = rows, width
        size = (self._HEAD + rows * width) * 8
        if name is None:
            self.shm = shared_memory.SharedMemory(create=True, size=size)
            self.owner = True
        else:
            self.shm = shared_memory.SharedMemory(name=name)
            self.owner = False
        buf = np.ndarray((self._HEAD + rows * width,), dtype=np.float64, buffer=self.shm.buf)
        self._head = buf[: self._HEAD]
        self._states = buf[self._HEAD :].reshape(rows, width)
        if self.owner:
            self._head[:] = 0.0

    @property
    def name(self) -> str:
        return self.shm.name

    def write(self, snap) -> None:
        states = np.asarray(snap.states)
        n = min(len(states), self.rows)
        head = self._head
        head[0] += 1.0  # odd: writing
        w = states.shape[1]
        self._states[:n, :w] = states[:n]
        if self.width > w:
            self._states[:n, w:] = snap.sensor_rows[:n]
        head[1] = float(getattr(snap, "frame", 0))
        head[2] = float(snap.time_s)
        head[3] = float(n)
        head[4], head[5], head[6] = snap.origin
        head[0] += 1.0  # even: consistent

    def version(self) -> float:
        return float(self._head[0])

    def read(self):
        """``(version, frame, time_s, states copy, origin)``, or ``None`` while nothing
        was written or a write is under way."""
        for _ in range(3):
            v0 = float(self._head[0])
            if v0 == 0.0 or int(v0) & 1:
                continue
            n = int(self._head[3])
            frame, time_s = int(self._head[1]), float(self._head[2])
            origin = (float(self._head[4]), float(self._head[5]), float(self._head[6]))
            states = self._states[:n].copy()
            if float(self._head[0]) == v0:
                return v0, frame, time_s, states, origin
        return None

    def close(self) -> None:
        if not hasattr(self, "_states"):
            return  # closed already
        del self._head, self._states
        self.shm.close()
        if self.owner:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass


# ----------------------------------------------------------------------------- control channel
def _send(sock: socket.socket, message, fds: list[int] | None = None) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    if fds:
        socket.send_fds(sock, [data], fds)
    else:
        sock.send(data)


_FD_SPACE = socket.CMSG_SPACE(MAX_FDS_PER_MESSAGE * 4)


def _recv(sock: socket.socket):
    data, ancillary, flags, _addr = sock.recvmsg(MAX_MESSAGE, _FD_SPACE)
    if not data:
        raise EOFError("streamer control channel closed")
    fds: list[int] = []
    for level, kind, payload in ancillary:
        if level == socket.SOL_SOCKET and kind == socket.SCM_RIGHTS:
            fds.extend(memoryview(payload).cast("i")[: len(payload) // 4])
    if flags & socket.MSG_TRUNC:
        raise RuntimeError("streamer control message larger than MAX_MESSAGE")
    return pickle.loads(data), fds


@dataclass
class LinkSetup:
    """What the streamer needs to stream one link (plain data)."""

    link_id: int
    index: int
    kind: LinkKind
    system_id: int
    destination: tuple[str, int] | None
    intervals_s: dict[str, float]
    """Message name → interval, s (empty: the link streams nothing)."""
    phase: float
    """Where in its interval a newly streamed message starts (0..1; spreads the nodes)."""
    signing_key: bytes | None = None
    """The node's signing key (``None``: the link sends unsigned)."""
    signing_timestamp: int = 0
    """Signing timestamps on this link start no earlier (a SETUP_SIGNING's initial timestamp)."""


@dataclass(frozen=True)
class TlogControl:
    """Log every node's traffic into ``directory/<node id>.tlog`` from now on; ``directory`` ``None``: stop."""

    directory: str | None
    node_ids: dict[int, str]


@dataclass(frozen=True)
class Received:
    """Datagrams the I/O thread received, for the tlogs: ``(link id, wall time, bytes)`` each."""

    datagrams: list[tuple[int, float, bytes]]


# ----------------------------------------------------------------------------- parent side
class StreamerClient:
    """The simulation process's handle on the streamer (MAVLink I/O thread only, except
    :meth:`close`)."""

    def __init__(self, capacity: int, width: int, start_unix_s: float):
        self.board = SnapshotBoard(max(capacity, 1), width)
        self._outbox: list[tuple[int, bytes]] = []
        self._outbox_bytes = 0
        self._received: list[tuple[int, float, bytes]] = []
        """Datagrams the I/O thread received, for the tlogs (only while :meth:`start_tlogs` is on)."""
        self._ctl, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        ctx = children.context()
        self.process = ctx.Process(
            target=_child_main,
            args=(child, self.board.name, self.board.rows, width, start_unix_s),
            name="imflysim-telemetry",
            daemon=True,
        )
        self.process.start()
        child.close()
        self.counters: dict[int, tuple[int, ...]] = {}
        self.ground_rows: list[dict] = []
        self._radio_reports: list[RadioReport] = []
        """The DOWN gate's :class:`RadioReport` s not yet mirrored into the UP gate (:meth:`take_radio_reports`)."""
        """The DOWN ground-link rows as the streamer last reported them (``mavlink/ground.py``)."""
        self._ground_parts: list[dict] = []
        """Per link id, the streamer's last reported :data:`TX_COUNTERS`."""
        self.cpu_s = 0.0
        self.closed = False
        message, _ = _recv(self._ctl)
        if message != ("ready",):
            raise RuntimeError(f"telemetry streamer did not start: {message!r}")
        self._ctl.setblocking(False)

    def fileno(self) -> int:
        return self._ctl.fileno()

    def _post(self, message, fds: list[int] | None = None) -> None:
        if self._outbox:
            self.flush_sends()  # what was sent before this message goes first
        self._post_now(message, fds)

    def _post_now(self, message, fds: list[int] | None = None) -> None:
        if self.closed:
            return
        try:
            if not fds and send_message(self._ctl, pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)):
                return  # the usual case: one syscall, the GIL kept (see udp.py)
            self._ctl.setblocking(True)  # file descriptors to pass, or the streamer is behind: wait
            try:
                _send(self._ctl, message, fds)
            finally:
                self._ctl.setblocking(False)
        except OSError as exc:
            self._lost(exc)

    def _lost(self, why) -> None:
        """The streamer is gone (it never should be): say so once; the simulation goes on."""
        if not self.closed:
            self.closed = True
            log.error("MAVLink telemetry streamer process lost (%s): endpoints no longer send", why)

    # -- what the I/O thread tells it
    def add_links(self, setups: list[LinkSetup], socks: list[socket.socket], nodes: dict[int, object]) -> None:
        for start in range(0, len(setups), MAX_FDS_PER_MESSAGE):
            part = setups[start : start + MAX_FDS_PER_MESSAGE]
            fds = [s.fileno() for s in socks[start : start + MAX_FDS_PER_MESSAGE]]
            meta = {s.index: _node_meta(nodes[s.index]) for s in part}
            self._post(("add", part, meta), fds)

    def remove_links(self, ids: list[int]) -> None:
        self._post(("remove", ids))

    def set_nodes(self, nodes: dict[int, object], start_unix_s: float) -> None:
        self._post(("nodes", {i: _node_meta(n) for i, n in nodes.items()}, start_unix_s))

    def configure(self, setup: LinkSetup) -> None:
        self._post(("configure", setup))

    def follow_ground(self, state: GroundLinkState) -> None:
        """The coordinator's ground-link state (``Snapshot.ground_link``), in parts: the DOWN gate decides by it."""
        for lo in range(0, max(len(state), 1), STATE_PART_NODES):
            self._post(("ground_state", state.part(lo, min(lo + STATE_PART_NODES, len(state)))))

    def mirror_radios(self, report: RadioReport) -> None:
        """The UP gate's radios (``GroundGate.reports``): the ground radio's queue and the node radio's errors."""
        self._post(("radios", report))

    def take_radio_reports(self) -> list[RadioReport]:
        """The DOWN gate's reports since the last call (its node radios' queues, its ground radios' errors)."""
        reports, self._radio_reports = self._radio_reports, []
        return reports

    def set_ground(self, setup: GroundSetup | None) -> None:
        """Pass what the nodes send through the scenario's ground link (``None``: ideal)."""
        self.ground_rows = []
        self._post(("ground", setup))

    def statuses(self, table: AutopilotTable, time_s: float, indices: list[int]) -> None:
        """Nodes ``indices`` (ascending) have their status in ``table`` at simulated time ``time_s`` now: their
        rows go, :data:`STATUS_ROWS_PER_MESSAGE` at most per message."""
        start = 0
        while start < len(indices):
            lo, end = indices[start], start
            while end < len(indices) and indices[end] - lo < STATUS_ROWS_PER_MESSAGE:
                end += 1
            part = status_rows(table, lo, indices[end - 1] + 1)
            self._post(("status_rows", part, lo, time_s, indices[start:end]))
            start = end

    def send(self, lid: int, data: bytes) -> None:
        """Queue a datagram for link ``lid``; it leaves with :meth:`flush_sends` (the I/O
        thread calls it once per loop, so the replies to a burst of requests from many
        ground stations cost one control message, not one each)."""
        self._outbox.append((lid, data))
        self._outbox_bytes += len(data) + 16
        if self._outbox_bytes > SEND_BATCH_BYTES:
            self.flush_sends()

    def flush_sends(self) -> None:
        if self._received:
            got, self._received = self._received, []
            self._post_now(Received(got))
        if not self._outbox:
            return
        batch, self._outbox, self._outbox_bytes = self._outbox, [], 0
        self._post_now(("send", batch))

    def start_tlogs(self, directory: str, node_ids: dict[int, str]) -> None:
        """Log every node's traffic to ``directory/<node id>.tlog`` from now on (a new directory replaces the old)."""
        self._post(TlogControl(directory, dict(node_ids)))

    def stop_tlogs(self) -> None:
        self._post(TlogControl(None, {}))

    def received(self, lid: int, wall_unix_s: float, data: bytes) -> None:
        """A datagram link ``lid`` received (for the tlog; leaves with :meth:`flush_sends`)."""
        self._received.append((lid, wall_unix_s, data))
        self._outbox_bytes += len(data) + 24
        if self._outbox_bytes > SEND_BATCH_BYTES:
            self.flush_sends()

    def publish(self, snap) -> None:
        if len(snap.states) > self.board.rows:  # the swarm grew (a new scenario): a bigger board
            old = self.board
            self.board = SnapshotBoard(max(len(snap.states), 2 * old.rows), old.width)
            self._post(("board", self.board.name, self.board.rows))
            old.close()  # the streamer's mapping stays valid until it switches
        self.board.write(snap)

    def poll_reports(self) -> None:
        """Read what the streamer reported (counters, CPU) without blocking."""
        while True:
            try:
                message, _ = _recv(self._ctl)
            except (BlockingIOError, InterruptedError):
                return
            except (EOFError, OSError) as exc:
                self._lost(exc)
                return
            except RuntimeError as exc:  # an oversized message: a bug, never a reason to stop
                log.warning("telemetry streamer: %s", exc)
                continue
            if message[0] == "report":
                self.counters.update(message[1])
                self.cpu_s = message[2]
            elif message[0] == "radios":
                self._radio_reports.append(message[1])
            elif message[0] == "ground_rows":
                _, part, parts, rows = message
                self._ground_parts = rows if part == 0 else self._ground_parts + rows
                if part == parts - 1:
                    self.ground_rows = self._ground_parts

    def close(self) -> None:
        if self._ctl.fileno() < 0:
            return
        self._post(("close",))
        self.closed = True
        self.process.join(timeout=5)
        if self.process.is_alive():  # pragma: no cover - a stuck child
            self.process.kill()
            self.process.join(timeout=2)
        self._ctl.close()
        self.board.close()


def _node_meta(node) -> SimpleNamespace:
    return SimpleNamespace(
        node_id=getattr(node, "node_id", ""),
        vehicle_type=getattr(node, "vehicle_type", "multicopter"),
        control_names=tuple(getattr(node, "control_names", ()) or ()),
    )


# ----------------------------------------------------------------------------- child side
class _StatusHandle:
    """The streamer's view of an autopilot: the status from the rows it was last sent, built on first use."""

    def __init__(self):
        self.current: AutopilotStatus | None = None
        self._rows: AutopilotTable | None = None
        """The table rows not built into :attr:`current` yet (``None``: nothing new)."""
        self._row = 0
        self._time_s = 0.0

    def update(self, rows: AutopilotTable, row: int, time_s: float) -> None:
        self._rows, self._row, self._time_s = rows, row, time_s

    def status(self) -> AutopilotStatus | None:
        if self._rows is not None:
            status = self._rows.status(self._row, self._time_s)
            self._rows = None
            if status is not None:  # a row without an autopilot changes nothing (as no status sent did)
                self.current = status
        return self.current


@dataclass(eq=False)
class _LoggedLink(Link):
    """The streamer's link: what it sends also goes to its node's tlog while one is open."""

    tlog: tlog.TlogWriter | None = None
    tlog_bits: int = 0
    gate: GroundGate | None = None
    """The DOWN gate (``mavlink/ground.py``) while the ground link is modelled."""
    index: int = -1
    rate_mult: float = 1.0
    """PX4's stream-rate multiplier from the node's radio's RADIO_STATUS (``ground.px4_rate_mult``)."""

    def flush(self) -> None:
        out = self.out
        if not out:
            return
        gate = self.gate
        burst = self.burst
        if gate is None and burst is not None and self.tlog is None:  # the usual case, Link.flush's steps inlined
            data = b"".join(out) if len(out) > 1 else out[0]
            out.clear()
            self.out_len = 0
            destination = self.peer or self.default_remote
            if destination is None:  # nobody to talk to yet (a console link before its console)
                self.counters.tx_dropped += 1
                return
            burst.append((self, data, destination))
            self.counters.tx_datagrams += 1
            return
        if gate is not None and self.destination is not None:
            data = b"".join(self.out) if len(self.out) > 1 else self.out[0]
            self.out.clear()
            self.out_len = 0
            arrival = gate.send(self.index, len(data))
            if arrival is None:
                self.counters.tx_radio_dropped += 1
                return
            if arrival > gate.time_s:
                gate.hold(arrival, (self, data))
                return
            self.out.append(data)
        self.send_out()

    burst: list | None = None
    """The streamer's pending datagrams (``_Streamer.pending``): :meth:`transmit` queues there, and the streamer
    sends them back to back when its pass is done (``None``: sent at once)."""

    def transmit(self, data: bytes, destination: tuple[str, int]) -> None:
        """Queue the datagram on the streamer's burst (sent by ``_Streamer.send_pending``; counted as sent now, a
        failed send is recounted as dropped then), or send it at once without one. The socket's own ``sendto``:
        the streamer is one thread, so letting go of the GIL around the system call costs nothing here, and the
        call costs two thirds of ``udp.send_datagram``'s (its ctypes arguments; docs/benchmarks.md §13)."""
        burst = self.burst
        if burst is not None:
            burst.append((self, data, destination))
        else:
            self.sock.sendto(data, destination)

    def send_out(self) -> None:
        """Send what is queued (past the ground link), logging it to the tlog."""
        writer = self.tlog
        if writer is not None and self.out and self.destination is not None:
            if len(self.out) > 1:
                self.out[:] = [b"".join(self.out)]  # the datagram, joined once (the send below takes it as it is)
            writer.write(time.time(), self.tlog_bits, self.out[0])
        super().flush()

    def arrive(self, data: bytes) -> None:
        """A datagram the ground link held has arrived: out now."""
        self.out.append(data)
        self.out_len += len(data)
        self.send_out()


class _Streamer:
    """Runs in the child: the links, their schedule, the endpoints' telemetry builders."""

    def __init__(self, ctl: socket.socket, board: SnapshotBoard, start_unix_s: float):
        from imflysim.mavlink.endpoint import NodeEndpoint  # the builders live with the endpoint

        self._NodeEndpoint = NodeEndpoint
        self.ctl = ctl
        self.board = board
        self.start_unix_s = start_unix_s
        self.endpoints: dict[int, object] = {}
        self.handles: dict[int, _StatusHandle] = {}
        self.links: dict[int, object] = {}
        self.heap: list = []
        self._tie = itertools.count()
        self._snapshot = None
        self._version = -1.0
        self._nodes_meta: dict[int, SimpleNamespace] = {}
        self.tlogs: dict[int, tlog.TlogWriter] = {}
        """Node index → its tlog, while the runtime records."""
        self._tlog_flush_at = 0.0
        self.ground: GroundGate | None = None
        """What the nodes send, through the ground link (``None``: ideal)."""
        self._radio_tx: dict[int, mav.MAVLink] = {}
        """Per link, the ground radio's own MAVLink sender (SiK's ids and sequence)."""
        self._radio_status_at = 0.0
        self.pending: list[tuple[_LoggedLink, bytes, tuple[str, int]]] = []
        """Datagrams the links queued (``_LoggedLink.transmit``), sent back to back by :meth:`send_pending`:
        a ground station's reader woken once per burst instead of once per datagram (docs/benchmarks.md §13)."""

    def send_pending(self) -> None:
        """Send the queued datagrams, each link's in the order it queued them (a failed send: dropped)."""
        pending = self.pending
        if not pending:
            return
        for link, data, destination in pending:
            try:
                link.sock.sendto(data, destination)
            except OSError:  # EAGAIN/ENOBUFS (slow reader), ECONNREFUSED (nobody there), …: as Link.flush counts
                link.counters.tx_datagrams -= 1
                link.counters.tx_dropped += 1
        pending.clear()

    # what NodeEndpoint's telemetry asks of its service
    def snapshot(self):
        return self._snapshot

    def _refresh_snapshot(self) -> None:
        from imflysim.sim.snapshot import Snapshot

        if self.board.version() == self._version:
            return
        got = self.board.read()
        if got is None:
            return
        version, frame, time_s, rows, origin = got
        n = len(rows)
        nodes = tuple(
            self._nodes_meta.get(i, SimpleNamespace(node_id="", vehicle_type="", control_names=())) for i in range(n)
        )
        k = len(STATE_FIELDS)
        if self.ground is not None:
            self.ground.tick(time_s)  # (its levels: the coordinator's state, posted by the I/O thread)
        self._snapshot = Snapshot(
            frame,
            time_s,
            nodes,
            rows[:, :k],
            np.zeros(n, dtype=np.int8),
            {},
            origin,
            sensor_table=rows[:, k:] if rows.shape[1] > k else None,
        )
        self._version = version

    # control messages
    def handle(self, message, fds: list[int]) -> bool:
        match message:
            case Received(datagrams):
                for lid, wall_s, data in datagrams:
                    link = self.links.get(lid)
                    if link is not None and link.tlog is not None:
                        link.tlog.write(wall_s, link.tlog_bits, data)
                return True
            case TlogControl(directory, node_ids):
                self._set_tlogs(directory, node_ids)
                return True
        kind = message[0]
        if kind == "send":
            for lid, data in message[1]:
                link = self.links.get(lid)
                if link is not None:
                    self._send_now(link, data)
            self.send_pending()
        elif kind == "status_rows":
            _, rows, lo, time_s, indices = message
            for index in indices:
                h = self.handles.get(index)
                if h is not None:
                    h.update(rows, index - lo, time_s)
                    ep = self.endpoints.get(index)
                    if ep is not None:
                        ep.invalidate(changed=False)
        elif kind == "configure":
            self._configure(message[1])
        elif kind == "ground_state":
            if self.ground is not None and message[1].first_node + len(message[1]) <= len(self.ground.link.nodes):
                self.ground.follow_part(message[1])
        elif kind == "radios":
            if self.ground is not None:
                self.ground.mirror(message[1])
        elif kind == "ground":
            self.ground = GroundGate(message[1], Direction.DOWN) if message[1] is not None else None
            self._radio_tx = {}
            for link in self.links.values():
                link.gate = self.ground
            self._version = -1.0  # the new gate hears the current positions
        elif kind == "add":
            self._add(message[1], message[2], fds)
        elif kind == "remove":
            self.send_pending()  # what the links queued leaves before their sockets close
            for lid in message[1]:
                link = self.links.pop(lid, None)
                if link is not None:
                    link.sock.close()
                    link.due.clear()
                index = link_index(lid)
                if not any(link_id(index, kind) in self.links for kind in LINK_KINDS):
                    self.endpoints.pop(index, None)  # gone: a node that comes back at this index is new
                    self.handles.pop(index, None)
        elif kind == "nodes":
            self._nodes_meta.update(message[1])
            self.start_unix_s = message[2]
            for index, meta in message[1].items():
                ep = self.endpoints.get(index)
                if ep is not None:
                    ep.bind(meta, self.handles[index])
            self._version = -1.0
        elif kind == "board":
            self.board.close()
            self.board = SnapshotBoard(message[2], self.board.width, name=message[1])
            self._version = -1.0
        elif kind == "close":
            return False
        return True

    def _set_tlogs(self, directory: str | None, node_ids: dict[int, str]) -> None:
        self.close_tlogs()
        if directory is not None:
            for index, node_id in node_ids.items():
                try:
                    self.tlogs[index] = tlog.TlogWriter(os.path.join(directory, f"{node_id}.tlog"))
                except OSError as exc:
                    log.warning("tlog for %s: %s", node_id, exc)
        for lid, link in self.links.items():
            link.tlog = self.tlogs.get(link_index(lid))
        self._tlog_flush_at = time.monotonic() + tlog.FLUSH_S

    def close_tlogs(self) -> None:
        for link in self.links.values():
            link.tlog = None
        for writer in self.tlogs.values():
            try:
                writer.close()
            except OSError as exc:
                log.warning("tlog %s: %s", writer.path, exc)
        self.tlogs = {}

    def flush_tlogs(self) -> None:
        for writer in self.tlogs.values():
            try:
                writer.flush()
            except OSError as exc:  # a full disk: the telemetry goes on
                log.warning("tlog %s: %s", writer.path, exc)

    def _add(self, setups: list[LinkSetup], meta: dict[int, SimpleNamespace], fds: list[int]) -> None:
        self._nodes_meta.update(meta)
        pending: dict[int, list] = {}
        for setup, fd in zip(setups, fds):
            sock = socket.socket(fileno=fd)
            link = _LoggedLink(setup.kind, setup.system_id, sock, 0, setup.destination, {}, stream_before_peer=True)
            link.link_id = setup.link_id
            link.tlog_bits = tlog.LINK_BITS[setup.kind]
            link.tlog = self.tlogs.get(setup.index)
            link.gate, link.index = self.ground, setup.index
            link.burst = self.pending
            self.links[setup.link_id] = link
            pending.setdefault(setup.index, []).append((setup, link))
        for index, pairs in pending.items():
            ep = self.endpoints.get(index)
            handle = self.handles.setdefault(index, _StatusHandle())
            if ep is None:
                # a node's links come in one message (setups are sent in chunks of whole nodes, in
                # LINK_KINDS order); the endpoint here only builds messages, its tuple of links is not used
                links = tuple(link for _, link in sorted(pairs, key=lambda p: _KIND_SLOT[p[0].kind]))
                ep = self._NodeEndpoint(self, index, pairs[0][0].system_id, self._nodes_meta[index], handle, links)
                self.endpoints[index] = ep
            for setup, link in pairs:
                link.owner = ep
                self._configure(setup)

    def _configure(self, setup: LinkSetup) -> None:
        """New stream settings: unchanged streams keep their timing; a link's first
        streams start spread over their interval by its phase, later changes at once."""
        link = self.links.get(setup.link_id)
        if link is None:
            return
        link.default_remote = setup.destination
        link.peer = None
        configure_outgoing(link.tx.signing, setup.signing_key, _KIND_SLOT[setup.kind], setup.signing_timestamp)
        now = time.monotonic()
        first = not link.configured
        link.configured = True
        old, link.intervals_s = link.intervals_s, dict(setup.intervals_s)
        due = {}
        for name, iv in link.intervals_s.items():
            previous = link.due.get(name)
            if previous is not None and old.get(name) == iv:
                due[name] = previous
            else:
                due[name] = now + setup.phase * iv if first else now
        link.due = due
        self._schedule(link)

    def _schedule(self, link) -> None:
        if link.due:
            link.next_due = min(link.due.values())
            heapq.heappush(self.heap, (link.next_due, next(self._tie), link))

    def _send_now(self, link, data: bytes) -> None:
        tx = link.tx

        def next_seq() -> int:
            seq = tx.seq
            tx.seq = (seq + 1) % 256
            return seq

        link.flush()  # whatever the link had queued goes first
        if tx.signing.sign_outgoing:
            keep_up(tx.signing)
        link.out.append(restamp(data, next_seq, tx.signing))
        link.out_len += len(link.out[-1])
        link.flush()

    def fire(self, now: float) -> None:
        heap = self.heap
        horizon = now + COALESCE_S
        while heap and heap[0][0] <= now:
            t, _, link = heapq.heappop(heap)
            if t != link.next_due or not link.due or link.link_id not in self.links:
                continue
            if link.owner.handle.status() is None:  # no status yet: try again shortly
                link.next_due = now + ROUND_S
                heapq.heappush(heap, (link.next_due, next(self._tie), link))
                continue
            due = link.due
            names = [name for name, d in due.items() if d <= horizon]
            if names:
                if link.tx.signing.sign_outgoing:
                    keep_up(link.tx.signing)
                try:
                    link.owner.stream(link, names)
                except Exception as exc:  # a builder bug must not stop the other streams
                    log.warning("telemetry failed: %s: %s", type(exc).__name__, exc)
                link.flush()
                intervals = link.intervals_s
                mult = link.rate_mult
                for name in names:
                    iv = intervals[name] if mult == 1.0 or name == "HEARTBEAT" else intervals[name] / mult
                    nxt = due[name] + iv
                    due[name] = nxt if nxt > now else now + iv
            link.next_due = min(due.values())
            heapq.heappush(heap, (link.next_due, next(self._tie), link))
        self.send_pending()

    def report(self, cpu_s: float) -> None:
        """Send counters and CPU time, in chunks that fit a control message. Never waits:
        a report the parent has no room for is dropped (the next one supersedes it), so the
        streamer keeps reading what the parent sends whatever the parent is doing."""
        items = [
            (lid, (c.tx_messages, c.tx_datagrams, c.tx_dropped, c.tx_radio_dropped))
            for lid, c in ((lid, link.counters) for lid, link in self.links.items())
        ]
        for start in range(0, max(len(items), 1), REPORT_LINKS_PER_MESSAGE):
            message = ("report", dict(items[start : start + REPORT_LINKS_PER_MESSAGE]), cpu_s)
            if not send_message(self.ctl, pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)):
                return
        if self.ground is not None:
            for radios in self.ground.reports():  # the node radios' queues, the ground radios' receive errors
                if not send_message(self.ctl, pickle.dumps(("radios", radios), protocol=pickle.HIGHEST_PROTOCOL)):
                    return
            rows = self.ground.rows()
            parts = max(1, -(-len(rows) // GROUND_ROWS_PER_MESSAGE))
            for part in range(parts):
                chunk = rows[part * GROUND_ROWS_PER_MESSAGE : (part + 1) * GROUND_ROWS_PER_MESSAGE]
                message = ("ground_rows", part, parts, chunk)
                if not send_message(self.ctl, pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)):
                    return

    def ground_tick(self, now: float) -> None:
        """What the ground link held and has now arrived goes out; every RADIO_STATUS_S the ground
        radios' RADIO_STATUS (on the GCS link, and the console link once a console talks to it)."""
        gate = self.ground
        if gate is None:
            return
        for link, data in gate.release():
            if link.link_id in self.links:
                link.arrive(data)
        self.send_pending()
        if now < self._radio_status_at:
            return
        self._radio_status_at = now + RADIO_STATUS_S
        mults: dict[int, float] = {}
        for link in self.links.values():  # the node's radio to its autopilot: PX4 paces its streams by it
            if not 0 <= link.index < len(gate.link.nodes):
                continue
            if link.index not in mults:
                txbuf = gate.link.radio_status(link.index, RadioSide.AIR, gate.time_s).txbuf
                mults[link.index] = px4_rate_mult(link.rate_mult, txbuf)
            link.rate_mult = mults[link.index]
        for lid, link in self.links.items():
            if link.kind is LinkKind.OFFBOARD or link.destination is None or not link.configured:
                continue
            tx = self._radio_tx.get(lid)
            if tx is None:
                tx = self._radio_tx[lid] = mav.MAVLink(None, srcSystem=SIK_SYSTEM_ID, srcComponent=SIK_COMPONENT_ID)
            try:
                data = encode(radio_status_message(gate, link.index), tx)
                tx.seq = (tx.seq + 1) % 256
                send_datagram(link.sock, data, link.destination)  # the ground radio's serial port: not over the air
            except Exception as exc:  # noqa: BLE001 - one link's failure must not stop the others
                log.debug("RADIO_STATUS on link %d: %s", lid, exc)

    def run(self) -> None:
        t_cpu0 = time.process_time()
        last_fire = 0.0
        next_report = time.monotonic() + REPORT_S
        ctl = self.ctl
        while True:
            now = time.monotonic()
            wait = 0.1
            if self.heap:
                wait = min(wait, max(self.heap[0][0], last_fire + ROUND_S) - now)
            wait = min(wait, next_report - now)
            if self.tlogs:
                wait = min(wait, self._tlog_flush_at - now)
            readable, _, _ = select.select([ctl], [], [], max(wait, 0.0))
            if readable:
                ctl.setblocking(False)
                try:
                    while True:
                        try:
                            message, fds = _recv(ctl)
                        except (BlockingIOError, InterruptedError):
                            break
                        if not self.handle(message, fds):
                            return
                except EOFError:
                    return
                finally:
                    ctl.setblocking(True)
            now = time.monotonic()
            if now >= last_fire + ROUND_S and self.heap and self.heap[0][0] <= now:
                last_fire = now
                self._refresh_snapshot()
                self.fire(now)
            if self.ground is not None:
                self._refresh_snapshot()
                self.ground_tick(now)
            self.send_pending()  # (each step above sends its own; nothing queued waits for the next select)
            if self.tlogs and now >= self._tlog_flush_at:
                self._tlog_flush_at = now + tlog.FLUSH_S
                self.flush_tlogs()
            if now >= next_report:
                next_report = now + REPORT_S
                try:
                    self.report(time.process_time() - t_cpu0)
                except OSError:
                    return


def _child_main(ctl: socket.socket, board_name: str, rows: int, width: int, start_unix_s: float) -> None:
    children.ignore_stop_signals()  # the server closes us (and we end when the control channel closes)
    # the simulation comes first: where the two compete for a core, telemetry waits
    # (PX4 too runs its MAVLink streams below its controllers)
    try:
        os.nice(STREAMER_NICE)
    except OSError:  # pragma: no cover - not allowed here
        pass
    board = SnapshotBoard(rows, width, name=board_name)
    streamer = _Streamer(ctl, board, start_unix_s)
    _send(ctl, ("ready",))
    try:
        streamer.run()
    finally:
        streamer.close_tlogs()  # what is buffered reaches the files, also when the server was killed
        for link in streamer.links.values():
            link.sock.close()
        streamer.board.close()
        ctl.close()
