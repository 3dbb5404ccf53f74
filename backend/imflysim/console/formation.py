"""Formation-aware missions: one mission, flown by many nodes with per-node offsets.

An offset moves every *positioned* item of the mission (global frame and a
latitude/longitude set: waypoints, loiters, a positioned takeoff or land):

- **ned**: a fixed north/east/down offset;
- **slots**: an offset in the leader's frame (forward along the path, right, down),
  turned at each waypoint with the heading of the leg that arrives there (the first
  waypoint takes the heading of the leg leaving it), so the formation keeps its
  shape through turns;
- **pattern**: slots generated from the order of the nodes (the first is the leader
  and flies the mission as given): ``line`` abreast, ``column`` in trail, ``wedge``,
  ``echelon`` to the right, ``spacing_m`` apart.

Altitude separation adds ``k × altitude_separation_m`` to every item with an
altitude (not RTL or LAND) of node k (0-based, in the order given).
"""

from __future__ import annotations

import math
from dataclasses import replace

from imflysim import frames
from imflysim.autopilot.interface import MissionItem
from imflysim.schema.console import Formation, NedOffset, SlotOffset

GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
RTL, LAND = 20, 21
NAV_LAST = 94
"""MAV_CMD below 95 are NAV commands (they carry a position and an altitude)."""


def positioned(item: MissionItem) -> bool:
    return item.frame in GLOBAL_FRAMES and item.command <= NAV_LAST and not (item.lat_deg == 0 and item.lon_deg == 0)


def _bearing_rad(a: MissionItem, b: MissionItem) -> float:
    n, e, _ = frames.geodetic_to_ned(b.lat_deg, b.lon_deg, 0.0, a.lat_deg, a.lon_deg, 0.0)
    return math.atan2(float(e), float(n))


def headings_rad(items: list[MissionItem]) -> dict[int, float]:
    """Path heading at each positioned item (index → radians from north)."""
    idx = [k for k, it in enumerate(items) if positioned(it)]
    out: dict[int, float] = {}
    for j, k in enumerate(idx):
        if j > 0:
            out[k] = _bearing_rad(items[idx[j - 1]], items[k])
        elif len(idx) > 1:
            out[k] = _bearing_rad(items[k], items[idx[1]])
        else:
            out[k] = 0.0
    return out


def pattern_slot(pattern: str, k: int, spacing_m: float) -> SlotOffset:
    """Slot of node ``k`` (0 = leader) in a generated pattern."""
    if k == 0:
        return SlotOffset()
    side = 1.0 if k % 2 else -1.0
    rank = (k + 1) // 2
    if pattern == "line":
        return SlotOffset(right_m=side * rank * spacing_m)
    if pattern == "column":
        return SlotOffset(forward_m=-k * spacing_m)
    if pattern == "wedge":
        return SlotOffset(forward_m=-rank * spacing_m, right_m=side * rank * spacing_m)
    if pattern == "echelon":
        return SlotOffset(forward_m=-k * spacing_m, right_m=k * spacing_m)
    raise ValueError(f"unknown pattern {pattern!r}")


def _shift(item: MissionItem, north_m: float, east_m: float, down_m: float) -> MissionItem:
    if not positioned(item):
        return item
    lat, lon, _ = frames.ned_to_geodetic(north_m, east_m, 0.0, item.lat_deg, item.lon_deg, 0.0)
    return replace(item, lat_deg=float(lat), lon_deg=float(lon), alt_m=item.alt_m - down_m)


def offset_ned(items: list[MissionItem], off: NedOffset) -> list[MissionItem]:
    return [_shift(it, off.north_m, off.east_m, off.down_m) for it in items]


def offset_slot(items: list[MissionItem], slot: SlotOffset) -> list[MissionItem]:
    heads = headings_rad(items)
    out = []
    for k, it in enumerate(items):
        h = heads.get(k)
        if h is None:
            out.append(it)
            continue
        north = slot.forward_m * math.cos(h) - slot.right_m * math.sin(h)
        east = slot.forward_m * math.sin(h) + slot.right_m * math.cos(h)
        out.append(_shift(it, north, east, slot.down_m))
    return out


def separate(items: list[MissionItem], dz_m: float) -> list[MissionItem]:
    if dz_m == 0:
        return items
    return [
        replace(it, alt_m=it.alt_m + dz_m)
        if it.frame in GLOBAL_FRAMES and it.command <= NAV_LAST and it.command not in (RTL, LAND)
        else it
        for it in items
    ]


def per_node(
    items: list[MissionItem], node_ids: list[str], formation: Formation | None, altitude_separation_m: float = 0.0
) -> dict[str, list[MissionItem]]:
    """The mission each node flies."""
    out = {}
    for k, node_id in enumerate(node_ids):
        mine = items
        if formation is not None:
            if formation.type == "ned" and node_id in formation.offsets:
                mine = offset_ned(mine, formation.offsets[node_id])
            elif formation.type == "slots" and node_id in formation.slots:
                mine = offset_slot(mine, formation.slots[node_id])
            elif formation.type == "pattern":
                mine = offset_slot(mine, pattern_slot(formation.pattern, k, formation.spacing_m))
        out[node_id] = separate(mine, k * altitude_separation_m)
    return out
