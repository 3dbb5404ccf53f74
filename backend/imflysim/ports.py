"""The one place network ports are assigned.

HTTP and the referee have fixed defaults; MAVLink follows PX4 SITL's multi-vehicle
layout so scripts written for PX4 SITL work unchanged (ARCHITECTURE.md, Contracts):
node i (0-based) is system id i + 1; its GCS link sends to UDP 14550 from local port
18570 + i, its offboard/API link sends to 14540 + i from local port 14580 + i. System ids
are one byte, so a swarm past 254 nodes spans several MAVLink networks (:func:`node_ports`):
node i is system i mod 254 + 1 of network i div 254, whose ports are 1000 × network higher —
1,000 nodes are four networks, every (port, system id) distinct. A third
link, the built-in console's, is bound on 15060 + i (no PX4 counterpart: PX4 SITL's
further instances, payload 14280 + i and gimbal 13030 + i, are left to their own uses);
it has no default remote and answers the client that talks to it (docs/mavlink.md).
"""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_HOST = "127.0.0.1"
DEFAULT_HTTP_PORT = 8000
DEFAULT_REFEREE_PORT = 8080

GCS_REMOTE_PORT = 14550
GCS_LOCAL_PORT_BASE = 18570
OFFBOARD_REMOTE_PORT_BASE = 14540
OFFBOARD_LOCAL_PORT_BASE = 14580
CONSOLE_LOCAL_PORT_BASE = 15060
"""The console link's block: between the offboard block (14540..14833) and the next MAVLink
network's (15540..), and off the other blocks' residues modulo the port offsets tests step
by (50 and 300), so blocks at different offsets do not meet."""
MAX_SYSTEMS_PER_NETWORK = 254
"""MAVLink system ids are one byte (1..254 usable here)."""
NETWORK_PORT_STRIDE = 1000
"""Swarms past 254 nodes span further MAVLink networks, each this many ports up."""
MAX_PORT = 65535


@dataclass(frozen=True)
class MavlinkPorts:
    """The UDP ports and system id of one node's MAVLink endpoint."""

    system_id: int
    gcs_local: int
    gcs_remote: int
    offboard_local: int
    offboard_remote: int
    console_local: int
    """The built-in console's link (bound here; it answers whoever talks to it first)."""


def mavlink_ports(node_index: int, port_offset: int = 0) -> MavlinkPorts:
    """PX4 SITL ports for node ``node_index`` (0-based).

    ``port_offset`` shifts every port (a second MAVLink network for swarms past 254
    vehicles, or parallel test runs).
    """
    if not 0 <= node_index < MAX_SYSTEMS_PER_NETWORK:
        raise ValueError(f"node index {node_index} outside one MAVLink network (0..{MAX_SYSTEMS_PER_NETWORK - 1})")
    return MavlinkPorts(
        system_id=node_index + 1,
        gcs_local=GCS_LOCAL_PORT_BASE + node_index + port_offset,
        gcs_remote=GCS_REMOTE_PORT + port_offset,
        offboard_local=OFFBOARD_LOCAL_PORT_BASE + node_index + port_offset,
        offboard_remote=OFFBOARD_REMOTE_PORT_BASE + node_index + port_offset,
        console_local=CONSOLE_LOCAL_PORT_BASE + node_index + port_offset,
    )


def node_ports(index: int, port_offset: int = 0) -> MavlinkPorts:
    """Ports of node ``index`` in a swarm of any size: nodes 0..253 are the first MAVLink
    network (PX4 SITL's layout); every further 254 nodes form the next network, its
    ports :data:`NETWORK_PORT_STRIDE` higher, system ids again from 1 (node 254 is system 1
    of the second network: GCS 15550, offboard 15580, console 16060). A port past 65535
    (a large swarm at a large ``port_offset``) raises ``ValueError`` naming the node."""
    if index < 0:
        raise ValueError(f"node index {index} is negative")
    network, local = divmod(index, MAX_SYSTEMS_PER_NETWORK)
    ports = mavlink_ports(local, port_offset + network * NETWORK_PORT_STRIDE)
    highest = max(ports.gcs_local, ports.gcs_remote, ports.offboard_local, ports.offboard_remote, ports.console_local)
    if highest > MAX_PORT:
        raise ValueError(
            f"node {index} (system {ports.system_id} of MAVLink network {network}): port {highest} "
            f"is beyond {MAX_PORT} at port offset {port_offset}"
        )
    return ports


def port_block_free(nodes: int, port_offset: int, host: str = "127.0.0.1") -> bool:
    """Whether every UDP port of ``nodes`` nodes' endpoints at ``port_offset`` (GCS, offboard, console;
    :func:`node_ports`) can be bound on ``host`` now: what benches and tests ask before taking a block."""
    import socket

    ports: set[int] = set()
    for i in range(nodes):
        p = node_ports(i, port_offset)
        ports |= {p.gcs_local, p.gcs_remote, p.offboard_local, p.offboard_remote, p.console_local}
    sockets = []
    try:
        for port in sorted(ports):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sockets.append(s)
            s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        for s in sockets:
            s.close()
