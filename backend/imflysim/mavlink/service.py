"""The MAVLink service: every node's endpoint, served by one I/O thread, on its shard's side.

:class:`MavlinkService` binds three UDP sockets per node (PX4 SITL's GCS and offboard
ports and the built-in console's, ``imflysim.ports``; each link latches onto its first
client, ``link.py``) and runs a single I/O thread that multiplexes all of them with
``selectors`` — 100 to 500 nodes are 300 to 1,500 non-blocking sockets. The thread

- reads whatever arrived, parses it (malformed bytes are counted per link and
  dropped) and hands each message to its node's microservices. They hold no autopilot:
  they send it commands (``autopilot/commands.py``) through the shard boundary
  (:meth:`MavlinkService.submit` → ``Simulation.submit``) and answer (COMMAND_ACK,
  PARAM_VALUE, MISSION_ACK, …) when the result comes back, on this thread; what they
  read (mode, home, mission, parameter count, …) is the latest snapshot's status table;
- hands the periodic telemetry to the streamer process (``streamer.py``): it publishes
  each new snapshot to shared memory, sends each node's autopilot status when it
  changed in a snapshot (and every ``STATUS_REFRESH_S``), and each link's stream
  settings; every datagram the endpoints answer with goes out through the streamer too,
  which re-stamps the sequence numbers, so a link has one sender. Rates are
  **wall-clock** Hz (a display needs no more messages when the simulation runs ×10);
  timestamps inside the messages are **simulated** time;
- paces parameter lists, times out mission uploads, and forwards the autopilots'
  events, which arrive with every snapshot (every :data:`EVENTS_EVERY` ticks).

The service lives with the shard it serves (ARCHITECTURE.md: a node's endpoint binds
on its shard's host): it is given the simulation — anything with ``nodes``,
``latest``, ``submit`` and ``add_listener``/``remove_listener`` — and in a worker
process that is the worker's own shard host. It never waits for the simulation: a
command's answer arrives when the shard has applied it (at the next snapshot
boundary), and the client's own timeout and retry cover a late one. A client that is
slow, silent or gone costs at most a dropped datagram.

With the ground link modelled (``mavlink/ground.py``), every datagram a ground station
sends a node passes this thread's :class:`~imflysim.mavlink.ground.GroundGate` before it is
parsed (dropped, or held until its simulated arrival), and the streamer passes what the
node sends through its own; a ground station's HEARTBEAT that gets through tells the
autopilot (``GcsHeartbeat``: PX4's data-link-loss failsafe counts from it).

While the runtime records, :meth:`MavlinkService.start_tlogs` has the streamer log every
node's traffic (the I/O thread forwards what it receives; the streamer sees what is sent),
and :meth:`MavlinkService.observe` reports chosen received messages (commands) to the
recorder as they are handled.

After a simulation reset the nodes change: :meth:`MavlinkService.rebind` swaps the new
simulation in (sockets, peers and stream settings stay; new nodes get new sockets,
removed ones are closed). :meth:`MavlinkService.for_runner` does this by itself for a
``SimRunner``.
"""

from __future__ import annotations

import collections
import errno
import logging
import math
import selectors
import socket
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.commands import GcsHeartbeat
from imflysim.autopilot.interface import AutopilotStatus
from imflysim.datalink.ground import Direction
from imflysim.errors import IMFlySimError
from imflysim.mavlink import missions, params, px4, tunnel
from imflysim.mavlink.endpoint import NodeEndpoint
from imflysim.mavlink.ground import GroundGate, GroundSetup
from imflysim.mavlink.link import CONSOLE_RELATCH_S, Link, LinkKind
from imflysim.mavlink.signing import node_keys
from imflysim.mavlink.streamer import STATUS_REFRESH_S, TX_COUNTERS, LinkSetup, StreamerClient, link_id
from imflysim.mavlink.udp import receive_datagram
from imflysim.physics.fdm import STATE_FIELDS
from imflysim.ports import DEFAULT_HOST, MavlinkPorts, node_ports
from imflysim.sim.companion import READ_LIMIT
from imflysim.sim.snapshot import SENSOR_FIELDS

log = logging.getLogger(__name__)

TICK_S = 0.02
"""The I/O thread's periodic work runs on one tick, so each wake-up (a GIL hand-off from
the simulation thread) does all of it: new snapshot to the streamer (telemetry is then
at most this much older than the newest snapshot), changed statuses, and every
:data:`EVENTS_EVERY` / :data:`REFRESH_EVERY` ticks the autopilots' events and a slice of
the periodic status refresh."""
EVENTS_EVERY = 2
"""Events (MISSION_ITEM_REACHED, STATUSTEXT, …) are forwarded every 40 ms."""
REFRESH_SLICES = 5
REFRESH_EVERY = max(1, round(STATUS_REFRESH_S / REFRESH_SLICES / TICK_S))
"""A fifth of the nodes' statuses every 100 ms: each node's every STATUS_REFRESH_S."""
PUMP_S = 0.01
MAX_WAIT_S = 0.1
RX_BURST = 64
"""Datagrams read from one socket per wake-up before the others get their turn."""
GOLDEN = 0.6180339887498949
GCS_HEARD_EVERY_S = 0.5
"""A ground station's HEARTBEATs reach a node's autopilot at most this often (they come at 1 Hz per link)."""
PEER_TIMEOUT_S = 5.0
QUEUE_REPORT_S = 0.1
"""Simulated seconds between reports of the ground radios' queues to the streamer (its RADIO_STATUS ``txbuf``):
shorter than a full SiK buffer takes to drain (1850 bytes at 64 kbps: 0.23 s), or the streamer's copy has
emptied by the time it reports (at 0.5 s a loaded run read the buffer free under a burst that filled it)."""
"""A client counts as connected to a link while it has sent something within this long
(QGroundControl and MAVSDK send HEARTBEAT at 1 Hz)."""
STATUS_CHANGE_COLUMNS = (
    "mode",
    "armed",
    "landed",
    "phase",
    "item_phase",
    "alive",
    "direct",
    "battery_level",
    "home",
    "local_origin",
    "mission_count",
    "mission_current",
    "mission_state",
    "mission_infeasible",
)
"""Status table columns whose change sends the node's status to the streamer at once (the
battery readings and the arming checks follow within STATUS_REFRESH_S)."""


class MavlinkPortError(IMFlySimError):
    """A MAVLink port could not be bound (in use, or not allowed)."""


def _bind(host: str, port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        why = "already in use" if exc.errno == errno.EADDRINUSE else exc.strerror or str(exc)
        raise MavlinkPortError(f"MAVLink UDP port {host}:{port} cannot be bound: {why}") from exc
    return sock


class SnapshotStatus:
    """Where a node's endpoint reads its autopilot status: the service's current snapshot."""

    def __init__(self, service: MavlinkService, index: int):
        self.service, self.index = service, index

    def status(self) -> AutopilotStatus | None:
        return self.service.status_of(self.index)


class MavlinkService:
    """PX4-compatible MAVLink endpoints for the nodes of a simulation (see module docstring)."""

    def __init__(
        self,
        simulation,
        host: str = DEFAULT_HOST,
        port_offset: int = 0,
        remote_host: str = "127.0.0.1",
        start_unix_s: float = 0.0,
        gcs_rates_hz: dict[str, float] | None = None,
        offboard_rates_hz: dict[str, float] | None = None,
        console_rates_hz: dict[str, float] | None = None,
        signing_keys: Sequence[bytes | None] | None = None,
        ground: GroundSetup | None = None,
    ):
        self._signing_keys = self._keys(signing_keys, len(simulation.nodes))
        self._ground_setup = ground
        self._ground: GroundGate | None = GroundGate(ground, Direction.UP) if ground is not None else None
        """What ground stations send the nodes, through the ground link (``None``: ideal)."""
        self._ground_snapshot = None
        self._queues_due_s = -math.inf
        """When the UP gate's radio queues next go to the streamer (simulated time)."""
        self._gcs_heard_s: dict[int, float] = {}
        """Per node, when (monotonic) a ground station's HEARTBEAT last went to its autopilot."""
        self.host = host
        self.port_offset = port_offset
        self.remote_host = remote_host
        self.start_unix_s = start_unix_s
        self._simulation = simulation
        self.gcs_rates_hz = dict(px4.NORMAL_RATES_HZ if gcs_rates_hz is None else gcs_rates_hz)
        self.offboard_rates_hz = dict(px4.ONBOARD_RATES_HZ if offboard_rates_hz is None else offboard_rates_hz)
        self.console_rates_hz = dict(px4.CONSOLE_RATES_HZ if console_rates_hz is None else console_rates_hz)
        self._nodes = list(simulation.nodes)
        self.node_ids: list[str] = [n.node_id for n in self._nodes]
        """Every node's id, by index (a companion's TUNNEL to a system id: ``tunnel.py``)."""
        self._node_index = {node_id: i for i, node_id in enumerate(self.node_ids)}
        self._board = getattr(simulation, "companion", None)
        """The simulation's companion inboxes (``sim/companion.py``): what TUNNEL subscribers get; ``None``: none."""
        self._board_version = -1
        self._tunnel_tx = mav.MAVLink(None)
        """Encodes delivered TUNNELs with their senders' ids (``tunnel.py``)."""
        self.endpoints: list[NodeEndpoint | None] = []
        self._streamer: StreamerClient | None = None
        self._dirty_status: set[int] = set()
        self._published = None
        self._pumping: set[Link] = set()
        self._own_ports: set[int] = set()
        self._own_hosts = {host, "127.0.0.1"} if host not in ("0.0.0.0", "") else {"127.0.0.1", host}
        self._lock = threading.Lock()
        self._commands: list[Callable[[], None]] = []
        self._selector: selectors.BaseSelector | None = None
        self._wake_r = self._wake_w = None
        self._thread: threading.Thread | None = None
        self._stop = False
        self._snapshot = None
        self._statuses: dict[int, AutopilotStatus | None] = {}
        """Per node, its status in :attr:`_snapshot` (built on first use)."""
        self._pushed_table = None
        """The status table the streamer last heard the changes of."""
        self._events: collections.deque = collections.deque()
        """Every snapshot's events, appended by the simulation's thread, forwarded by this one."""
        self._tlogging = False
        """Received datagrams go to the streamer for the tlogs (:meth:`start_tlogs`)."""
        self._observed: frozenset[str] = frozenset()
        self._observer: Callable[[int, LinkKind, tuple[str, int], object], None] | None = None
        self.cpu_s = 0.0
        """CPU seconds the I/O thread has used (``time.thread_time``), for benchmarks."""
        self.loops = 0
        self.handler_errors = 0

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> MavlinkService:
        """Bind every node's ports and start the I/O thread. Raises :class:`MavlinkPortError`."""
        if self._thread is not None:
            raise RuntimeError("MavlinkService already started")
        self._selector = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._selector.register(self._wake_r, selectors.EVENT_READ, None)
        try:
            served = self._served(self._simulation)
            for i, n in enumerate(self._nodes):
                # a node without an autopilot has no MAVLink endpoint
                self.endpoints.append(self._make_endpoint(i, n, self._signing_keys[i]) if served[i] else None)
            self._streamer = StreamerClient(len(self._nodes), len(STATE_FIELDS) + len(SENSOR_FIELDS), self.start_unix_s)
        except Exception:
            self._close_sockets()
            raise
        self._selector.register(self._streamer, selectors.EVENT_READ, "streamer")
        self._streamer.set_ground(self._ground_setup)
        self._register([ep for ep in self.endpoints if ep is not None])
        self._simulation.add_listener(self._on_snapshot)
        self._thread = threading.Thread(target=self._run, name="imflysim-mavlink", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the I/O thread and close every socket (the ports are free afterwards)."""
        self._simulation.remove_listener(self._on_snapshot)
        if self._thread is not None:
            self._stop = True
            self._wake()
            self._thread.join(timeout=5)
            self._thread = None
        if self._streamer is not None:
            self._streamer.close()  # it closes its copies of the sockets first
            self._streamer = None
        self._close_sockets()

    def __enter__(self) -> MavlinkService:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @staticmethod
    def _served(simulation) -> list[bool]:
        """Per node, whether it gets an endpoint (it has an autopilot)."""
        table = simulation.latest.autopilot
        # nodes whose shard's host binds their endpoints itself (``Simulation.endpoints_elsewhere``; a simulation
        # double without the attribute has none there)
        elsewhere = getattr(simulation, "endpoints_elsewhere", frozenset())
        return [
            table is not None and table.has_autopilot(i) and i not in elsewhere for i in range(len(simulation.nodes))
        ]

    def rebind(
        self,
        simulation,
        start_unix_s: float | None = None,
        signing_keys: Sequence[bytes | None] | None = None,
        ground: GroundSetup | None = None,
    ) -> None:
        """Serve a new simulation's nodes (after a reset). Ports of nodes that stay keep their
        sockets, peers and stream settings; new ports are bound here, so a port error
        raises in the caller; the switch itself happens on the I/O thread. ``signing_keys``
        (per node, ``None``: no signing) are the configuration's; a node whose configured key
        is unchanged keeps signing as it did (a key SETUP_SIGNING gave it stays)."""
        nodes = list(simulation.nodes)
        served = self._served(simulation)
        keys = self._keys(signing_keys, len(nodes))
        old = list(self.endpoints)
        fresh: dict[int, NodeEndpoint] = {}
        try:
            for i, ok in enumerate(served):
                if ok and (i >= len(old) or old[i] is None):
                    fresh[i] = self._make_endpoint(i, nodes[i], keys[i])
        except Exception:
            for ep in fresh.values():
                for link in ep.links:
                    link.sock.close()
            raise

        gate = GroundGate(ground, Direction.UP) if ground is not None else None

        def apply() -> None:
            self._simulation.remove_listener(self._on_snapshot)
            self._simulation = simulation
            self._ground_setup, self._ground, self._ground_snapshot = ground, gate, None
            self._queues_due_s = -math.inf
            self._gcs_heard_s = {}
            if self._streamer is not None:
                self._streamer.set_ground(ground)
            self._nodes = nodes
            self.node_ids = [n.node_id for n in nodes]
            self._node_index = {node_id: i for i, node_id in enumerate(self.node_ids)}
            self._board, self._board_version = getattr(simulation, "companion", None), -1
            self._events.clear()
            self._snapshot = None
            self._statuses = {}
            self._pushed_table = None
            if start_unix_s is not None:
                self.start_unix_s = start_unix_s
            eps: list[NodeEndpoint | None] = []
            kept: dict[int, object] = {}
            added: list[NodeEndpoint] = []
            for i in range(max(len(old), len(nodes))):
                ep = self.endpoints[i] if i < len(self.endpoints) else None
                ok = served[i] if i < len(served) else False
                if not ok:
                    if ep is not None:
                        for link in ep.links:
                            self._unregister(link)
                    if i < len(nodes):
                        eps.append(None)
                elif ep is not None:
                    ep.bind(nodes[i], SnapshotStatus(self, i))
                    ep.configure_signing(keys[i])
                    kept[i] = nodes[i]
                    eps.append(ep)
                else:
                    added.append(fresh[i])
                    eps.append(fresh[i])
            self.endpoints = eps
            self._signing_keys = keys
            if self._streamer is not None:
                self._streamer.set_nodes(kept, self.start_unix_s)
                self._dirty_status.update(kept)
            self._register(added)
            if self._thread is not None:
                simulation.add_listener(self._on_snapshot)

        if self._thread is None:
            apply()
        else:
            self._post(apply)

    @classmethod
    def for_runner(
        cls, runner, host: str = DEFAULT_HOST, port_offset: int = 0, signing_defaults=None, **kw
    ) -> MavlinkService:
        """A started service on a ``SimRunner``'s simulation that follows its resets. Each node's
        signing key comes from the scenario's ``mavlink_signing`` section and ``signing_defaults``
        (the settings' keys, a ``MavlinkSigning``), as ``signing.node_keys`` picks it."""
        sim = runner.simulation
        service = cls(
            sim,
            host=host,
            port_offset=port_offset,
            start_unix_s=runner.scenario.start_time.timestamp(),
            signing_keys=node_keys(sim.nodes, runner.scenario.mavlink_signing, signing_defaults),
            ground=GroundSetup.of(runner.scenario),
            **kw,
        ).start()
        bound = {"sim": sim}

        def follow(_snapshot) -> None:
            current = runner.simulation
            if current is not bound["sim"]:
                bound["sim"] = current
                keys = node_keys(current.nodes, runner.scenario.mavlink_signing, signing_defaults)
                service.rebind(current, runner.scenario.start_time.timestamp(), keys, GroundSetup.of(runner.scenario))

        runner.add_listener(follow)
        return service

    # -- recording -------------------------------------------------------------------------
    def start_tlogs(self, directory, node_ids: dict[int, str]) -> None:
        """Log every node's MAVLink traffic, sent and received, to ``directory/<node id>.tlog`` (any thread)."""

        def apply() -> None:
            if self._streamer is not None:
                self._streamer.start_tlogs(str(directory), node_ids)
                self._tlogging = True

        self._post(apply)

    def stop_tlogs(self) -> None:
        """Close the tlogs (any thread); traffic after this is not logged."""

        def apply() -> None:
            self._tlogging = False
            if self._streamer is not None:
                self._streamer.stop_tlogs()

        self._post(apply)

    def observe(
        self, message_names: frozenset[str], observer: Callable[[int, LinkKind, tuple[str, int], object], None] | None
    ) -> None:
        """Call ``observer(node index, link kind, sender address, message)`` on the I/O thread for every
        received message named in ``message_names`` (before it is handled; keep it cheap). ``None`` stops."""
        self._observed, self._observer = frozenset(message_names), observer

    # -- introspection -------------------------------------------------------------------
    def ports(self, index: int) -> MavlinkPorts:
        return node_ports(index, self.port_offset)

    def has_endpoint(self, index: int) -> bool:
        """Whether node ``index`` has a MAVLink endpoint (nodes without an autopilot have none)."""
        endpoints = self.endpoints
        return 0 <= index < len(endpoints) and endpoints[index] is not None

    def stats(self) -> dict:
        """Per-node, per-link counters (received, malformed, sent, dropped, …)."""
        out = {}
        for ep in list(self.endpoints):
            if ep is None:
                continue
            out[ep.index] = {link.kind: {**self._counters(link), "peer": link.peer} for link in ep.links}
            out[ep.index]["node"] = dict(ep.counters)
        return out

    def _counters(self, link: Link) -> dict:
        """A link's counters: received here, sent by the streamer (which sends everything)."""
        counts = link.counters.as_dict()
        sent = self._streamer.counters.get(link.link_id) if self._streamer is not None else None
        counts.update(zip(TX_COUNTERS, sent or (0,) * len(TX_COUNTERS)))
        return counts

    def ground_radio_status(self, node_id: str) -> dict[str, dict] | None:
        """Both radios' RADIO_STATUS of a node's ground link as the datagrams' gates hold them (the ground
        radio's queue is this thread's, the node radio's the streamer's, mirrored): what ground stations
        and the autopilot are told. ``None`` when the ground link is not modelled or the node has none."""
        gate = self._ground
        if gate is None or node_id not in gate.link.index:
            return None
        return gate.radio_status(gate.link.index[node_id])

    def ground_link_rows(self, node_id: str | None = None, camp: str | None = None) -> list[dict]:
        """The ground link's datagram figures as ``GET /api/datalink/links`` rows: station → node from this
        thread's gate, node → station as the streamer last reported (any thread; empty when ideal)."""
        gate = self._ground
        if gate is None:
            return []
        for _ in range(3):  # the I/O thread may add a link while we read (a node paired with another station)
            try:
                up = gate.rows()
                break
            except RuntimeError:
                continue
        else:
            up = []
        rows = up + (list(self._streamer.ground_rows) if self._streamer is not None else [])
        if node_id is not None:
            rows = [r for r in rows if node_id in (r["src"], r["dst"])]
        if camp is not None:
            link = gate.link
            mine = {link.node_ids[k] for k, n in enumerate(link.nodes) if link.camps[n.camp] == camp}
            rows = [r for r in rows if r["src"] in mine or r["dst"] in mine]
        return rows

    @property
    def ground_modelled(self) -> bool:
        return self._ground is not None

    @property
    def streamer_pid(self) -> int:
        """The telemetry streamer process's id (0: not started), for benchmarks that read its CPU time."""
        return self._streamer.process.pid or 0 if self._streamer is not None else 0

    @property
    def streamer_cpu_s(self) -> float:
        """CPU seconds the telemetry streamer process has used (as it last reported)."""
        return self._streamer.cpu_s if self._streamer is not None else 0.0

    def link_status(self, index: int, now: float | None = None) -> dict:
        """Whether node ``index`` has an endpoint with bound sockets, and whether a GCS /
        offboard / console client has talked to it within :data:`PEER_TIMEOUT_S`.

        ``{"endpoint": bool, "gcs_peer": bool, "offboard_peer": bool, "console_peer": bool,
        "last_rx_age_s": float | None}`` (age of the newest datagram from any client).
        Read-only and safe from any thread: it reads attributes the I/O thread assigns
        whole (the endpoint list, each link's socket and ``last_rx_s``), takes no lock,
        never blocks and never touches a socket beyond ``fileno()``.
        """
        eps = self.endpoints  # one reference: rebind() swaps the list whole, on the I/O thread
        ep = eps[index] if 0 <= index < len(eps) else None
        return self._link_status(ep, time.monotonic() if now is None else now)

    def link_statuses(self) -> list[dict]:
        """:meth:`link_status` for every node, in node-index order (one clock read)."""
        now = time.monotonic()
        return [self._link_status(ep, now) for ep in self.endpoints]

    def _link_status(self, ep: NodeEndpoint | None, now: float) -> dict:
        out = {"endpoint": True, **{f"{kind}_peer": False for kind in LinkKind}, "last_rx_age_s": None}
        if ep is None or self._thread is None:
            out["endpoint"] = False
            return out
        for link in ep.links:
            if link.sock.fileno() < 0:  # closed
                out["endpoint"] = False
            t = link.last_rx_s
            if t is None:
                continue
            age = max(0.0, now - t)
            if age <= PEER_TIMEOUT_S:
                out[f"{link.kind}_peer"] = True
            if out["last_rx_age_s"] is None or age < out["last_rx_age_s"]:
                out["last_rx_age_s"] = age
        return out

    def totals(self) -> dict:
        total: dict[str, int] = {}
        for ep in list(self.endpoints):
            for link in ep.links if ep is not None else ():
                for k, v in self._counters(link).items():
                    total[k] = total.get(k, 0) + v
        return total

    def signing(self, index: int) -> bool:
        """Whether node ``index`` signs (and refuses unsigned commands) now."""
        eps = self.endpoints
        ep = eps[index] if 0 <= index < len(eps) else None
        return ep is not None and ep.signing.active

    def status_changed(self, index: int) -> None:
        """Node ``index``'s autopilot status may have changed: the streamer gets it anew."""
        self._dirty_status.add(index)

    def snapshot(self):
        return self._snapshot

    def status_of(self, index: int) -> AutopilotStatus | None:
        """Node ``index``'s autopilot status in the current snapshot (``None``: none yet, or no autopilot)."""
        if index in self._statuses:
            return self._statuses[index]
        table = self._table()
        status = table.status(index, self._snapshot.time_s) if table is not None and index < len(table.mode) else None
        self._statuses[index] = status
        return status

    def _table(self):
        snap = self._snapshot
        return snap.autopilot if snap is not None else None

    def param_count(self, index: int) -> int:
        table = self._table()
        return int(table.param_count[index]) if table is not None and index < len(table.mode) else 0

    def mission_version(self, index: int) -> int:
        """The version of node ``index``'s stored mission in the current snapshot (−1: unknown)."""
        table = self._table()
        return int(table.mission_version[index]) if table is not None and index < len(table.mode) else -1

    def submit(self, index: int, command, on_result: Callable[[object], None] | None = None) -> None:
        """Send node ``index`` ``command`` through the shard boundary; ``on_result(result)`` runs on
        this service's I/O thread once the shard has applied it."""
        if on_result is None:
            self._simulation.submit(index, command)
            return
        self._simulation.submit(index, command, lambda result: self._post(lambda: on_result(result)))

    def _on_snapshot(self, snapshot) -> None:
        """The simulation made a snapshot (its thread): keep its events for the I/O thread."""
        if snapshot.events:
            self._events.append(snapshot.events)

    def log_handler_error(self, ep: NodeEndpoint, msg, exc: Exception) -> None:
        self.handler_errors += 1
        log.warning("node %d: %s handler failed: %s: %s", ep.index, msg.get_type(), type(exc).__name__, exc)

    # -- used by the microservices (I/O thread) -------------------------------------------
    def wants_tick(self, link: Link) -> None:
        self._pumping.add(link)

    def signing_changed(self, ep: NodeEndpoint) -> None:
        """Node ``ep``'s key changed (SETUP_SIGNING, a new configuration): its links' streamer
        side signs with the new one from the next datagram on."""
        for link in ep.links:
            self._configure(link)

    def set_interval(self, link: Link, name: str, interval_us: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, else µs."""
        default = link.rates_hz.get(name)
        if interval_us < 0 or (interval_us == 0 and not default):
            link.intervals_s.pop(name, None)
        else:
            link.intervals_s[name] = 1.0 / default if interval_us == 0 else max(interval_us * 1e-6, 0.001)
        if not link.stream_before_peer and link.peer is None:
            return
        self._configure(link)

    # -- internals -------------------------------------------------------------------------
    @staticmethod
    def _keys(signing_keys: Sequence[bytes | None] | None, n: int) -> list[bytes | None]:
        keys = [None] * n if signing_keys is None else list(signing_keys)
        if len(keys) != n:
            raise ValueError(f"{n} nodes but {len(keys)} signing keys")
        return keys

    def _make_endpoint(self, index: int, node, signing_key: bytes | None = None) -> NodeEndpoint:
        p = node_ports(index, self.port_offset)
        socks: list[socket.socket] = []
        try:
            for port in (p.gcs_local, p.offboard_local, p.console_local):
                socks.append(_bind(self.host, port))
        except Exception:
            for sock in socks:
                sock.close()
            raise
        gcs_sock, off_sock, console_sock = socks
        links = (
            # QGroundControl listens on 14550 and never speaks first: stream to it from the start
            Link(
                LinkKind.GCS,
                p.system_id,
                gcs_sock,
                p.gcs_local,
                (self.remote_host, p.gcs_remote),
                self.gcs_rates_hz,
                stream_before_peer=True,
            ),
            # MAVSDK finds a vehicle by its heartbeat, then speaks: the full set only after that. Node 10's
            # remote, 14540+10, is the GCS port: no heartbeat there (a second link of system 11 in QGC;
            # PX4 SITL sends instances past 9 to 14549 instead)
            Link(
                LinkKind.OFFBOARD,
                p.system_id,
                off_sock,
                p.offboard_local,
                (self.remote_host, p.offboard_remote),
                self.offboard_rates_hz,
                stream_before_peer=False,
                heartbeat_before_peer=p.offboard_remote != p.gcs_remote,
            ),
            # the built-in console speaks first; a restarted console comes from new ports
            Link(
                LinkKind.CONSOLE,
                p.system_id,
                console_sock,
                p.console_local,
                None,
                self.console_rates_hz,
                stream_before_peer=False,
                relatch_after_s=CONSOLE_RELATCH_S,
            ),
        )
        ep = NodeEndpoint(self, index, p.system_id, node, SnapshotStatus(self, index), links, signing_key)
        phase = (index * GOLDEN) % 1.0
        for link in links:
            link.link_id = link_id(index, link.kind)
            link.phase = phase
            link.sink = self._sink
            self._set_streams(link, self._idle_rates(link))
        return ep

    @staticmethod
    def _idle_rates(link: Link) -> dict[str, float]:
        """What a link streams before a client has talked to it."""
        if link.stream_before_peer:
            return link.rates_hz
        if link.heartbeat_before_peer:
            return {"HEARTBEAT": link.rates_hz.get("HEARTBEAT", 1.0)}
        return {}

    @staticmethod
    def _set_streams(link: Link, rates: dict[str, float]) -> None:
        link.intervals_s = {name: 1.0 / hz for name, hz in rates.items() if hz and hz > 0}

    def _register(self, endpoints: list[NodeEndpoint]) -> None:
        links = [link for ep in endpoints for link in ep.links]
        for link in links:
            self._own_ports.add(link.local_port)
            self._selector.register(link.sock, selectors.EVENT_READ, (link.owner, link))
        if self._streamer is not None and links:
            self._streamer.add_links(
                [self._setup(link) for link in links],
                [link.sock for link in links],
                {ep.index: ep.node for ep in endpoints},
            )
            self._dirty_status.update(ep.index for ep in endpoints)
            self._push_statuses()

    def _unregister(self, link: Link) -> None:
        try:
            self._selector.unregister(link.sock)
        except (KeyError, ValueError):
            pass
        if self._streamer is not None:
            self._streamer.remove_links([link.link_id])
        link.sock.close()
        self._own_ports.discard(link.local_port)
        link.intervals_s.clear()
        self._pumping.discard(link)

    @staticmethod
    def _setup(link: Link) -> LinkSetup:
        signing = link.owner.signing
        return LinkSetup(
            link.link_id,
            link.owner.index,
            link.kind,
            link.system_id,
            link.destination,
            dict(link.intervals_s),
            link.phase,
            signing.key,
            signing.timestamp,
        )

    def _configure(self, link: Link) -> None:
        """Tell the streamer a link's current destination and message intervals."""
        if self._streamer is not None:
            self._streamer.configure(self._setup(link))

    def _sink(self, lid: int, data: bytes) -> None:
        if self._streamer is not None:
            self._streamer.send(lid, data)

    def _push_statuses(self) -> None:
        """The dirty nodes' rows of the current status table go to the streamer (which builds their statuses)."""
        dirty, self._dirty_status = self._dirty_status, set()
        table = self._table()
        if table is None or self._streamer is None:
            return
        endpoints = self.endpoints
        rows = len(table.mode)
        indices = sorted(i for i in dirty if i < rows and i < len(endpoints) and endpoints[i] is not None)
        if indices:
            self._streamer.statuses(table, self._snapshot.time_s, indices)

    def _publish(self) -> None:
        snap = self._snapshot
        if snap is not None and snap is not self._published and self._streamer is not None:
            self._published = snap
            self._streamer.publish(snap)

    def _note_status_changes(self) -> None:
        """Nodes whose status changed since the table the streamer last heard of get it at once."""
        snap = self._snapshot
        table = snap.autopilot if snap is not None else None
        old = self._pushed_table
        if table is None or table is old:
            return
        self._pushed_table = table
        if old is None or len(old.mode) != len(table.mode):
            self._dirty_status.update(ep.index for ep in self.endpoints if ep is not None)
            return
        changed = np.zeros(len(table.mode), dtype=bool)
        for name in STATUS_CHANGE_COLUMNS:
            a, b = getattr(table, name), getattr(old, name)
            if a is b:  # a column the shard shares between snapshots while nobody writes it
                continue
            diff = a != b
            if a.dtype.kind == "f":
                diff &= ~(np.isnan(a) & np.isnan(b))  # NaN (no home yet) stays NaN: no change
            changed |= diff.any(axis=1) if diff.ndim > 1 else diff
        if changed.any():
            endpoints = self.endpoints
            self._dirty_status.update(
                i for i in np.nonzero(changed)[0].tolist() if i < len(endpoints) and endpoints[i] is not None
            )

    def _close_sockets(self) -> None:
        for ep in self.endpoints:
            for link in ep.links if ep is not None else ():
                link.sock.close()
        if self._selector is not None:
            self._selector.close()
            self._selector = None
        for s in (self._wake_r, self._wake_w):
            if s is not None:
                s.close()
        self._wake_r = self._wake_w = None

    def _post(self, fn: Callable[[], None]) -> None:
        with self._lock:
            self._commands.append(fn)
        self._wake()

    def _wake(self) -> None:
        try:
            if self._wake_w is not None:
                self._wake_w.send(b"\0")
        except OSError:
            pass

    def _run(self) -> None:
        t_cpu0 = time.thread_time()
        next_tick = next_pump = time.monotonic()
        tick = 0
        sel = self._selector
        try:
            while not self._stop:
                now = time.monotonic()
                wait = min(MAX_WAIT_S, next_tick - now)
                if self._pumping:
                    wait = min(wait, next_pump - now)
                ready = sel.select(max(wait, 0.0))
                snap = self._simulation.latest
                if snap is not self._snapshot:
                    self._snapshot = snap
                    self._statuses = {}
                if self._ground is not None:
                    self._ground_tick(snap)
                for key, _ in ready:
                    if key.data is None:
                        self._drain_wake()
                    elif key.data == "streamer":
                        self._streamer.poll_reports()
                        if self._streamer.closed:
                            sel.unregister(self._streamer)
                    else:
                        self._receive(*key.data)
                now = time.monotonic()
                if self._pumping and now >= next_pump:
                    next_pump = now + PUMP_S
                    self._pump()
                if now >= next_tick:
                    next_tick = max(next_tick + TICK_S, now)
                    tick += 1
                    self._on_tick(tick)
                if self._streamer is not None:
                    self._streamer.flush_sends()
                self.loops += 1
                self.cpu_s = time.thread_time() - t_cpu0
        except Exception:  # pragma: no cover - a bug; keep the simulation alive regardless
            log.exception("MAVLink I/O thread failed")

    def _on_tick(self, tick: int) -> None:
        self._note_status_changes()
        if self._board is not None and self._board.version != self._board_version:
            self._forward_tunnels()
        if tick % EVENTS_EVERY == 0:
            self._forward_events()
        if tick % REFRESH_EVERY == 0:  # a slice of the nodes: each node's every STATUS_REFRESH_S
            k = (tick // REFRESH_EVERY) % REFRESH_SLICES
            served = [ep.index for ep in self.endpoints if ep is not None]
            n = len(served)  # a run of neighbours: their rows travel together (StreamerClient.statuses)
            self._dirty_status.update(served[k * n // REFRESH_SLICES : (k + 1) * n // REFRESH_SLICES])
        if self._dirty_status:
            self._push_statuses()
        self._publish()

    def _drain_wake(self) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except (BlockingIOError, InterruptedError):
            pass
        with self._lock:
            cmds, self._commands = self._commands, []
        for fn in cmds:
            fn()

    def _receive(self, ep: NodeEndpoint, link: Link) -> None:
        sock = link.sock
        gate = self._ground
        for _ in range(RX_BURST):
            try:
                got = receive_datagram(sock)
            except OSError:  # ICMP port unreachable from an earlier send, etc.
                continue
            if got is None:
                return
            data, addr = got
            if addr[1] in self._own_ports and addr[0] in self._own_hosts:
                # PX4 SITL's layout overlaps past 40 nodes (node i+40's offboard remote port
                # 14540+i+40 is node i's local 14580+i): never talk to ourselves
                link.counters.rx_own += 1
                continue
            if gate is not None:  # over the air from the ground station (mavlink/ground.py)
                arrival = gate.send(ep.index, len(data))
                if arrival is None:
                    link.counters.rx_radio_dropped += 1
                    continue
                if arrival > gate.time_s:
                    gate.hold(arrival, (ep, link, data, addr))
                    continue
            self._handle(ep, link, data, addr)

    def _ground_tick(self, snap) -> None:
        """The UP gate follows the snapshots; what has arrived by now is handled."""
        gate = self._ground
        assert gate is not None
        if snap is not None and snap is not self._ground_snapshot and len(snap.nodes):
            self._ground_snapshot = snap
            gate.tick(snap.time_s)
            state = snap.ground_link
            if state is not None and state is not gate.state and len(state) == len(gate.link.nodes):
                gate.follow(state)  # the coordinator's state: this gate and the streamer's decide by it
                if self._streamer is not None:
                    self._streamer.follow_ground(state)
            if self._streamer is not None and snap.time_s >= self._queues_due_s:
                # the ground radios' queues are this side's: the streamer's RADIO_STATUS reports their fill
                self._queues_due_s = snap.time_s + QUEUE_REPORT_S
                for report in gate.reports():
                    self._streamer.mirror_radios(report)
        if self._streamer is not None:
            for report in self._streamer.take_radio_reports():  # the node radios' queues: the streamer's
                gate.mirror(report)
        if gate.waiting:
            endpoints = self.endpoints
            for ep, link, data, addr in gate.release():
                if ep.index < len(endpoints) and endpoints[ep.index] is ep:  # not a node a reset removed
                    self._handle(ep, link, data, addr)

    def _gcs_heartbeat(self, ep: NodeEndpoint) -> None:
        """A ground station's HEARTBEAT reached node ``ep``: its autopilot hears of it (at most twice a second)."""
        now = time.monotonic()
        if now - self._gcs_heard_s.get(ep.index, -math.inf) >= GCS_HEARD_EVERY_S:
            self._gcs_heard_s[ep.index] = now
            self.submit(ep.index, GcsHeartbeat())

    def _handle(self, ep: NodeEndpoint, link: Link, data: bytes, addr: tuple[str, int]) -> None:
        """One datagram that reached node ``ep``'s ``link`` from ``addr``: parse, check, latch, dispatch."""
        msgs = link.parse(data)
        if not msgs:
            return
        if self._tlogging:
            self._streamer.received(link.link_id, time.time(), data)
        for msg in msgs:
            if msg.get_type() == "HEARTBEAT" and msg.type == mav.MAV_TYPE_GCS:
                self._gcs_heartbeat(ep)
                break
        signing = ep.signing
        if signing.key is not None:  # the node signs: what is not signed with its key is refused
            msgs, verified = signing.admit(msgs, link.counters)
            if not msgs:
                return
            if not verified:  # an allowed unsigned message (HEARTBEAT) is handled but latches nothing
                for msg in msgs:
                    ep.dispatch(link, msg)
                return
        first = link.peer is None
        if link.latch(addr, time.monotonic()):  # its first client (or, on the console link, a new one)
            if first and not link.stream_before_peer:
                self._set_streams(link, link.rates_hz)
            self._configure(link)
        observer = self._observer
        for msg in msgs:
            if observer is not None and msg.get_type() in self._observed:
                try:
                    observer(ep.index, link.kind, addr, msg)
                except Exception:  # an observer must never stop the endpoint
                    log.exception("MAVLink message observer failed")
            ep.dispatch(link, msg)

    # -- companion messages as TUNNEL (tunnel.py) -----------------------------------------------
    def subscribe_companion(self, ep: NodeEndpoint, link: Link) -> None:
        """Node ``ep``'s deliveries go to ``link`` as TUNNEL from now on (its companion inbox opens)."""
        if self._board is None or (ep.companion is not None and ep.companion.link is link):
            return
        self._board.open(ep.index)
        ep.companion = tunnel.CompanionLink(link, self._board.latest_seq(ep.index)[0])

    def _forward_tunnels(self) -> None:
        board = self._board
        assert board is not None
        self._board_version = board.version
        for ep in self.endpoints:
            sub = ep.companion if ep is not None else None
            if sub is None:
                continue
            while True:
                page = board.messages(ep.index, sub.cursor)
                sub.cursor = page.cursor
                if page.missed:  # the bounded inbox dropped them before this thread came by
                    ep.counters["tunnel_missed"] += page.missed
                for m in page.entries:
                    msg = tunnel.delivered_tunnel(ep, self._node_index.get(m.sender, -1), m.payload, self._tunnel_tx)
                    if msg is None:
                        ep.counters["tunnel_too_long"] += 1
                        continue
                    sub.link.queue(msg, self._tunnel_tx)
                    ep.counters["tunnel_delivered"] += 1
                if len(page.entries) < READ_LIMIT:
                    break
            sub.link.flush()

    def _forward_events(self) -> None:
        by_node: dict[int, list] = {}
        while self._events:
            for e in self._events.popleft():
                by_node.setdefault(e.node_index, []).append(e.event)
        endpoints = self.endpoints
        for index, events in by_node.items():
            ep = endpoints[index] if index < len(endpoints) else None
            if ep is None:
                continue
            try:
                ep.forward_events(events)
            except Exception as exc:
                self.handler_errors += 1
                log.warning("node %d: forwarding events failed: %s", ep.index, exc)

    def _pump(self) -> None:
        done = []
        for link in self._pumping:
            more = params.pump(link)
            more = missions.pump(link) or more
            if not more:
                done.append(link)
        for link in done:
            self._pumping.discard(link)
