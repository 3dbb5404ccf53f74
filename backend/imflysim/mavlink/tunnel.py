"""Inter-UAV messages over a node's MAVLink endpoint: a companion computer sends and receives them as TUNNEL.

A companion computer on a PX4 vehicle talks MAVLink; a swarm stack that exchanges its own data between
vehicles over the vehicles' radio carries it in ``TUNNEL`` (common.xml, id 385): a payload of up to 128
bytes with a ``payload_type`` that says what it is, and a ``target_system`` that MAVLink routing forwards
it by (0: every system). DATA96 has no target (it cannot be routed to one vehicle) and ENCAPSULATED_DATA
is the image-transfer protocol's; TUNNEL is what MAVLink offers for a vendor's data between systems, and
pymavlink and MAVSDK (``MavlinkDirect``) send and receive it by name. Codes above 32767 are for a vendor's
own use (the MAVLink spec); IMFlySim's:

| ``payload_type`` | what the companion sends | addressees |
|---|---|---|
| :data:`TO_TARGET` (40000) | ``target_system`` 0 | every node (``broadcast``) |
| :data:`TO_TARGET` | ``target_system`` = another node's system id (its MAVLink network's) | that node (``unicast``) |
| :data:`TO_GROUP` (40001) | ``target_system`` 0 or its own | the sender's group |
| :data:`TO_CAMP` (40002) | ``target_system`` 0 or its own | the sender's camp |

The payload (``payload_length`` bytes) goes on the node's radio at the next boundary exactly as the onboard
slot's ``Send`` or ``POST /api/nodes/{id}/messages``: the data link's range, loss, latency, collisions and camp
channels apply (``sim/datalink.py``). A payload_length of 0 sends nothing: it subscribes the link.

**Receiving.** The first TUNNEL of these types on a link (any of the node's links; normally the offboard
one, PX4 SITL's 14580 + i) makes it the node's **companion link**: from then on everything the data link
delivers to the node comes back on it as a TUNNEL (:data:`TO_TARGET`, ``target_system`` the node's own
system id, ``target_component`` :data:`COMPANION_COMPONENT`, the payload as sent), its MAVLink header that of
the sending node's companion computer (its system id, :data:`COMPANION_COMPONENT`) — what a MAVLink router
on the radio would forward. The deliveries come from the node's companion inbox
(``sim/companion.py``, the REST/WebSocket one: opened by the subscription, bounded, numbered), read on
the service's I/O thread every tick (20 ms wall clock) it has news. A delivery longer than 128 bytes (a REST
or onboard sender's) does not fit a TUNNEL: it is counted (``tunnel_too_long``) and not forwarded; a sender
on another MAVLink network (nodes past 254) is forwarded with system id 0.

Bad input (a payload_length over 128, a unicast to a system that is no node, to itself) sends nothing: it is
counted (``tunnel_rejected``) and answered on the link with a STATUSTEXT (warning) that says what was wrong, as
PX4 reports a refused request. ``target_component`` is not looked at. TUNNELs of other payload types are
ignored (``rx_ignored``).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

from imflysim.datalink.messages import MessageKind
from imflysim.mavlink.link import Link
from imflysim.mavlink.statustext import statustext
from imflysim.ports import MAX_SYSTEMS_PER_NETWORK
from imflysim.sim.boundary import SendMessage

TO_TARGET = 40_000
"""Broadcast (``target_system`` 0) or unicast to the node of that system id; and every delivery."""
TO_GROUP = 40_001
"""To the sender's group."""
TO_CAMP = 40_002
"""To the sender's camp."""
PAYLOAD_TYPES = (TO_TARGET, TO_GROUP, TO_CAMP)
MAX_PAYLOAD_BYTES = 128
"""TUNNEL's payload field."""
COMPANION_COMPONENT = mav.MAV_COMP_ID_ONBOARD_COMPUTER
"""The component a delivered TUNNEL comes from: the sending node's companion computer."""


@dataclass
class CompanionLink:
    """A node's companion link: where its deliveries go as TUNNEL, and the last inbox entry sent there."""

    link: Link
    cursor: int = 0


def node_index(own_index: int, system_id: int) -> int:
    """The index of the node with ``system_id`` on the MAVLink network of node ``own_index`` (``ports.py``)."""
    return own_index // MAX_SYSTEMS_PER_NETWORK * MAX_SYSTEMS_PER_NETWORK + system_id - 1


def system_id_of(own_index: int, sender_index: int) -> int:
    """The system id node ``own_index`` knows node ``sender_index`` by: 0 when it is on another network."""
    network, local = divmod(sender_index, MAX_SYSTEMS_PER_NETWORK)
    return local + 1 if network == own_index // MAX_SYSTEMS_PER_NETWORK else 0


def send_message(ep, msg, node_ids: list[str]) -> SendMessage | str:
    """The data-link message a companion's TUNNEL asks node ``ep`` to send, or why it cannot be sent.
    ``node_ids``: every node's id, by index."""
    n = int(msg.payload_length)
    if n > MAX_PAYLOAD_BYTES:
        return f"payload_length {n} > {MAX_PAYLOAD_BYTES}"
    payload = bytes(msg.payload[:n])
    target = int(msg.target_system)
    if msg.payload_type == TO_TARGET:
        if target == 0:
            return SendMessage(payload)
        if target == ep.system_id:
            return f"target_system {target} is the node itself"  # STATUSTEXT: 50 characters
        k = node_index(ep.index, target)
        if not 0 <= k < len(node_ids):
            return f"target_system {target} is no node"
        return SendMessage(payload, MessageKind.UNICAST, node_ids[k])
    if target not in (0, ep.system_id):
        return f"group/camp goes to system 0, not {target}"
    if msg.payload_type == TO_GROUP:
        return SendMessage(payload, MessageKind.GROUP, ep.node.group)
    return SendMessage(payload, MessageKind.CAMP, ep.node.camp)


def handle_tunnel(ep, link: Link, msg) -> None:
    """A TUNNEL reached node ``ep`` on ``link`` (whatever its target: MAVLink routing puts it on the radio)."""
    if msg.payload_type not in PAYLOAD_TYPES:
        ep.counters["rx_ignored"] += 1
        return
    ep.service.subscribe_companion(ep, link)
    if msg.payload_length == 0:
        return
    message = send_message(ep, msg, ep.service.node_ids)
    if isinstance(message, SendMessage):
        try:
            ep.submit(message)
            ep.counters["tunnel_sent"] += 1
            return
        except ValueError as exc:  # the data link refused it (``SimulationLink.check``)
            message = str(exc)
    ep.counters["tunnel_rejected"] += 1
    link.send(*statustext(f"TUNNEL refused: {message}", mav.MAV_SEVERITY_WARNING))


def delivered_tunnel(ep, sender_index: int, payload: bytes, mav_sender: mav.MAVLink):
    """A delivery to node ``ep`` as the TUNNEL its companion link gets (``mav_sender``: a MAVLink encoder whose
    source ids are set here to the sender's companion), or ``None`` when it does not fit."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        return None
    mav_sender.srcSystem = system_id_of(ep.index, sender_index)
    mav_sender.srcComponent = COMPANION_COMPONENT
    return mav.MAVLink_tunnel_message(
        ep.system_id, COMPANION_COMPONENT, TO_TARGET, len(payload), payload.ljust(MAX_PAYLOAD_BYTES, b"\0")
    )
