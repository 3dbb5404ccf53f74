"""A shard's MAVLink endpoints bound where the shard runs: in its worker process or its Ray actor.

By default every node's endpoint binds in the server process (``mavlink/service.py`` serves the
coordinator). With :class:`HostMavlink` in a shard's :class:`~imflysim.sim.hosting.ShardSetup`, the
process that hosts the shard binds its nodes' endpoints instead — on its own machine, which is what a
Ray actor on another machine needs: a ground station talks to the node at the actor's address, the way
it talks to a real PX4 there. The same :class:`~imflysim.mavlink.service.MavlinkService` serves them; what
it is given as its simulation is a :class:`ShardEndpoints`, the shard seen from its own process:

- ``nodes`` are every node of the simulation (indices stay global: a node keeps its ports and system id
  whatever shard it is in), and ``latest`` is a snapshot whose rows outside the shard have no autopilot,
  so the service binds endpoints for this shard's nodes only;
- ``submit`` queues a command for the shard's next boundary: the host applies the queued commands *after*
  the coordinator's requests of the same boundary (:func:`step_hosted`), and the service's callback gets
  the reply there. Their request ids are negative, so they never meet the coordinator's;
- what the host applied this way goes back to the coordinator with the sample (``HostStep.applied``): the
  coordinator logs it at its frame (``CommandQueue.log``) and journals it (``sim/restore.py``) as if it had
  routed it, so one log still replays the run bit for bit in one process.

**Between steps** (a paused simulation, or the pacing clock's wait) the endpoints keep answering, as a paused PX4
SITL does: HEARTBEAT and the streams are the streamer's, and a command that waits for its answer (a
PARAM_REQUEST_READ's ``ParamGet``, a MISSION_REQUEST_LIST's ``MissionItems``, an ARM) makes the host ask the
coordinator for a boundary (:meth:`ShardEndpoints.wait_commands`: the host's own thread waits on it and tells the
coordinator, ``ShardHost.on_commands_waiting``; the Ray host does, a worker process's endpoints —
``IMFLYSIM_MAVLINK_IN_HOSTS=true`` — still wait for the next step, and log no tlogs); the coordinator applies it as
it applies its own commands while paused, with a step of no frames at the current frame
(``Simulation.apply_pending``), which the host passes through :func:`step_hosted` like any other step. So the
command is applied at a boundary the coordinator chose and logs, never by the host on its own, and the log still
replays the run. A step of no frames that finds nothing to apply (the previous step took it) leaves the shard alone.

**TUNNEL** (``mavlink/tunnel.py``) is served as on the server's endpoints: a companion's TUNNEL goes on the node's
radio through the same boundary, and what the data link delivers to the shard's nodes (the inbox each step brings,
``Shard.inbox``) goes to :attr:`ShardEndpoints.companion`, the host's own companion board, which the service
forwards as TUNNELs from (deliveries only: detections stay the coordinator's REST). **Tlogs**: the coordinator
passes the recorder's run folder (:meth:`ShardEndpoints.start_tlogs`), and the host's streamer writes its nodes'
``<node id>.tlog`` into that path on the host's machine (the same folder when it is the server's machine).

Not served by the host's endpoints: the modelled ground link (the host's links are ideal) and the recorder's
command events.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from imflysim.autopilot.status import AutopilotTable
from imflysim.ports import MavlinkPorts, node_ports
from imflysim.sim.boundary import CommandQueue, Reply, Request
from imflysim.sim.companion import CompanionBoard
from imflysim.sim.node import NodeInfo
from imflysim.sim.shard import Shard, ShardSample
from imflysim.sim.snapshot import STATE_FIELDS, Snapshot

log = logging.getLogger(__name__)

ANY_ADDRESS = "0.0.0.0"
PORTS_FREED_WAIT_S = 10.0
"""How long a host starting (a restart) waits for its nodes' ports to be freed by the host it replaces (a killed
host's telemetry streamer sees its parent gone and exits, closing its copies of the sockets)."""


@dataclass(frozen=True)
class HostMavlink:
    """How a shard host binds its nodes' MAVLink endpoints (plain data: it travels in the ``ShardSetup``)."""

    nodes: tuple[NodeInfo, ...]
    """Every node of the simulation (a node's index gives its ports and system id: ``ports.node_ports``)."""
    bind_host: str = ANY_ADDRESS
    """The address the endpoints bind on, on the host's machine (default: every interface; a Ray actor binds
    on its Ray node's IP instead, the address ``GET /api/nodes`` names, so answers come from there)."""
    port_offset: int = 0
    remote_host: str = "127.0.0.1"
    """Where a node's GCS link sends before a client latched onto it (PX4 SITL's 14550 target)."""
    start_unix_s: float = 0.0
    """The scenario's start (UTC, s): SYSTEM_TIME and the messages' timestamps."""
    signing: tuple[Any, ...] = ()
    """The signing configurations, most specific first (the scenario's ``mavlink_signing``, the settings'
    ``MavlinkSigning``; ``None`` entries skipped), as ``mavlink.signing.node_keys`` takes them."""
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def ports(self, index: int) -> MavlinkPorts:
        return node_ports(index, self.port_offset)


@dataclass(frozen=True)
class _NoCameras:
    """What a host's :class:`CompanionBoard` is built from: no cameras (its detections are the coordinator's)."""

    seed: int = 0
    groups: tuple = ()


@dataclass(frozen=True)
class EndpointPlace:
    """Where a host's endpoints answer (``GET /api/nodes``: ``host``)."""

    address: str
    """The machine's address a client reaches the endpoints at (its IP; the bound address when not any)."""
    hostname: str


class ShardEndpoints:
    """The shard seen from the process that hosts it: what its :class:`MavlinkService` serves.

    Thread-safe where the service needs it: the I/O thread submits and reads :attr:`latest`; the
    stepping thread takes the queued requests and publishes each sample (:meth:`publish`)."""

    def __init__(self, setup: HostMavlink, indices: np.ndarray, shard: Shard, first: ShardSample):
        from imflysim.mavlink.service import MavlinkService
        from imflysim.mavlink.signing import node_keys

        self.setup = setup
        self.nodes = setup.nodes
        self.indices = np.asarray(indices, dtype=np.intp)
        self._mine = frozenset(int(i) for i in self.indices)
        self._queue = CommandQueue(len(self.nodes))
        self._listeners: list[Callable[[Snapshot], None]] = []
        self._lock = threading.Lock()
        self._due = threading.Condition()
        """Told when a command that waits for its answer is queued, and when the endpoints close."""
        self._announced = False
        """Whether :meth:`wait_commands` has told of the commands queued now (a step's :meth:`take` clears it)."""
        self._closed = False
        self.endpoints_elsewhere: frozenset[int] = frozenset()
        """(The service's question: no node of this view has its endpoint elsewhere.)"""
        self.companion = CompanionBoard(_NoCameras(), self.nodes)
        """The shard's nodes' companion inboxes: what the service forwards as TUNNEL (``mavlink/tunnel.py``)."""
        self._recorded_inbox: object = None
        """The shard's inbox last recorded on :attr:`companion` (each step brings a new one, or keeps the old)."""
        self.last_sample = first
        """The shard's last sample (a step of no frames with nothing to apply gives it again)."""
        self.latest = self._snapshot(shard, first)
        self.service = MavlinkService(
            self,
            host=setup.bind_host,
            port_offset=setup.port_offset,
            remote_host=setup.remote_host,
            start_unix_s=setup.start_unix_s,
            signing_keys=node_keys(self.nodes, *setup.signing) if setup.signing else None,
        ).start()

    # -- what the service asks ------------------------------------------------------------------
    def submit(self, node_index: int, command, on_reply: Callable | None = None) -> int:
        if node_index not in self._mine:
            raise IndexError(f"node {node_index} is not in this shard (its endpoint is not here)")
        request_id = self._queue.submit(node_index, command, on_reply)
        if self._queue.answer_due:
            with self._due:
                self._due.notify_all()
        return request_id

    def add_listener(self, fn: Callable[[Snapshot], None]) -> None:
        with self._lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[Snapshot], None]) -> None:
        with self._lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    # -- what the host does ---------------------------------------------------------------------
    def take(self) -> list[Request]:
        """The commands the endpoints queued since the last step, with negative request ids."""
        with self._due:
            self._announced = False
            return [Request(-r.request_id, r.node_index, r.command) for r in self._queue.take()]

    def wait_commands(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for a command that waits for its answer (told once per batch: the next step
        takes it); ``False`` on the timeout or once closed. The host's thread that asks the coordinator for a
        boundary between steps waits here (module docstring)."""
        with self._due:
            due = self._due.wait_for(
                lambda: self._closed or (self._queue.answer_due and not self._announced), timeout_s
            )
            if not due or self._closed:
                return False
            self._announced = True
            return True

    def start_tlogs(self, directory: str, node_ids: dict[int, str]) -> None:
        """Log this shard's nodes' traffic to ``directory/<node id>.tlog`` (made if missing; ``node_ids``: the run's
        nodes by index, the other shards' ignored)."""
        os.makedirs(directory, exist_ok=True)
        self.service.start_tlogs(directory, {i: node_id for i, node_id in node_ids.items() if i in self._mine})

    def stop_tlogs(self) -> None:
        self.service.stop_tlogs()

    def publish(self, shard: Shard, sample: ShardSample) -> None:
        """The shard stepped: its replies to the endpoints' callbacks, the new snapshot to the service, the
        data link's deliveries to the companion inboxes."""
        mine = [Reply(-r.request_id, r.node_index, r.frame, r.result) for r in sample.replies if r.request_id < 0]
        self.last_sample = sample
        if shard.inbox is not self._recorded_inbox:
            self._recorded_inbox = shard.inbox
            if self.companion.any_open:
                self.companion.record(shard.inbox, None)  # (no cameras: the snapshot is not read)
        self.latest = self._snapshot(shard, sample)
        if mine:
            self._queue.settle(mine)
        with self._lock:
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(self.latest)
            except Exception:
                log.exception("snapshot listener failed")

    def close(self) -> None:
        with self._due:
            self._closed = True
            self._due.notify_all()
        self.service.close()

    def _snapshot(self, shard: Shard, sample: ShardSample) -> Snapshot:
        n = len(self.nodes)
        states = np.zeros((n, len(STATE_FIELDS)))
        status = np.zeros(n, dtype=np.int8)
        states[self.indices] = sample.states
        status[self.indices] = sample.status
        table = AutopilotTable.gather(n, [(self.indices, sample.autopilot)]) if sample.autopilot is not None else None
        return Snapshot(
            shard.frame,
            shard.time_s,
            self.nodes,
            states,
            status,
            dict(sample.crash_reasons),
            self.setup.origin,
            table,
            sample.events,
        )


@dataclass(frozen=True)
class HostStep:
    """A hosted step's outcome: the sample and what the host's own endpoints had applied with it."""

    sample: ShardSample
    applied: tuple[Request, ...] = ()
    """The endpoints' commands applied at this boundary, after the coordinator's (negative request ids)."""


def step_hosted(
    shard: Shard, endpoints: ShardEndpoints | None, frames: int, requests: Sequence[Request], extra: dict[str, Any]
) -> HostStep:
    """One step of a hosted shard: the coordinator's ``requests`` first, then its endpoints' commands."""
    if endpoints is None:
        return HostStep(shard.step(frames, requests, **extra))
    local = endpoints.take()
    if frames == 0 and not requests and not local:
        # a boundary asked for between steps whose commands a step took meanwhile: nothing to apply, the shard
        # is left alone (its last sample again, as the coordinator republishes a shard it did not ask)
        from imflysim.sim.simulation import _quiet  # (here: the simulation module imports this one)

        return HostStep(_quiet(endpoints.last_sample))
    sample = shard.step(frames, [*requests, *local], **extra) if local else shard.step(frames, requests, **extra)
    endpoints.publish(shard, sample)
    # the endpoints' replies stay in the sample: the coordinator journals them with ``applied`` (its queue
    # knows no negative id, so it settles only its own)
    return HostStep(sample, tuple(local))


def open_endpoints(setup: HostMavlink | None, shard: Shard, indices: np.ndarray) -> ShardEndpoints | None:
    """The host's endpoints for ``shard`` (``None`` without ``setup``); raises ``MavlinkPortError`` when a port
    is taken."""
    if setup is None:
        return None
    from imflysim.mavlink.service import MavlinkPortError

    deadline = time.monotonic() + PORTS_FREED_WAIT_S
    while True:
        try:
            return ShardEndpoints(setup, indices, shard, shard.sample())
        except MavlinkPortError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.2)  # a killed host's streamer still holds its copies of the sockets, for a moment


def endpoint_place(setup: HostMavlink | None) -> EndpointPlace | None:
    """Where this process's endpoints answer (``None`` without ``setup``): the address they are bound on; bound
    on every interface, 127.0.0.1 (a worker process of the server's machine: a datagram sent to loopback is
    answered from loopback, so a client that checks where answers come from — the console — gets them)."""
    if setup is None:
        return None
    import socket

    address = "127.0.0.1" if setup.bind_host in (ANY_ADDRESS, "") else setup.bind_host
    return EndpointPlace(address, socket.gethostname())
