"""The referee's layer list: everything drawn in the 3D view, each toggleable.

A :class:`Layer` owns a few scene nodes under its own root and is told when the node
set changes (:meth:`Layer.rebuild`, after a scenario load or restart) and when a new
snapshot arrives (:meth:`Layer.update`, inside ``server.atomic()``). The stock list
(:func:`default_layers`): ground grid (and the scenario's map image), vehicles,
labels (node id · mode), trails, mission paths and waypoints, home positions (the last
two fed from the autopilots by the service, see ``live.py``). Later subsystems
(datalink edges, formation slots) add their own :class:`Layer` to the same
:class:`LayerList` and get a checkbox in the panel for free.

Costs that shape the design (bench/referee_frame.py): every scene node is one
message per update, so per-vehicle nodes (labels) are refreshed round-robin with a
per-frame budget, and trails are one line-segment node redrawn at most once a second.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import viser

from imflysim.autopilot.status import MODE_NAMES
from imflysim.referee.scene import VehicleBatches, _slug, camp_colors, enu_positions
from imflysim.schema.scenario import Scenario
from imflysim.sim.node import NodeStatus
from imflysim.sim.snapshot import Snapshot

log = logging.getLogger(__name__)


@dataclass
class SceneContext:
    """What layers may read besides the snapshot."""

    server: viser.ViserServer
    scenario: Scenario
    scenarios_dir: Path

    @property
    def ground_z_m(self) -> float:
        """Terrain height in the ENU frame (z = 0 is the origin's ``alt_m``)."""
        return self.scenario.terrain_elevation_m - self.scenario.origin.alt_m


class Layer:
    """One toggleable thing in the 3D view."""

    name: str = ""
    label: str = ""
    default_visible: bool = True

    def __init__(self) -> None:
        self.visible = self.default_visible

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        """A new node set (scenario applied, restart): recreate scene nodes."""

    def update(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        """A new snapshot (called inside ``server.atomic()``)."""

    def set_visible(self, visible: bool) -> None:
        self.visible = bool(visible)
        self._apply_visible()

    def _apply_visible(self) -> None:
        for handle in self._handles():
            handle.visible = self.visible

    def _handles(self) -> list:
        return []


class LayerList:
    """The ordered layers; the panel shows one checkbox per entry."""

    def __init__(self, layers: list[Layer]):
        self._layers: dict[str, Layer] = {}
        for layer in layers:
            self.add(layer)

    def add(self, layer: Layer) -> None:
        if layer.name in self._layers:
            raise ValueError(f"layer {layer.name!r} exists already")
        self._layers[layer.name] = layer

    def __getitem__(self, name: str) -> Layer:
        return self._layers[name]

    def __iter__(self):
        return iter(list(self._layers.values()))

    def __len__(self) -> int:
        return len(self._layers)

    def names(self) -> list[str]:
        return list(self._layers)


# -- ground -------------------------------------------------------------------------


def _nice_size(extent_m: float) -> float:
    """Grid width: at least 1 km, ~3× the swarm's extent, a round number of 100 m."""
    return max(1000.0, math.ceil(3.0 * extent_m / 100.0) * 100.0)


class GridLayer(Layer):
    """Ground grid (10 m cells, 100 m sections), the origin's axes, the map image."""

    name, label = "grid", "Ground grid & map"

    def __init__(self) -> None:
        super().__init__()
        self._nodes: list = []

    def _handles(self) -> list:
        return self._nodes

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        for h in self._nodes:
            h.remove()
        self._nodes = []
        pos = enu_positions(snapshot)
        extent = float(np.abs(pos[:, :2]).max()) if len(pos) else 0.0
        width = _nice_size(extent)
        z = ctx.ground_z_m
        scene = ctx.server.scene
        self._nodes.append(
            scene.add_grid(
                "/ground/grid",
                width=width,
                height=width,
                plane="xy",
                cell_size=10.0,
                section_size=100.0,
                cell_color=(205, 205, 205),
                section_color=(140, 140, 140),
                fade_distance=3.0 * width,
                position=(0.0, 0.0, z),
                visible=self.visible,
            )
        )
        self._nodes.append(
            scene.add_frame("/ground/origin", axes_length=20.0, axes_radius=0.5, position=(0.0, 0.0, z),
                            visible=self.visible)
        )
        map_spec = ctx.scenario.environment.map
        if map_spec is not None:
            image = _load_image(ctx.scenarios_dir / map_spec.image)
            if image is not None:
                self._nodes.append(
                    scene.add_image("/ground/map", image, map_spec.width_m, map_spec.height_m,
                                    position=(0.0, 0.0, z - 0.05), visible=self.visible)
                )


def _load_image(path: Path) -> np.ndarray | None:
    try:
        import imageio.v3 as iio

        return np.asarray(iio.imread(path))
    except Exception as exc:  # a broken map image must not stop the referee
        log.warning("map image %s not shown: %s", path, exc)
        return None


# -- vehicles ------------------------------------------------------------------------


class VehiclesLayer(Layer):
    """The vehicles themselves (batched meshes, see ``scene.py``)."""

    name, label = "vehicles", "Vehicles"

    def __init__(self) -> None:
        super().__init__()
        self.batches: VehicleBatches | None = None
        self.on_click = None
        """``fn(node_index)`` when a vehicle is clicked."""

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if self.batches is None:
            self.batches = VehicleBatches(ctx.server)
            self.batches.set_visible(self.visible)
            if self.on_click is not None:
                self.batches.on_click(self.on_click)
        self.batches.rebuild(snapshot)

    def update(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        assert self.batches is not None
        self.batches.update(snapshot)

    def _apply_visible(self) -> None:
        if self.batches is not None:
            self.batches.set_visible(self.visible)


# -- labels --------------------------------------------------------------------------


def label_text(snapshot: Snapshot, index: int) -> str:
    """``node id · mode`` (the mode from the snapshot's autopilot table, when it has one)."""
    info = snapshot.nodes[index]
    text = info.node_id
    table = snapshot.autopilot
    if table is not None and index < len(table.mode) and table.mode[index] >= 0:
        text += f" · {MODE_NAMES[int(table.mode[index])]}"
    if snapshot.status[index] == NodeStatus.CRASHED:
        text += " (crashed)"
    return text


class LabelsLayer(Layer):
    """Labels: node id and flight mode. One scene node per vehicle, so refreshed round-robin:
    at most :attr:`per_frame` labels move per frame (each costs ~50 µs)."""

    name, label = "labels", "Labels"
    LABEL_HEIGHT_M = 2.0
    AUTO_OFF_ABOVE = 100
    """Default off for swarms larger than this (the panel shows the checkbox)."""

    def __init__(self, per_frame: int = 40) -> None:
        super().__init__()
        self.per_frame = per_frame
        self.handles: list = []
        self._texts: list[str] = []
        self._cursor = 0
        self._snapshot_nodes = None

    def _handles(self) -> list:
        return self.handles

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        self._clear()
        self._snapshot_nodes = snapshot.nodes
        if self.visible:
            self._create(ctx, snapshot)

    def _clear(self) -> None:
        for h in self.handles:
            h.remove()
        self.handles, self._texts, self._cursor = [], [], 0

    def _create(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        pos = enu_positions(snapshot)
        for info in snapshot.nodes:
            text = label_text(snapshot, info.index)
            self.handles.append(
                ctx.server.scene.add_label(
                    f"/labels/{_slug(info.node_id)}",
                    text,
                    position=pos[info.index] + (0.0, 0.0, self.LABEL_HEIGHT_M),
                    anchor="bottom-center",
                    font_screen_scale=0.8,
                )
            )
            self._texts.append(text)

    def update(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if not self.visible:
            return
        if not self.handles and snapshot.nodes:
            self._create(ctx, snapshot)
            return
        n = len(self.handles)
        pos = enu_positions(snapshot)
        for _ in range(min(self.per_frame, n)):
            i = self._cursor
            self._cursor = (self._cursor + 1) % n
            handle = self.handles[i]
            handle.position = pos[i] + (0.0, 0.0, self.LABEL_HEIGHT_M)
            text = label_text(snapshot, i)
            if text != self._texts[i]:
                handle.text = text
                self._texts[i] = text

    def _apply_visible(self) -> None:
        if not self.visible:
            self._clear()  # hidden labels cost nothing; they are recreated when shown


# -- trails --------------------------------------------------------------------------


class TrailsLayer(Layer):
    """Where each vehicle was over the last :attr:`seconds` of simulated time.

    Positions are sampled every :attr:`sample_period_s` of sim time; the whole layer is
    one line-segment node, redrawn at most :attr:`redraw_hz` times a wall second.
    """

    name, label = "trails", "Trails"

    def __init__(self, seconds: float = 30.0, sample_period_s: float = 1.0, redraw_hz: float = 1.0) -> None:
        super().__init__()
        self.seconds = seconds
        self.sample_period_s = sample_period_s
        self.redraw_hz = redraw_hz
        self.k = max(2, int(round(seconds / sample_period_s)) + 1)
        self._buf = np.zeros((0, self.k, 3), np.float32)
        self._count = 0
        self._next_sample_s = 0.0
        self._last_draw = 0.0
        self._dirty = False
        self._colors = np.zeros((0, 3), np.uint8)
        self.handle = None

    def _handles(self) -> list:
        return [self.handle] if self.handle is not None else []

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if self.handle is not None:
            self.handle.remove()
            self.handle = None
        n = len(snapshot.nodes)
        self._buf = np.zeros((n, self.k, 3), np.float32)
        self._count = 0
        self._next_sample_s = snapshot.time_s
        self._colors = camp_colors(snapshot.nodes)
        self._sample(snapshot)

    def _sample(self, snapshot: Snapshot) -> None:
        self._buf = np.roll(self._buf, -1, axis=1)
        self._buf[:, -1] = enu_positions(snapshot)
        self._count = min(self._count + 1, self.k)
        self._next_sample_s = snapshot.time_s + self.sample_period_s
        self._dirty = True

    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """``(points (m, 2, 3), colors (m, 2, 3))`` of the current trails."""
        c = self._count
        if c < 2 or len(self._buf) == 0:
            return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
        pts = self._buf[:, -c:]
        seg = np.stack([pts[:, :-1], pts[:, 1:]], axis=2).reshape(-1, 2, 3)
        colors = np.repeat(self._colors[:, None, None, :], c - 1, axis=1)
        colors = np.broadcast_to(colors, (len(pts), c - 1, 2, 3)).reshape(-1, 2, 3)
        return seg, np.ascontiguousarray(colors)

    def update(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if snapshot.time_s + 1e-9 >= self._next_sample_s:
            self._sample(snapshot)
        if not self.visible or not self._dirty:
            return
        now = time.monotonic()
        if now - self._last_draw < 1.0 / self.redraw_hz:
            return
        self._last_draw = now
        self._dirty = False
        points, colors = self.segments()
        if len(points) == 0:
            return
        if self.handle is None or self.handle.points.shape != points.shape:
            if self.handle is not None:
                self.handle.remove()
            self.handle = ctx.server.scene.add_line_segments(
                "/trails", points, colors, thickness=2.0, thickness_units="screen"
            )
        else:
            self.handle.points = points

    def _apply_visible(self) -> None:
        if self.handle is not None:
            self.handle.visible = self.visible
        self._dirty = True


# -- missions ------------------------------------------------------------------------


class MissionsLayer(Layer):
    """Each node's mission path and waypoints (ENU), as the autopilots hold them.

    The service feeds it from ``live.NodeSources`` (each autopilot's
    ``mission_items()``, re-read when they change) through :meth:`set_paths`; the
    layer redraws (two scene nodes for the whole swarm) only after a change.
    """

    name, label = "missions", "Mission paths & waypoints"

    def __init__(self) -> None:
        super().__init__()
        self._paths: dict[int, np.ndarray] = {}
        self._waypoints: dict[int, np.ndarray] | None = None
        self._dirty = False
        self._nodes: list = []
        self._colors = np.zeros((0, 3), np.uint8)

    def _handles(self) -> list:
        return self._nodes

    def set_paths(self, paths: dict[int, np.ndarray], waypoints: dict[int, np.ndarray] | None = None) -> None:
        """Node index → (k, 3) ENU path vertices in order, and optionally node index →
        (m, 3) waypoint markers (default: the path's vertices); replaces what is shown."""
        self._paths = {int(i): np.asarray(p, np.float32).reshape(-1, 3) for i, p in paths.items()}
        self._waypoints = None if waypoints is None else {
            int(i): np.asarray(p, np.float32).reshape(-1, 3) for i, p in waypoints.items()}
        self._dirty = True

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        self._colors = camp_colors(snapshot.nodes)
        self._paths, self._waypoints = {}, None
        self._dirty = True

    def update(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if not self._dirty:
            return
        self._dirty = False
        for h in self._nodes:
            h.remove()
        self._nodes = []
        paths = {i: p for i, p in self._paths.items() if 0 <= i < len(self._colors) and len(p)}
        if not paths:
            return
        segs = [np.stack([p[:-1], p[1:]], axis=1) for p in paths.values() if len(p) > 1]
        seg_colors = [np.repeat(self._colors[i][None, None], len(p) - 1, 0).repeat(2, 1)
                      for i, p in paths.items() if len(p) > 1]
        scene = ctx.server.scene
        if segs:
            self._nodes.append(scene.add_line_segments(
                "/missions/paths", np.concatenate(segs), np.concatenate(seg_colors),
                thickness=1.5, thickness_units="screen", visible=self.visible))
        marks = paths if self._waypoints is None else {
            i: p for i, p in self._waypoints.items() if 0 <= i < len(self._colors) and len(p)}
        if not marks:
            return
        points = np.concatenate(list(marks.values()))
        colors = np.concatenate([np.repeat(self._colors[i][None], len(p), 0) for i, p in marks.items()])
        self._nodes.append(scene.add_point_cloud(
            "/missions/waypoints", points, colors, point_size=3.0, point_shape="diamond", visible=self.visible))


# -- homes ---------------------------------------------------------------------------


class HomesLayer(Layer):
    """Home positions, camp-coloured: each autopilot's home (``status().home``, fed
    through :meth:`set_homes`), or where the node started, on the ground, until its
    autopilot has set one (and for nodes without an autopilot)."""

    name, label = "homes", "Home positions"
    LIFT_M = 0.1
    """Drawn this far above the home (or the ground) so it is not hidden in the grid."""

    def __init__(self) -> None:
        super().__init__()
        self.handle = None
        self.points = np.zeros((0, 3), np.float32)
        self._dirty = False

    def set_homes(self, homes: dict[int, np.ndarray]) -> None:
        """Node index → home (ENU, metres); other nodes keep their start point."""
        if not homes:
            return
        pts = np.array(self.points)
        for i, p in homes.items():
            if 0 <= i < len(pts):
                pts[i] = np.asarray(p, np.float32) + (0.0, 0.0, self.LIFT_M)
        if not np.array_equal(pts, self.points):
            self.points = pts
            self._dirty = True

    def update(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if self._dirty and self.handle is not None:
            self.handle.points = self.points
        self._dirty = False

    def _handles(self) -> list:
        return [self.handle] if self.handle is not None else []

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if self.handle is not None:
            self.handle.remove()
            self.handle = None
        pos = enu_positions(snapshot).astype(np.float32)
        pos[:, 2] = ctx.ground_z_m + self.LIFT_M
        self.points = pos
        self._dirty = False
        if len(pos):
            self.handle = ctx.server.scene.add_point_cloud(
                "/homes", pos, camp_colors(snapshot.nodes), point_size=1.5, point_shape="circle",
                visible=self.visible)


def default_layers() -> LayerList:
    """The stock layers, in drawing-list order."""
    return LayerList([GridLayer(), VehiclesLayer(), LabelsLayer(), TrailsLayer(), MissionsLayer(), HomesLayer()])
