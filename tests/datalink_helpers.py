"""Shared helpers of the data-link tests: build a link from a spec, place its nodes, send."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from imflysim.datalink.ground import GroundLink
from imflysim.datalink.messages import MessageKind, OutgoingMessage
from imflysim.datalink.network import DataLink, DatalinkNode
from imflysim.datalink.positions import NodePositions
from imflysim.datalink.terrain import FlatTerrain
from imflysim.schema.datalink import DatalinkSpec

ORIGIN = (32.568, 116.785, 25.0)
GROUND = FlatTerrain(ORIGIN[2])


def spec(**sections) -> DatalinkSpec:
    return DatalinkSpec.model_validate(sections)


def nodes(*ids_camps: tuple[str, str]) -> list[DatalinkNode]:
    return [DatalinkNode(node_id, camp, camp + "-group") for node_id, camp in ids_camps]


def datalink(
    spec_: DatalinkSpec, members: Sequence[DatalinkNode], camps=("red", "blue"), seed: int = 7, heightmap=None
) -> DataLink:
    return DataLink(spec_, members, list(camps), ORIGIN, seed, heightmap, ORIGIN[2])


def groundlink(
    spec_: DatalinkSpec, members: Sequence[DatalinkNode], camps=("red", "blue"), seed: int = 7, heightmap=None
) -> GroundLink:
    return GroundLink(spec_, members, list(camps), ORIGIN, seed, heightmap, ORIGIN[2])


def positions(north_m, east_m, height_m, ground=GROUND) -> NodePositions:
    """Nodes ``height_m`` above the origin's level (NED about the origin)."""
    n = np.asarray(north_m, dtype=float)
    e = np.broadcast_to(np.asarray(east_m, dtype=float), n.shape)
    h = np.broadcast_to(np.asarray(height_m, dtype=float), n.shape)
    return NodePositions.from_ned(n, e, -h, ORIGIN, ground)


def broadcast(sender: str, time_s: float, size: int = 100) -> OutgoingMessage:
    return OutgoingMessage(sender, bytes([len(sender)]) * size, time_s)


def unicast(sender: str, to: str, time_s: float, size: int = 100) -> OutgoingMessage:
    return OutgoingMessage(sender, bytes(size), time_s, MessageKind.UNICAST, to)
