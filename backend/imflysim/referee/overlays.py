"""What other subsystems show in the referee: typed inputs, and the layers that draw them.

The data-link work feeds ground stations, jamming zones and links; the swarm work
feeds formation slots and the scoreboard. Each input is a frozen dataclass in the
local ENU frame (metres, z up; docs/referee.md) and nodes are named by node id, so a
feeder needs nothing from the referee but this module:

=====================  =========================================================
``GroundStation``      a GCS or relay on the ground: name, position, camp
``JammingZone``        a jammer's reach: centre, radius, ceiling, strength 0..1
``LinkEdge``           a radio link between two nodes or a node and a station,
                       with its quality 0..1 (drawn green → amber → red)
``FormationSlot``      where a node should be in its formation
``ScoreRow``           one camp's line on the scoreboard
=====================  =========================================================

:class:`Overlays` holds the latest of each (thread-safe; ``set_*`` replace the whole
list). A bad input is refused with a :class:`ValueError` that names the item and the
field, and what was shown stays. The layers redraw a list when it changes; links and
formation-slot errors follow the vehicles every frame (one line-segment node each).
"""

from __future__ import annotations

import html
import math
import threading
from dataclasses import dataclass

import numpy as np
import trimesh

from imflysim.referee.scene import camp_colors, enu_positions, hex_to_rgb

Vec3 = tuple[float, float, float]


def _finite3(value, what: str) -> Vec3:
    try:
        v = tuple(float(c) for c in value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be three numbers (east, north, up in metres), got {value!r}") from None
    if len(v) != 3 or not all(math.isfinite(c) for c in v):
        raise ValueError(f"{what} must be three finite numbers (east, north, up in metres), got {value!r}")
    return v  # type: ignore[return-value]


def _unit(value: float, what: str) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"{what} must be a number from 0 to 1, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class GroundStation:
    name: str
    position_enu_m: Vec3
    camp: str | None = None


@dataclass(frozen=True)
class JammingZone:
    name: str
    center_enu_m: Vec3
    radius_m: float
    ceiling_m: float = 300.0
    """Height of the drawn zone above its centre."""
    strength: float = 1.0
    """0..1, drawn as the zone's opacity."""


@dataclass(frozen=True)
class LinkEdge:
    a: str
    """A node id or a ground station name."""
    b: str
    quality: float
    """0 (lost) .. 1 (perfect)."""


@dataclass(frozen=True)
class FormationSlot:
    node_id: str
    position_enu_m: Vec3


@dataclass(frozen=True)
class ScoreRow:
    camp: str
    score: float
    note: str = ""


class Overlays:
    """The latest inputs from other subsystems (see module docstring)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.stations: tuple[GroundStation, ...] = ()
        self.jamming: tuple[JammingZone, ...] = ()
        self.links: tuple[LinkEdge, ...] = ()
        self.slots: tuple[FormationSlot, ...] = ()
        self.scores: tuple[ScoreRow, ...] = ()
        self.version = 0

    def set_ground_stations(self, stations) -> None:
        checked, names = [], set()
        for k, s in enumerate(stations):
            if not isinstance(s, GroundStation):
                raise ValueError(f"ground station [{k}] must be a GroundStation, got {type(s).__name__}")
            if not s.name or s.name in names:
                raise ValueError(f"ground station [{k}]: name {s.name!r} is empty or used twice")
            names.add(s.name)
            checked.append(
                GroundStation(s.name, _finite3(s.position_enu_m, f"ground station {s.name!r} position"), s.camp)
            )
        with self._lock:
            self.stations = tuple(checked)
            self.version += 1

    def set_jamming_zones(self, zones) -> None:
        checked = []
        for k, z in enumerate(zones):
            if not isinstance(z, JammingZone):
                raise ValueError(f"jamming zone [{k}] must be a JammingZone, got {type(z).__name__}")
            where = f"jamming zone {z.name!r}"
            for field in ("radius_m", "ceiling_m"):
                v = getattr(z, field)
                if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                    raise ValueError(f"{where}: {field} must be a positive number of metres, got {v!r}")
            checked.append(
                JammingZone(
                    z.name,
                    _finite3(z.center_enu_m, f"{where} centre"),
                    float(z.radius_m),
                    float(z.ceiling_m),
                    _unit(z.strength, f"{where} strength"),
                )
            )
        with self._lock:
            self.jamming = tuple(checked)
            self.version += 1

    def set_links(self, links) -> None:
        checked = []
        for k, e in enumerate(links):
            if not isinstance(e, LinkEdge):
                raise ValueError(f"link [{k}] must be a LinkEdge, got {type(e).__name__}")
            if not e.a or not e.b or e.a == e.b:
                raise ValueError(f"link [{k}] ({e.a!r} – {e.b!r}) needs two different ends")
            checked.append(LinkEdge(e.a, e.b, _unit(e.quality, f"link [{k}] ({e.a} – {e.b}) quality")))
        with self._lock:
            self.links = tuple(checked)
            self.version += 1

    def set_formation_slots(self, slots) -> None:
        checked = []
        for k, s in enumerate(slots):
            if not isinstance(s, FormationSlot):
                raise ValueError(f"formation slot [{k}] must be a FormationSlot, got {type(s).__name__}")
            checked.append(FormationSlot(s.node_id, _finite3(s.position_enu_m, f"formation slot of {s.node_id!r}")))
        with self._lock:
            self.slots = tuple(checked)
            self.version += 1

    def set_scores(self, rows) -> None:
        checked = []
        for k, r in enumerate(rows):
            if not isinstance(r, ScoreRow):
                raise ValueError(f"score row [{k}] must be a ScoreRow, got {type(r).__name__}")
            if not (isinstance(r.score, (int, float)) and math.isfinite(r.score)):
                raise ValueError(f"score row [{k}] (camp {r.camp!r}): score must be a finite number, got {r.score!r}")
            checked.append(r)
        with self._lock:
            self.scores = tuple(checked)
            self.version += 1


def quality_rgb(quality: np.ndarray) -> np.ndarray:
    """(n, 3) uint8: 1 → green, 0.5 → amber, 0 → red."""
    q = np.clip(np.asarray(quality, float), 0.0, 1.0)[:, None]
    red, amber, green = np.array([220, 40, 40.0]), np.array([240, 180, 30.0]), np.array([40, 200, 80.0])
    lo = red + (amber - red) * (q / 0.5)
    hi = amber + (green - amber) * ((q - 0.5) / 0.5)
    return np.where(q < 0.5, lo, hi).astype(np.uint8)


def _resolve(name: str, node_index: dict[str, int], stations: dict[str, int]) -> tuple[str, int] | None:
    if name in node_index:
        return "node", node_index[name]
    if name in stations:
        return "station", stations[name]
    return None


def _station_mesh() -> trimesh.Trimesh:
    """A ground station: a mast with a dish on top, 6 m tall."""
    mast = trimesh.creation.cylinder(radius=0.25, height=6.0)
    mast.apply_translation((0, 0, 3.0))
    base = trimesh.creation.box(extents=(2.0, 2.0, 0.6))
    base.apply_translation((0, 0, 0.3))
    dish = trimesh.creation.cone(radius=1.6, height=0.8, sections=20)
    dish.apply_translation((0, 0, 6.0))
    return trimesh.util.concatenate([mast, base, dish])


class _OverlayLayer:
    """Common part of the overlay layers (a :class:`~imflysim.referee.layers.Layer`)."""

    name = label = ""
    default_visible = True

    def __init__(self, overlays: Overlays) -> None:
        self.overlays = overlays
        self.visible = self.default_visible
        self.handles: list = []
        self._drawn_version = -1
        self._node_index: dict[str, int] = {}
        self._node_colors = np.zeros((0, 3), np.uint8)

    def rebuild(self, ctx, snapshot) -> None:
        self._node_index = {info.node_id: info.index for info in snapshot.nodes}
        self._node_colors = camp_colors(snapshot.nodes)
        self._drawn_version = -1

    def set_visible(self, visible: bool) -> None:
        self.visible = bool(visible)
        for h in self.handles:
            h.visible = self.visible

    def _clear(self) -> None:
        for h in self.handles:
            h.remove()
        self.handles = []

    def _camp_rgb(self, ctx, camp: str | None) -> tuple[int, int, int]:
        colors = {c.name: c.color for c in ctx.scenario.camps}
        return hex_to_rgb(colors[camp]) if camp in colors else (230, 230, 230)


class GroundStationsLayer(_OverlayLayer):
    name, label = "stations", "Ground stations"

    def update(self, ctx, snapshot, positions_enu=None) -> None:
        if self.overlays.version == self._drawn_version:
            return
        self._drawn_version = self.overlays.version
        self._clear()
        stations = self.overlays.stations
        if not stations:
            return
        mesh = _station_mesh()
        pos = np.array([s.position_enu_m for s in stations], np.float32)
        colors = np.array([self._camp_rgb(ctx, s.camp) for s in stations], np.uint8)
        self.handles.append(
            ctx.server.scene.add_batched_meshes_simple(
                "/overlays/stations",
                np.asarray(mesh.vertices, np.float32),
                np.asarray(mesh.faces, np.uint32),
                batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(pos), 1)).astype(np.float32),
                batched_positions=pos,
                batched_colors=colors,
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
                visible=self.visible,
            )
        )
        for s in stations:
            self.handles.append(
                ctx.server.scene.add_label(
                    f"/overlays/station-labels/{s.name}",
                    s.name,
                    position=np.array(s.position_enu_m) + (0, 0, 8.0),
                    anchor="bottom-center",
                    font_screen_scale=0.8,
                    visible=self.visible,
                )
            )


class JammingLayer(_OverlayLayer):
    name, label = "jamming", "Jamming zones"

    def update(self, ctx, snapshot, positions_enu=None) -> None:
        if self.overlays.version == self._drawn_version:
            return
        self._drawn_version = self.overlays.version
        self._clear()
        for k, z in enumerate(self.overlays.jamming):
            zone = trimesh.creation.cylinder(radius=z.radius_m, height=z.ceiling_m, sections=48)
            zone.apply_translation((0, 0, z.ceiling_m / 2))
            self.handles.append(
                ctx.server.scene.add_mesh_simple(
                    f"/overlays/jamming/{k}",
                    np.asarray(zone.vertices, np.float32),
                    np.asarray(zone.faces, np.uint32),
                    color=(230, 60, 60),
                    opacity=0.08 + 0.22 * z.strength,
                    side="double",
                    flat_shading=False,
                    cast_shadow=False,
                    receive_shadow=False,
                    position=z.center_enu_m,
                    visible=self.visible,
                )
            )


class DataLinksLayer(_OverlayLayer):
    """Links as segments coloured by quality; node ends follow the vehicles every frame."""

    name, label = "links", "Data links"

    def __init__(self, overlays: Overlays) -> None:
        super().__init__(overlays)
        self._ends: np.ndarray = np.zeros((0, 2, 2), np.int64)
        """Per link, per end: (kind 0 node / 1 station, index)."""
        self._colors = np.zeros((0, 2, 3), np.uint8)
        self._stations = np.zeros((0, 3))
        self.unresolved: list[str] = []
        """Link ends that name neither a node nor a station (not drawn)."""

    def segments(self, positions_enu: np.ndarray) -> np.ndarray:
        """(m, 2, 3) current link segments."""
        if len(self._ends) == 0:
            return np.zeros((0, 2, 3), np.float32)
        out = np.zeros((len(self._ends), 2, 3))
        for end in (0, 1):
            kind, idx = self._ends[:, end, 0], self._ends[:, end, 1]
            is_node = kind == 0
            out[is_node, end] = positions_enu[idx[is_node]]
            out[~is_node, end] = self._stations[idx[~is_node]] + (0.0, 0.0, 6.0)
        return out.astype(np.float32)

    def update(self, ctx, snapshot, positions_enu=None) -> None:
        pos = enu_positions(snapshot) if positions_enu is None else positions_enu
        if self.overlays.version != self._drawn_version:
            self._drawn_version = self.overlays.version
            stations = {s.name: k for k, s in enumerate(self.overlays.stations)}
            self._stations = np.array([s.position_enu_m for s in self.overlays.stations], float).reshape(-1, 3)
            ends, quality, self.unresolved = [], [], []
            for e in self.overlays.links:
                a, b = _resolve(e.a, self._node_index, stations), _resolve(e.b, self._node_index, stations)
                if a is None or b is None:
                    self.unresolved.append(e.a if a is None else e.b)
                    continue
                ends.append([[0 if a[0] == "node" else 1, a[1]], [0 if b[0] == "node" else 1, b[1]]])
                quality.append(e.quality)
            self._ends = np.array(ends, np.int64).reshape(-1, 2, 2)
            rgb = quality_rgb(np.array(quality)) if quality else np.zeros((0, 3), np.uint8)
            self._colors = np.repeat(rgb[:, None, :], 2, axis=1)
            self._clear()
            if len(self._ends):
                self.handles.append(
                    ctx.server.scene.add_line_segments(
                        "/overlays/links",
                        self.segments(pos),
                        self._colors,
                        thickness=2.5,
                        thickness_units="screen",
                        visible=self.visible,
                    )
                )
            return
        if self.handles and self.visible:
            self.handles[0].points = self.segments(pos)


class FormationLayer(_OverlayLayer):
    """Formation slots (rings) and each node's offset from its slot (a thin line)."""

    name, label = "formation", "Formation slots"

    def __init__(self, overlays: Overlays) -> None:
        super().__init__(overlays)
        self._slot_nodes = np.zeros(0, np.int64)
        self._slot_pos = np.zeros((0, 3), np.float32)

    def update(self, ctx, snapshot, positions_enu=None) -> None:
        pos = enu_positions(snapshot) if positions_enu is None else positions_enu
        if self.overlays.version != self._drawn_version:
            self._drawn_version = self.overlays.version
            slots = [s for s in self.overlays.slots if s.node_id in self._node_index]
            self._slot_nodes = np.array([self._node_index[s.node_id] for s in slots], np.int64)
            self._slot_pos = np.array([s.position_enu_m for s in slots], np.float32).reshape(-1, 3)
            self._clear()
            if len(slots):
                colors = self._node_colors[self._slot_nodes]
                self.handles.append(
                    ctx.server.scene.add_point_cloud(
                        "/overlays/formation/slots",
                        self._slot_pos,
                        colors,
                        point_size=6.0,
                        point_shape="circle",
                        visible=self.visible,
                    )
                )
                self.handles.append(
                    ctx.server.scene.add_line_segments(
                        "/overlays/formation/errors",
                        self._errors(pos),
                        np.repeat(colors[:, None], 2, 1),
                        thickness=1.0,
                        thickness_units="screen",
                        visible=self.visible,
                    )
                )
            return
        if len(self.handles) == 2 and self.visible:
            self.handles[1].points = self._errors(pos)

    def _errors(self, pos: np.ndarray) -> np.ndarray:
        return np.stack([pos[self._slot_nodes].astype(np.float32), self._slot_pos], axis=1)


def scoreboard_html(snapshot, scenario, scores: tuple[ScoreRow, ...]) -> str:
    """Per camp: nodes active and lost (from the snapshot) and the swarm work's score, if any."""
    from imflysim.sim.node import NodeStatus

    status = np.asarray(snapshot.status)
    by_score = {r.camp: r for r in scores}
    rows = []
    for camp in scenario.camps:
        idx = [info.index for info in snapshot.nodes if info.camp == camp.name]
        if not idx and camp.name not in by_score:
            continue
        lost = int(np.sum(status[idx] != NodeStatus.ACTIVE)) if idx else 0  # crashed, or lost (PX4, worker)
        r = by_score.get(camp.name)
        score = "—" if r is None else f"{r.score:g}"
        note = "" if r is None else html.escape(r.note)
        rows.append(
            f"<tr><td style='color:{camp.color};font-weight:700;padding:0 6px'>{html.escape(camp.name)}</td>"
            f"<td style='padding:0 6px'>{len(idx) - lost}</td><td style='padding:0 6px'>{lost}</td>"
            f"<td style='padding:0 6px;font-weight:700'>{score}</td><td style='padding:0 6px'>{note}</td></tr>"
        )
    head = "".join(f"<th style='text-align:left;padding:0 6px'>{h}</th>" for h in ("Camp", "Up", "Lost", "Score", ""))
    return (
        f"<div class='imfly-scoreboard' style='font-size:0.8em'><table style='border-collapse:collapse'>"
        f"<thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table></div>"
    )
