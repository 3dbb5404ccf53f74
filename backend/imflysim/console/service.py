"""The ground-station service: MAVLink links to every node, and parallel fan-out.

:class:`ConsoleService` runs its own asyncio event loop in one thread. It holds a
:class:`~imflysim.console.link.NodeLink` per node — the scenario's nodes (their console
port, 15060+i+offset, system id i+1: a link of the console's own, so the GCS port stays
the user's ground station's; a node flown by PX4 SITL: PX4's own GCS port, 18570+i, which
PX4 binds whatever our port offset, since PX4 has no console port) and external endpoints
added by address —
sends each a GCS heartbeat every second, and keeps their link state and telemetry.

Operations (parameter push and read, mission push and download, commands) run on
every selected node *at once* (``asyncio.gather``; ``max_parallel`` limits how many
nodes are in flight, 1 gives the one-vehicle-at-a-time baseline), and return a
result per node: one node that does not answer or refuses a value gets its own
error while the rest succeed. The console talks to nodes over MAVLink only; it
never touches a node or autopilot object.

Call from any thread: the blocking methods (``push_params`` …) wait for the result;
``submit`` returns a :class:`concurrent.futures.Future` (``asyncio.wrap_future`` it
from another event loop, as the REST routes do).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import socket
import threading
import time
from collections.abc import Awaitable, Callable, Coroutine, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

from imflysim.autopilot.interface import MissionItem
from imflysim.console import commands, formation, missions, params
from imflysim.console.link import LinkSocket, NodeLink
from imflysim.errors import IMFlySimError, NotFoundError
from imflysim.mavlink.udp import open_datagram_endpoint
from imflysim.ports import mavlink_ports, node_ports
from imflysim.schema.console import (
    CommandResponse,
    ConsoleNode,
    Formation,
    LinkInfo,
    MissionPushResponse,
    NodeCommandResult,
    NodeMissionResult,
    NodeParamResult,
    NodeParamValues,
    ParamPushResponse,
    ParamReadResponse,
    RadioInfo,
    Telemetry,
)

log = logging.getLogger(__name__)
T = TypeVar("T")
HEARTBEAT_S = 1.0
LINKS_PER_SOCKET = 16
"""Links per console socket: few sockets (one readiness event per wake-up for many nodes),
and each its own receive buffer. Kernels cap a socket's buffer at net.core.rmem_max,
often 208 KiB, which holds ≈ 170 small datagrams (measured: the kernel counts each
one's whole buffer): ≈ 0.65 s of 16 nodes' telemetry at PX4's ≈ 16 datagrams per node
and second."""
RCVBUF_BYTES = 4 << 20
"""Receive buffer asked for each console socket (the kernel caps it at net.core.rmem_max)."""


@dataclass(frozen=True)
class NodeIdentity:
    """Who a console node is on the wire (for file headers and exports)."""

    node_id: str
    camp: str
    external: bool
    system_id: int | None
    component_id: int
    home: tuple[float, float, float] | None
    """(lat °, lon °, alt AMSL m) from the node's HOME_POSITION, once heard."""


@dataclass(frozen=True)
class NodeSpec:
    """A scenario node as the console needs it (the API layer builds these from the runtime)."""

    node_id: str
    index: int
    camp: str
    group: str = ""
    signing_key: bytes | None = field(default=None, repr=False)
    """The node's MAVLink signing key: the console signs with it and accepts only what the node
    signs (``None``: the node does not sign)."""
    host: str | None = None
    """Where its endpoint answers when its shard's host binds it (a Ray actor's machine: ``sim/host_mavlink.py``);
    ``None``: the built-in nodes' host."""
    px4_sitl: bool = False
    """Flown by PX4 SITL (``autopilot: px4``, ``link: sil``): the link goes to PX4's own GCS port (PX4 instance i
    is node i: 18570 + i, system id i + 1, not shifted by the port offset; docs/px4.md)."""


def radio_info(reading, now: float) -> RadioInfo | None:
    """A node's last RADIO_STATUS from its telemetry radio, in dBm (SiK: ``register/1.9 − 127``)."""
    if reading is None:
        return None
    at, msg = reading

    def dbm(register: int) -> float:
        return round(register / 1.9 - 127.0, 1)

    up, down = dbm(msg.rssi) - dbm(msg.noise), dbm(msg.remrssi) - dbm(msg.remnoise)
    return RadioInfo(
        rssi_dbm=dbm(msg.rssi),
        remote_rssi_dbm=dbm(msg.remrssi),
        noise_dbm=dbm(msg.noise),
        remote_noise_dbm=dbm(msg.remnoise),
        margin_db=round(min(up, down), 1),
        txbuf_pct=int(msg.txbuf),
        rxerrors=int(msg.rxerrors),
        age_s=round(max(0.0, now - at), 2),
    )


class ConsoleService:
    """Links to every node and parallel MAVLink operations on them (module docstring)."""

    def __init__(
        self,
        *,
        port_offset: int = 0,
        node_host: str = "127.0.0.1",
        bind_host: str = "127.0.0.1",
        heartbeat_s: float = HEARTBEAT_S,
        max_parallel: int | None = None,
        keep_gil: bool = True,
    ):
        self.port_offset = port_offset
        self.keep_gil = keep_gil
        """UDP calls that keep the GIL (``mavlink.udp``): for a console in the simulation's process."""
        self.bind_host = bind_host
        self.node_host = self._numeric(node_host)
        """The built-in nodes' host as a numeric address: datagrams come back from that."""
        self.heartbeat_s = heartbeat_s
        self.max_parallel = max_parallel
        self._links: dict[str, NodeLink] = {}
        self._sockets: list[LinkSocket] = []
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._run, name="imflysim-console", daemon=True)
        self._started = threading.Event()
        self._thread.start()
        self._started.wait()
        self._heartbeat_task = self.call(self._start_heartbeats)

    # -- loop --------------------------------------------------------------------------
    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.call_soon(self._started.set)
        self._loop.run_forever()
        self._loop.close()

    async def _start_heartbeats(self) -> asyncio.Task:
        return asyncio.get_running_loop().create_task(self._heartbeats())

    async def _heartbeats(self) -> None:
        while True:
            for link in list(self._links.values()):
                link.send_heartbeat()
            await asyncio.sleep(self.heartbeat_s)

    def submit(self, coro: Coroutine[Any, Any, T]) -> concurrent.futures.Future[T]:
        return asyncio.run_coroutine_threadsafe(coro, self._loop)

    def call(self, fn: Callable[..., Awaitable[T]], *args, **kwargs) -> T:
        """Run ``fn(*args, **kwargs)`` on the console loop and wait for it."""
        if threading.current_thread() is self._thread:
            raise RuntimeError("ConsoleService.call from the console loop itself")
        return self.submit(fn(*args, **kwargs)).result()

    def close(self) -> None:
        if self._loop.is_closed() or not self._loop.is_running():
            return

        async def stop():
            self._heartbeat_task.cancel()
            for link in self._links.values():
                link.close()
            self._links.clear()
            for sock in self._sockets:
                sock.close()

        try:
            self.call(stop)
        finally:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5)

    def __enter__(self) -> ConsoleService:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- links ---------------------------------------------------------------------------
    async def _socket_with_room(self) -> LinkSocket:
        """A console socket with fewer than :data:`LINKS_PER_SOCKET` links (a new one if none has)."""
        for sock in self._sockets:
            if sock.link_count < LINKS_PER_SOCKET:
                return sock
        transport, sock = await open_datagram_endpoint(
            LinkSocket, local_addr=(self.bind_host, 0), keep_gil=self.keep_gil
        )
        with contextlib.suppress(OSError):  # room for the nodes' telemetry while the loop is busy
            transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        self._sockets.append(sock)
        return sock

    async def _open(self, link: NodeLink) -> NodeLink:
        for sock in self._sockets:
            other = sock.link_at(link.address)
            if other is not None:
                raise IMFlySimError(
                    f"node {link.node_id!r}: {link.address_text} is the address of {other.node_id!r} already"
                )
        (await self._socket_with_room()).attach(link)
        link.send_heartbeat()
        return link

    def _numeric(self, host: str) -> str:
        family = socket.AF_INET6 if ":" in self.bind_host else socket.AF_INET
        try:
            return socket.getaddrinfo(host, None, family=family, type=socket.SOCK_DGRAM)[0][4][0]
        except (OSError, UnicodeError) as exc:
            raise IMFlySimError(f"console: cannot resolve the nodes' host {host!r}: {exc}") from None

    def sync_nodes(self, specs: Sequence[NodeSpec]) -> None:
        """Follow the scenario's nodes: open links to new ones, close those gone (externals stay)."""
        self.call(self._sync, list(specs))

    async def _sync(self, specs: list[NodeSpec]) -> None:
        wanted = {}
        for s in specs:
            host = self.node_host if s.host is None else self._numeric(s.host)
            if s.px4_sitl:
                p = mavlink_ports(s.index)
                wanted[s.node_id] = (s, (host, p.gcs_local), p.system_id)
            else:
                p = node_ports(s.index, self.port_offset)
                wanted[s.node_id] = (s, (host, p.console_local), p.system_id)
        for node_id, link in list(self._links.items()):
            if link.external:
                continue
            spec = wanted.get(node_id)
            if spec is None or link.address != spec[1] or link.system_id != spec[2]:
                link.close()
                del self._links[node_id]
            else:
                link.camp, link.group = spec[0].camp, spec[0].group
                if link.signing.key != spec[0].signing_key:
                    link.set_signing_key(spec[0].signing_key)
        for node_id, (s, address, sysid) in wanted.items():
            if node_id not in self._links:
                self._links[node_id] = await self._open(
                    NodeLink(node_id, s.camp, address, sysid, group=s.group, signing_key=s.signing_key)
                )

    def add_external(
        self,
        node_id: str,
        host: str,
        port: int,
        camp: str = "external",
        system_id: int | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        """Add any MAVLink endpoint (e.g. a PX4 SITL instance) by address (``signing_key``: it signs)."""
        self.call(self._add_external, node_id, host, port, camp, system_id, signing_key)

    async def _add_external(self, node_id, host, port, camp, system_id, signing_key=None) -> None:
        if node_id in self._links:
            raise IMFlySimError(f"node id {node_id!r} is taken")
        family = socket.AF_INET6 if ":" in self.bind_host else socket.AF_INET
        try:  # datagrams come back from the numeric address
            infos = await asyncio.get_running_loop().getaddrinfo(host, int(port), family=family, type=socket.SOCK_DGRAM)
        except (OSError, UnicodeError) as exc:
            raise IMFlySimError(f"node {node_id!r}: cannot resolve host {host!r}: {exc}") from None
        address = tuple(infos[0][4][:2])
        self._links[node_id] = await self._open(
            NodeLink(node_id, camp, address, system_id, external=True, group="external", signing_key=signing_key)
        )

    def remove(self, node_id: str) -> None:
        async def _remove():
            link = self._links.pop(node_id, None)
            if link is None:
                raise NotFoundError(f"no console node {node_id!r}")
            link.close()

        self.call(_remove)

    def node_ids(self) -> list[str]:
        return list(self._links)

    def camp_of(self, node_id: str) -> str:
        return self._link(node_id).camp

    def camps(self) -> dict[str, str]:
        return {n: link.camp for n, link in list(self._links.items())}

    def _link(self, node_id: str) -> NodeLink:
        link = self._links.get(node_id)
        if link is None:
            raise NotFoundError(f"no node {node_id!r} (GET /api/console/nodes lists them)")
        return link

    def wait_connected(self, node_ids: Sequence[str] | None = None, timeout_s: float = 5.0) -> list[str]:
        """Wait until the nodes' heartbeats arrive; returns those still not connected."""
        deadline = time.monotonic() + timeout_s
        ids = list(self._links) if node_ids is None else list(node_ids)
        while True:
            waiting = [n for n in ids if n in self._links and self._links[n].link_state() != "connected"]
            if not waiting or time.monotonic() > deadline:
                return waiting
            time.sleep(0.02)

    # -- state ---------------------------------------------------------------------------
    def nodes(self, node_ids: Sequence[str] | None = None) -> list[ConsoleNode]:
        """Link state and telemetry (read from the links; cheap, no MAVLink traffic)."""
        now = time.monotonic()
        links = list(self._links.values()) if node_ids is None else [self._link(n) for n in node_ids]
        return [
            ConsoleNode(
                node_id=link.node_id,
                camp=link.camp,
                group=link.group,
                external=link.external,
                link=LinkInfo(
                    state=link.link_state(now),
                    address=link.address_text,
                    system_id=link.system_id,
                    heartbeat_age_s=link.heartbeat_age_s(now),
                    rx_messages=link.rx_messages,
                    rx_malformed=link.rx_malformed,
                    tx_messages=link.tx_messages,
                    radio=radio_info(link.radio, now),
                ),
                telemetry=Telemetry(**link.telemetry.as_dict()),
            )
            for link in links
        ]

    def link(self, node_id: str) -> NodeLink:
        """The link itself (console loop only: tests and this process's operations)."""
        return self._link(node_id)

    def identity(self, node_id: str) -> NodeIdentity:
        link = self._link(node_id)
        t = link.telemetry
        home = (t.home_lat_deg, t.home_lon_deg, t.home_alt_amsl_m) if t.home_lat_deg is not None else None
        return NodeIdentity(link.node_id, link.camp, link.external, link.system_id, link.component_id, home)

    # -- fan-out -------------------------------------------------------------------------
    async def _fan_out(
        self,
        node_ids: Sequence[str],
        op: Callable[[NodeLink], Awaitable[T]],
        on_error: Callable[[str, Exception], T],
        max_parallel: int | None,
    ) -> list[T]:
        links = [self._link(n) for n in node_ids]
        limit = max_parallel if max_parallel is not None else self.max_parallel
        gate = asyncio.Semaphore(limit) if limit else None

        async def one(link: NodeLink) -> T:
            try:
                if gate is None:
                    return await op(link)
                async with gate:
                    return await op(link)
            except Exception as exc:  # one node's failure is its own result, never the batch's
                log.exception("console operation on %s failed", link.node_id)
                return on_error(link.node_id, exc)

        return list(await asyncio.gather(*(one(link) for link in links)))

    def push_params(
        self,
        node_ids: Sequence[str],
        values: dict[str, float],
        *,
        types: dict[str, int] | None = None,
        read_back: bool = True,
        timeout_s: float = 0.5,
        retries: int = 3,
        max_parallel: int | None = None,
    ) -> ParamPushResponse:
        return self.submit(
            self.push_params_async(
                node_ids,
                values,
                types=types,
                read_back=read_back,
                timeout_s=timeout_s,
                retries=retries,
                max_parallel=max_parallel,
            )
        ).result()

    async def push_params_async(
        self, node_ids, values, *, types=None, read_back=True, timeout_s=0.5, retries=3, max_parallel=None
    ) -> ParamPushResponse:
        t0 = time.monotonic()
        results = await self._fan_out(
            node_ids,
            lambda link: params.push(
                link, values, types=types, read_back=read_back, timeout_s=timeout_s, retries=retries
            ),
            lambda n, e: NodeParamResult(node_id=n, status="error", message=f"{type(e).__name__}: {e}"),
            max_parallel,
        )
        return ParamPushResponse(
            results=results, ok_count=sum(r.status == "ok" for r in results), elapsed_s=round(time.monotonic() - t0, 4)
        )

    def read_params(
        self, node_ids: Sequence[str], names: list[str] | None = None, *, timeout_s: float = 0.5, retries: int = 3
    ) -> ParamReadResponse:
        return self.submit(self.read_params_async(node_ids, names, timeout_s=timeout_s, retries=retries)).result()

    async def read_params_async(self, node_ids, names=None, *, timeout_s=0.5, retries=3) -> ParamReadResponse:
        t0 = time.monotonic()
        results = await self._fan_out(
            node_ids,
            lambda link: params.read(link, names, timeout_s=timeout_s, retries=retries),
            lambda n, e: NodeParamValues(node_id=n, status="error", message=f"{type(e).__name__}: {e}"),
            None,
        )
        return ParamReadResponse(results=results, elapsed_s=round(time.monotonic() - t0, 4))

    def push_mission(
        self,
        node_ids: Sequence[str],
        items: list[MissionItem],
        *,
        formation_: Formation | None = None,
        altitude_separation_m: float = 0.0,
        verify: bool = True,
        timeout_s: float = 0.5,
        retries: int = 3,
        max_parallel: int | None = None,
        ignored: list[str] | None = None,
    ) -> MissionPushResponse:
        return self.submit(
            self.push_mission_async(
                node_ids,
                items,
                formation_=formation_,
                altitude_separation_m=altitude_separation_m,
                verify=verify,
                timeout_s=timeout_s,
                retries=retries,
                max_parallel=max_parallel,
                ignored=ignored,
            )
        ).result()

    async def push_mission_async(
        self,
        node_ids,
        items,
        *,
        formation_=None,
        altitude_separation_m=0.0,
        verify=True,
        timeout_s=0.5,
        retries=3,
        max_parallel=None,
        ignored=None,
    ) -> MissionPushResponse:
        t0 = time.monotonic()
        node_ids = list(node_ids)
        per_node = formation.per_node(items, node_ids, formation_, altitude_separation_m)
        results = await self._fan_out(
            node_ids,
            lambda link: missions.push(
                link, per_node[link.node_id], verify=verify, timeout_s=timeout_s, retries=retries
            ),
            lambda n, e: NodeMissionResult(node_id=n, status="error", message=f"{type(e).__name__}: {e}"),
            max_parallel,
        )
        return MissionPushResponse(
            results=results,
            ok_count=sum(r.status == "ok" for r in results),
            item_count=len(items),
            ignored=list(ignored or []),
            elapsed_s=round(time.monotonic() - t0, 4),
        )

    def download_mission(self, node_id: str, *, timeout_s: float = 0.5, retries: int = 3) -> list[MissionItem]:
        """One node's mission; raises IMFlySimError when it cannot be read."""
        link = self._link(node_id)
        try:
            return self.submit(missions.fetch(link, timeout_s=timeout_s, retries=retries)).result()
        except missions.MissionError as exc:
            raise IMFlySimError(f"{node_id}: mission download failed: {exc.message}") from None

    def command(
        self,
        node_ids: Sequence[str],
        command: str,
        args: dict[str, Any] | None = None,
        *,
        timeout_s: float = 0.5,
        retries: int = 3,
    ) -> CommandResponse:
        return self.submit(self.command_async(node_ids, command, args, timeout_s=timeout_s, retries=retries)).result()

    async def command_async(self, node_ids, command, args=None, *, timeout_s=0.5, retries=3) -> CommandResponse:
        """Raises :class:`commands.CommandArgsError` (before anything is sent) for bad arguments."""
        t0 = time.monotonic()
        args = dict(args or {})
        p = commands.plan(command, args)

        async def op(link: NodeLink) -> NodeCommandResult:
            try:
                mine = commands.for_node(link, p, args)
            except commands.CommandArgsError as exc:
                return NodeCommandResult(node_id=link.node_id, status="error", ok=False, message=str(exc))
            return await commands.send(link, mine, timeout_s=timeout_s, retries=retries)

        results = await self._fan_out(
            node_ids,
            op,
            lambda n, e: NodeCommandResult(node_id=n, status="error", ok=False, message=f"{type(e).__name__}: {e}"),
            None,
        )
        return CommandResponse(
            results=results, ok_count=sum(r.ok for r in results), elapsed_s=round(time.monotonic() - t0, 4)
        )
