"""Shared helpers of the data-link tests: build a link from a spec, place its nodes, send."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from imflysim.datalink.ground import GroundLink
from imflysim.datalink.messages import MessageKind, OutgoingMessage
from imflysim.datalink.network import DataLink, DatalinkNode
from imflysim.datalink.positions import NodePositions
from imflysim.datalink.terrain import Ground
from imflysim.physics.terrain import Heightmap
from imflysim.schema.datalink import DatalinkSpec

ORIGIN = (32.568, 116.785, 25.0)
GROUND = Ground(None, ORIGIN[2])


def hill(north_m: float, east_m: float, height_m: float, sigma_m: float, resolution_m: float = 10.0) -> Heightmap:
    """A Gaussian hill on the flat field (the simulation's heightmap: heights above the origin's level, 4 km square)."""
    north = np.arange(-2000.0, 2000.0 + resolution_m, resolution_m) + north_m
    east = np.arange(-2000.0, 2000.0 + resolution_m, resolution_m) + east_m
    r2 = (north[:, None] - north_m) ** 2 + (east[None, :] - east_m) ** 2
    heights = height_m * np.exp(-r2 / (2 * sigma_m**2))
    return Heightmap(heights, float(north[0]), float(east[0]), resolution_m, ORIGIN[2])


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


def positions(north_m, east_m, height_m, ground: Ground | Heightmap = GROUND) -> NodePositions:
    """Nodes ``height_m`` above the origin's level (NED about the origin), over ``ground`` (or a heightmap)."""
    n = np.asarray(north_m, dtype=float)
    e = np.broadcast_to(np.asarray(east_m, dtype=float), n.shape)
    h = np.broadcast_to(np.asarray(height_m, dtype=float), n.shape)
    under = ground if isinstance(ground, Ground) else Ground(ground, ORIGIN[2])
    return NodePositions.from_ned(n, e, -h, ORIGIN, under)


def broadcast(sender: str, time_s: float, size: int = 100) -> OutgoingMessage:
    return OutgoingMessage(sender, bytes([len(sender)]) * size, time_s)


def unicast(sender: str, to: str, time_s: float, size: int = 100) -> OutgoingMessage:
    return OutgoingMessage(sender, bytes(size), time_s, MessageKind.UNICAST, to)
