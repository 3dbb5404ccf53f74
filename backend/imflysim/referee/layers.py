"""The referee's layer list: everything drawn in the 3D view, each toggleable.

A :class:`Layer` owns a few scene nodes under its own root and is told when the node
set changes (:meth:`Layer.rebuild`, after a scenario load or restart) and when a new
snapshot arrives (:meth:`Layer.update`, inside ``server.atomic()``). The stock list
(:func:`default_layers`): the ground (textured, the scenario's map image, the sky),
the grid, vehicles, labels (``labels.py``: decluttered per browser), trails, mission
paths and waypoints, home positions (the last two fed from the autopilots by the
service, see ``live.py``), and the overlays other subsystems feed (``overlays.py``:
ground stations, jamming zones, data links, formation slots). A new layer is a
:class:`Layer` added to the same :class:`LayerList`; it gets a checkbox in the panel.

Costs that shape the design (bench/referee_frame.py): every scene node is one
message per update, so nothing is one node per vehicle when it changes every frame;
trails are one line-segment node redrawn at most once a second.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import viser

from imflysim.referee import ground
from imflysim.referee.ghost import EstimateGhostLayer
from imflysim.referee.labels import LabelsLayer
from imflysim.referee.overlays import DataLinksLayer, FormationLayer, GroundStationsLayer, JammingLayer, Overlays
from imflysim.referee.scene import VehicleBatches, camp_colors, enu_positions
from imflysim.referee.timeline import SnapshotSource
from imflysim.schema.scenario import Scenario
from imflysim.sim.snapshot import Snapshot

log = logging.getLogger(__name__)


@dataclass
class SceneContext:
    """What layers may read besides the snapshot."""

    server: viser.ViserServer
    scenario: Scenario
    scenarios_dir: Path
    past: SnapshotSource | None = None
    """The timeline's source of past snapshots (trails are drawn from it)."""
    heightmap: ground.Heightmap | None = None
    """The scenario's terrain, when one exists (the sensors work's schema); None: flat."""
    extras: dict = field(default_factory=dict)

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

    def stale(self, ctx: SceneContext) -> bool:
        """Whether the layer wants :meth:`update` again for the moment already drawn (what it drew from was still
        arriving then and has arrived since)."""
        return False

    def set_visible(self, visible: bool) -> None:
        self.visible = bool(visible)
        self._apply_visible()

    def _apply_visible(self) -> None:
        """Show or hide the layer's scene nodes. Called from viser's GUI thread while the referee thread may be
        replacing them: a node removed meanwhile is skipped (its replacement is made with :attr:`visible`,
        which is already set)."""
        for handle in list(self._handles()):
            try:
                handle.visible = self.visible
            except RuntimeError:  # viser: "Cannot assign to 'visible' on a removed …Handle"
                continue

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


def _swarm_extent_m(snapshot: Snapshot) -> float:
    pos = enu_positions(snapshot)
    return float(np.abs(pos[:, :2]).max()) if len(pos) else 0.0


def _nice_size(extent_m: float) -> float:
    """Grid width: at least 1 km, ~3× the swarm's extent, a round number of 100 m."""
    return max(1000.0, float(np.ceil(3.0 * extent_m / 100.0) * 100.0))


class GroundLayer(Layer):
    """The ground: a generated field texture (tiled) under the scenario's map image, and the terrain
    heightmap textured over it when ``ctx.heightmap`` is set; the sky and the haze (fog)."""

    name, label = "ground", "Ground & map"
    FIELD_DROP_M = 0.6
    """The field texture lies this far below the terrain height, the map image half as far:
    apart enough for the depth buffer at kilometre distances."""

    def __init__(self) -> None:
        super().__init__()
        self._nodes: list = []
        self.half_width_m = ground.MIN_GROUND_HALF_WIDTH_M

    def _handles(self) -> list:
        return self._nodes

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        for h in self._nodes:
            h.remove()
        self._nodes = []
        self.half_width_m = ground.ground_half_width_m(_swarm_extent_m(snapshot))
        z = ctx.ground_z_m
        scene = ctx.server.scene
        if ctx.heightmap is not None:
            mesh = ground.terrain_mesh(ctx.heightmap, ground.field_texture())
            self._nodes.append(
                scene.add_mesh_trimesh(
                    "/ground/terrain", mesh, cast_shadow=False, receive_shadow=False, visible=self.visible
                )
            )
            z = min(z, float(np.min(ctx.heightmap.heights_m)))  # the flat field beyond it, below its lowest point
        # An unlit image plane: a lit, fogged full-screen surface is what a software-rendering
        # browser spends its time on.
        cells = max(4, int(round(2 * self.half_width_m / ground.FIELD_PATCH_M)))
        field = ground.field_texture(ground.FIELD_TEXTURE_PX, cells=cells)
        side = 2 * self.half_width_m
        self._nodes.append(
            scene.add_image(
                "/ground/field",
                field,
                side,
                side,
                format="jpeg",
                jpeg_quality=85,
                position=(0.0, 0.0, z - self.FIELD_DROP_M),
                cast_shadow=False,
                receive_shadow=False,
                visible=self.visible,
            )
        )
        map_spec = ctx.scenario.environment.map
        if map_spec is not None:
            image = _load_image(ctx.scenarios_dir / map_spec.image)
            if image is not None:
                self._nodes.append(
                    scene.add_image(
                        "/ground/map",
                        image,
                        map_spec.width_m,
                        map_spec.height_m,
                        position=(0.0, 0.0, z - self.FIELD_DROP_M / 2),
                        cast_shadow=False,
                        receive_shadow=False,
                        visible=self.visible,
                    )
                )
        scene.set_background_image(ground.sky_gradient(), format="png")


class GridLayer(Layer):
    """Light lines on the ground every 100 m over the swarm's area, and the origin's axes.

    Drawn as one line-segment node: viser's own grid lays an opaque plane of its own
    over the ground texture.
    """

    name, label = "grid", "Grid (100 m)"
    SPACING_M = 100.0
    RGB = (236, 240, 228)

    def __init__(self) -> None:
        super().__init__()
        self._nodes: list = []

    def _handles(self) -> list:
        return self._nodes

    @classmethod
    def lines(cls, half_width_m: float, z: float) -> np.ndarray:
        """(m, 2, 3) grid segments over a square of ``half_width_m``, every :attr:`SPACING_M`."""
        k = int(np.ceil(half_width_m / cls.SPACING_M))
        ticks = np.arange(-k, k + 1) * cls.SPACING_M
        w = k * cls.SPACING_M
        east = [((x, -w, z), (x, w, z)) for x in ticks]
        north = [((-w, y, z), (w, y, z)) for y in ticks]
        return np.array(east + north, np.float32)

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        for h in self._nodes:
            h.remove()
        self._nodes = []
        half = _nice_size(_swarm_extent_m(snapshot)) / 2
        z = ctx.ground_z_m
        scene = ctx.server.scene
        self._nodes.append(
            scene.add_line_segments(
                "/ground/grid",
                self.lines(half, z + 0.05),
                self.RGB,
                thickness=1.0,
                thickness_units="screen",
                visible=self.visible,
            )
        )
        self._nodes.append(
            scene.add_frame(
                "/ground/origin", axes_length=20.0, axes_radius=0.5, position=(0.0, 0.0, z), visible=self.visible
            )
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

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if self.batches is None:
            self.batches = VehicleBatches(ctx.server)
            self.batches.set_visible(self.visible)
        self.batches.rebuild(snapshot)

    def update(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        assert self.batches is not None
        self.batches.update(snapshot)

    def _apply_visible(self) -> None:
        if self.batches is not None:
            self.batches.set_visible(self.visible)


# -- trails --------------------------------------------------------------------------


class TrailsLayer(Layer):
    """Where each vehicle was over the last :attr:`seconds` of simulated time before the moment shown.

    Drawn from the timeline's past (``ctx.past``), sampled every :attr:`sample_period_s`
    of sim time, so a scrubbed view shows the trails of that moment; segments fade
    from the camp colour towards the horizon haze with age. The whole layer is one
    line-segment node, redrawn at most :attr:`redraw_hz` times a wall second (at once
    when the moment shown jumps, e.g. a scrub). A replay's past reads its blocks off the
    referee thread (``recording/replay.py`` PrefetchedPast): the trails drawn while some are
    still coming are partial, and the layer is :meth:`stale` until they have come.
    """

    name, label = "trails", "Trails"
    FADE_TO = np.array(ground.HORIZON_RGB, float)

    def __init__(self, seconds: float = 30.0, sample_period_s: float = 1.0, redraw_hz: float = 1.0) -> None:
        super().__init__()
        self.seconds = seconds
        self.sample_period_s = sample_period_s
        self.redraw_hz = redraw_hz
        self._last_draw = -1e9
        self._drawn_time_s: float | None = None
        self._drew_partial = False
        """The last draw lacked samples the past was still reading."""
        self._colors = np.zeros((0, 3), np.uint8)
        self._points = np.zeros((0, 2, 3), np.float32)
        self._seg_colors = np.zeros((0, 2, 3), np.uint8)
        self.handle = None

    def _handles(self) -> list:
        return [self.handle] if self.handle is not None else []

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if self.handle is not None:
            self.handle.remove()
            self.handle = None
        self._colors = camp_colors(snapshot.nodes)
        self._points = np.zeros((0, 2, 3), np.float32)
        self._seg_colors = np.zeros((0, 2, 3), np.uint8)
        self._drawn_time_s = None
        self._last_draw = -1e9

    def stale(self, ctx: SceneContext) -> bool:
        return self.visible and self._drew_partial and not (ctx.past is not None and ctx.past.pending)

    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """``(points (m, 2, 3), colors (m, 2, 3))`` of the trails last drawn."""
        return self._points, self._seg_colors

    def compute(self, past: SnapshotSource | None, snapshot: Snapshot) -> tuple[np.ndarray, np.ndarray]:
        """The trails ending at ``snapshot``: (points (m, 2, 3), colours (m, 2, 3))."""
        t = snapshot.time_s
        samples = (
            []
            if past is None
            else [
                s
                for s in past.between(t - self.seconds, t, self.sample_period_s)
                if s.nodes is snapshot.nodes and s.time_s < t - 1e-9
            ]
        )
        samples.append(snapshot)
        c = len(samples)
        n = len(snapshot.nodes)
        if c < 2 or n == 0:
            return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
        pts = np.stack([enu_positions(s) for s in samples], axis=1).astype(np.float32)  # (n, c, 3)
        seg = np.stack([pts[:, :-1], pts[:, 1:]], axis=2).reshape(-1, 2, 3)
        ages = np.array([t - s.time_s for s in samples]) / max(self.seconds, 1e-9)  # 1 oldest … 0 now
        fade = np.clip(np.stack([ages[:-1], ages[1:]], axis=1), 0.0, 1.0)[None, :, :, None] * 0.85  # (1, c-1, 2, 1)
        base = self._colors[:, None, None, :].astype(float) if len(self._colors) == n else np.full((n, 1, 1, 3), 200.0)
        colors = base * (1 - fade) + self.FADE_TO * fade
        return seg, np.ascontiguousarray(colors.reshape(-1, 2, 3).astype(np.uint8))

    def update(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if not self.visible:
            return
        now = time.monotonic()
        jumped = self._drawn_time_s is None or abs(snapshot.time_s - self._drawn_time_s) > 2 * self.sample_period_s
        completing = self.stale(ctx)
        if not jumped and not completing and now - self._last_draw < 1.0 / self.redraw_hz:
            return
        if not completing and self._drawn_time_s is not None and abs(snapshot.time_s - self._drawn_time_s) < 1e-9:
            return
        self._last_draw = now
        self._drawn_time_s = snapshot.time_s
        self._points, self._seg_colors = self.compute(ctx.past, snapshot)
        self._drew_partial = ctx.past is not None and ctx.past.pending
        points, colors = self._points, self._seg_colors
        if len(points) == 0:
            if self.handle is not None:
                self.handle.remove()
                self.handle = None
            return
        if self.handle is None or self.handle.points.shape != points.shape:
            if self.handle is not None:
                self.handle.remove()
            self.handle = ctx.server.scene.add_line_segments(
                "/trails", points, colors, thickness=2.0, thickness_units="screen", visible=self.visible
            )
        else:
            self.handle.points = points
            self.handle.colors = colors

    def _apply_visible(self) -> None:
        if self.handle is not None:
            self.handle.visible = self.visible
        self._drawn_time_s = None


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
        self._waypoints = (
            None
            if waypoints is None
            else {int(i): np.asarray(p, np.float32).reshape(-1, 3) for i, p in waypoints.items()}
        )
        self._dirty = True

    def rebuild(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        self._colors = camp_colors(snapshot.nodes)
        self._paths, self._waypoints = {}, None
        self._dirty = True

    def update(self, ctx: SceneContext, snapshot: Snapshot) -> None:
        if not self._dirty:
            return
        self._dirty = False
        old, self._nodes = self._nodes, []  # the GUI thread sees the new list from here on
        for h in old:
            h.remove()
        paths = {i: p for i, p in self._paths.items() if 0 <= i < len(self._colors) and len(p)}
        if not paths:
            return
        segs = [np.stack([p[:-1], p[1:]], axis=1) for p in paths.values() if len(p) > 1]
        seg_colors = [
            np.repeat(self._colors[i][None, None], len(p) - 1, 0).repeat(2, 1) for i, p in paths.items() if len(p) > 1
        ]
        scene = ctx.server.scene
        if segs:
            self._nodes.append(
                scene.add_line_segments(
                    "/missions/paths",
                    np.concatenate(segs),
                    np.concatenate(seg_colors),
                    thickness=1.5,
                    thickness_units="screen",
                    visible=self.visible,
                )
            )
        marks = (
            paths
            if self._waypoints is None
            else {i: p for i, p in self._waypoints.items() if 0 <= i < len(self._colors) and len(p)}
        )
        if not marks:
            return
        points = np.concatenate(list(marks.values()))
        colors = np.concatenate([np.repeat(self._colors[i][None], len(p), 0) for i, p in marks.items()])
        self._nodes.append(
            scene.add_point_cloud(
                "/missions/waypoints", points, colors, point_size=3.0, point_shape="diamond", visible=self.visible
            )
        )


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
        if ctx.heightmap is None:
            pos[:, 2] = ctx.ground_z_m + self.LIFT_M
        else:
            pos[:, 2] = [ctx.heightmap.height_at(float(e), float(n)) + self.LIFT_M for e, n in pos[:, :2]]
        self.points = pos
        self._dirty = False
        if len(pos):
            self.handle = ctx.server.scene.add_point_cloud(
                "/homes", pos, camp_colors(snapshot.nodes), point_size=1.5, point_shape="circle", visible=self.visible
            )


def default_layers(overlays: Overlays | None = None) -> LayerList:
    """The stock layers, in drawing-list order; the overlay layers read ``overlays``."""
    overlays = overlays if overlays is not None else Overlays()
    return LayerList(
        [
            GroundLayer(),
            GridLayer(),
            VehiclesLayer(),
            EstimateGhostLayer(),
            EstimateGhostLayer(all_nodes=True),
            LabelsLayer(),
            TrailsLayer(),
            MissionsLayer(),
            HomesLayer(),
            GroundStationsLayer(overlays),
            JammingLayer(overlays),
            DataLinksLayer(overlays),
            FormationLayer(overlays),
        ]
    )
