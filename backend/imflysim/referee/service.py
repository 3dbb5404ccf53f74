"""The referee service: a viser server on its own port, kept in step with the simulation.

:class:`RefereeService` owns a :class:`viser.ViserServer` and one thread that reads
``runtime.runner.latest`` at :attr:`rate_hz` (20 Hz), keeps it in the timeline's
recent past (``timeline.py``) and draws the moment the timeline shows — live, or a
scrubbed or replayed past; in a replay the timeline is the replay runner's (the whole
recording, driven through the runtime like the REST routes); it never steps JSBSim and never touches nodes; control
goes through the Runtime (see ``panel.py``). Every frame it also advances the
camera moves (``camera.py``), declutters each browser's labels (``labels.py``)
and, with the automatic vehicle size, keeps far vehicles :data:`AUTO_MIN_PX` big
on the most recently moved browser's screen. A new node set (a scenario applied, a
restart) re-frames every camera on the swarm. Autopilot and MAVLink state (node table, HUD, labels, missions,
homes) come from :class:`~imflysim.referee.live.NodeSources`, which reads the
snapshot's autopilot table, ``runtime.mavlink``'s link state and, round-robin, the
autopilot handles. A frame with no new snapshot (paused) sends nothing but the
panel's status — and the mission/home layers when an autopilot's mission or home
changed. viser has no authentication: its own port listens on loopback unless the
server's host is loopback itself (``settings.referee_host``); browsers elsewhere reach
the referee through the API origin's proxy, under the access policy. The port is checked before viser starts,
because viser would silently move
to the next free port: a taken port raises :class:`RefereePortInUse`. ``close()``
stops the thread and the server and frees the port.

The same page is served through the API server at ``/referee/`` by
``api/referee_proxy.py``; see docs/referee.md.
"""

from __future__ import annotations

import collections
import logging
import math
import socket
import statistics
import threading
import time
from typing import TYPE_CHECKING

import numpy as np
import viser

from imflysim.errors import IMFlySimError
from imflysim.physics.fdm import FIELD_INDEX
from imflysim.recording.replay import ReplayRunner
from imflysim.referee import camera as cam
from imflysim.referee import ground
from imflysim.referee.camera_pip import CameraPip
from imflysim.referee.datalink_feed import DatalinkFeed
from imflysim.referee.focus import Focus
from imflysim.referee.ghost import EstimateGhostLayer
from imflysim.referee.hud import Hud
from imflysim.referee.labels import LabelsLayer
from imflysim.referee.layers import GroundLayer, Layer, LayerList, SceneContext, VehiclesLayer, default_layers
from imflysim.referee.live import NodeSources
from imflysim.referee.overlays import Overlays, scoreboard_html
from imflysim.referee.panel import RefereePanel
from imflysim.referee.scene import drawn_sizes_m, enu_positions, pick
from imflysim.referee.status import StatusTable
from imflysim.referee.swarm_feed import SwarmFeed
from imflysim.referee.timeline import RecentPast, ReplayTimeline, Timeline
from imflysim.referee.weather import WeatherPanel
from imflysim.schema.scenario import Scenario
from imflysim.sim.simulation import terrain_of
from imflysim.sim.snapshot import Snapshot

if TYPE_CHECKING:
    from imflysim.runtime import Runtime

log = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 20.0


class RefereePortInUse(IMFlySimError):
    """The referee's port is taken (viser would otherwise move to another one)."""

    def __init__(self, host: str, port: int, detail: str = ""):
        self.host, self.port = host, port
        msg = (
            f"referee port {port} on {host} is already in use{': ' + detail if detail else ''}; "
            "stop whatever holds it or choose another with --referee-port P (0 disables the referee)"
        )
        super().__init__(msg)


def check_port_free(host: str, port: int) -> None:
    """Raise :class:`RefereePortInUse` unless ``(host, port)`` can be bound for listening.

    Binds the way asyncio's server does (``SO_REUSEADDR``), so a port in TIME_WAIT
    counts as free, as it will be for viser.
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
            s.listen(1)
        except OSError as exc:
            raise RefereePortInUse(host, port, exc.strerror or str(exc)) from None


AUTO_MIN_PX = 20.0
"""With the automatic vehicle size, a vehicle is drawn at least this many pixels across."""
AUTO_MAX_BOOST = 200.0
PICK_TOLERANCE_PX = 12.0
"""A click this close to a vehicle on screen selects it."""
BOOST_STEP = 1.15
"""Automatic boosts are rounded to powers of this, so small camera moves send nothing."""


def auto_boost(
    view: cam.CameraView, positions_enu: np.ndarray, sizes_m: np.ndarray, min_px: float = AUTO_MIN_PX
) -> np.ndarray:
    """(n,) boost over true size so each vehicle spans at least ``min_px`` on ``view`` (≥ 1, quantised)."""
    depth = np.maximum(view.to_camera(positions_enu)[:, 2], 1e-3)
    true_px = sizes_m * view.focal_px / depth
    boost = np.clip(min_px / np.maximum(true_px, 1e-9), 1.0, AUTO_MAX_BOOST)
    steps = np.ceil(np.log(boost) / np.log(BOOST_STEP))
    return np.minimum(BOOST_STEP**steps, AUTO_MAX_BOOST).astype(np.float32)


class RefereeService:
    """The referee: viser scene + panel, refreshed from the latest snapshot."""

    def __init__(
        self,
        runtime: Runtime,
        *,
        port: int | None = None,
        host: str | None = None,
        rate_hz: float = DEFAULT_RATE_HZ,
        layers: LayerList | None = None,
        start_thread: bool = True,
    ):
        settings = runtime.settings
        self.runtime = runtime
        self.host = host if host is not None else settings.referee_host  # loopback unless the server is
        requested = settings.referee_port if port is None else port
        if requested == 0:
            raise ValueError("referee port 0 means the referee is disabled; do not start the service")
        check_port_free(self.host, requested)
        self.server = viser.ViserServer(host=self.host, port=requested, label="IMFlySim referee", verbose=False)
        if self.server.get_port() != requested:  # lost a race: viser moved on
            actual = self.server.get_port()
            self.server.stop()
            raise RefereePortInUse(self.host, requested, f"taken while starting (viser moved to {actual})")
        self.port = requested
        self.rate_hz = rate_hz
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._frame_ms: collections.deque[float] = collections.deque(maxlen=200)
        self._last_frame = -1
        self._nodes = None
        self._shown: Snapshot | None = None
        """The snapshot drawn last (what a click picks from)."""
        self.server.scene.set_up_direction("+z")
        self.overlays = Overlays()
        """Inputs other subsystems feed (``overlays.py``): stations, jamming, links, slots, scores."""
        self.swarm_feed = SwarmFeed(self.overlays)
        """Formation slots and the scoreboard from the swarm layer (``swarm_feed.py``)."""
        self.layers = layers or default_layers(self.overlays)
        self.datalink_feed = DatalinkFeed()
        """The running data link into :attr:`overlays` (stations, jamming zones, links by quality)."""
        self.focus = Focus()
        self.director = cam.CameraDirector(self.server)
        self.past = RecentPast()
        """The live run's recent past (the live timeline's source; unused in a replay)."""
        runner = runtime.runner
        self.timeline: Timeline | ReplayTimeline = (
            ReplayTimeline(runtime, runner) if isinstance(runner, ReplayRunner) else Timeline(self.past)
        )
        """Which moment is shown: the live run or its recent past, or (a replay) the replay runner's moment."""
        self.status_table = StatusTable()
        self.hud = Hud()
        self.heightmap: ground.Heightmap | None = None
        """Drawn as the ground when set; None: the scenario's terrain heightmap, if it has one (else flat ground)."""
        self._terrain: tuple[Scenario | None, ground.Heightmap | None] = (None, None)
        """The scenario whose terrain was drawn last, and its decimated heightmap (read once per scenario)."""
        self.sources = NodeSources(runtime, rate_hz=rate_hz)
        """Autopilot and MAVLink state (``live.py``): table columns, HUD fields, missions, homes."""
        for column in self.sources.columns():
            self.status_table.set_column(column)
        for field in self.sources.hud_fields():
            self.hud.set_field(field)
        self._applied_sources = (-1, -1)
        self._fixed_boost: float | None = None
        """The vehicle size chosen in the panel: a boost over true size, or None for automatic."""
        self._sizes_m = np.zeros(0, np.float32)
        self._scene_radius_m = 1000.0
        self._camera_stamps: dict[int, float] = {}
        self.panel = RefereePanel(
            self.server,
            runtime,
            self.layers,
            self.focus,
            self.status_table,
            self.hud,
            self.timeline,
            set_vehicle_size=self.set_vehicle_size,
            go_camera=self.go_camera,
            frame_stats=self.frame_ms_median,
        )
        self.panel.scoreboard = lambda snap: scoreboard_html(snap, self.runtime.scenario, self.overlays.scores)
        self.weather = WeatherPanel(self.server.gui, runtime)
        """The Weather folder: the running simulation's wind, gusts and turbulence (``weather.py``)."""
        self.camera_pip = CameraPip(self.server.gui, runtime, self.focus)
        """The Camera folder: the selected node's camera as a picture-in-picture (``camera_pip.py``)."""
        self.server.scene.on_click()(self._scene_clicked)
        self.server.on_client_disconnect(self._forget_client)
        self.frame()
        self._thread: threading.Thread | None = None
        if start_thread:
            self._thread = threading.Thread(target=self._loop, name="imflysim-referee", daemon=True)
            self._thread.start()
        log.info("referee on http://%s:%d", self.host, self.port)

    # -- accessors -----------------------------------------------------------------
    def _vehicles_layer(self) -> VehiclesLayer:
        return self.layers["vehicles"]  # type: ignore[return-value]

    @property
    def vehicles(self):
        """The :class:`~imflysim.referee.scene.VehicleBatches` (for tests and benches)."""
        return self._vehicles_layer().batches if "vehicles" in self.layers.names() else None

    def _labels_layer(self) -> LabelsLayer | None:
        layer = self.layers["labels"] if "labels" in self.layers.names() else None
        return layer if isinstance(layer, LabelsLayer) else None

    def _context(self) -> SceneContext:
        return SceneContext(
            self.server,
            self.runtime.scenario,
            self.runtime.settings.scenarios_dir,
            past=self.timeline.source,
            heightmap=self.heightmap if self.heightmap is not None else self._scenario_terrain(),
        )

    def _scenario_terrain(self) -> ground.Heightmap | None:
        """The runtime's scenario's heightmap as the referee draws it (``None``: flat terrain)."""
        scenario = self.runtime.scenario
        if self._terrain[0] is not scenario:
            terrain = terrain_of(scenario)
            drawn = None if terrain is None else ground.from_terrain(terrain, scenario.origin.alt_m)
            self._terrain = (scenario, drawn)
        return self._terrain[1]

    def _forget_client(self, client) -> None:
        with self._lock:
            self._camera_stamps.pop(client.client_id, None)

    def frame_ms_median(self) -> float | None:
        with self._lock:
            samples = list(self._frame_ms)
        return statistics.median(samples) if samples else None

    def set_vehicle_size(self, boost: float | None) -> None:
        """Draw vehicles ``boost`` × their true size, or (None) enlarge far ones automatically."""
        if boost is not None and not (np.isfinite(boost) and boost > 0):
            raise ValueError(f"vehicle size boost must be a positive number or None (automatic), got {boost!r}")
        with self._lock:
            self._fixed_boost = None if boost is None else float(boost)
            if boost is not None and self.vehicles is not None and self.vehicles.nodes is not None:
                self.vehicles.set_boost(float(boost))

    def go_camera(self, preset: cam.CameraPreset) -> None:
        """Move every browser's camera to ``preset`` (smoothly, over the next frames)."""
        self.director.go(preset)

    def _clicked(self, index: int) -> None:
        node_id = self._nodes[index].node_id if self._nodes and index < len(self._nodes) else None
        if node_id is not None:
            self.panel.node.value = node_id  # fires the panel's selection callback

    def _scene_clicked(self, event) -> None:
        """A click in the 3D view: select the vehicle under it (see ``scene.pick``)."""
        if event.ray_origin is None or event.ray_direction is None:
            return
        with self._lock:
            batches = self.vehicles
            shown = self._shown
            if batches is None or shown is None or batches.nodes is not shown.nodes:
                return
            radii = 0.5 * self._sizes_m * batches.boost
            view = cam.CameraView.of_client(event.client.camera)
            tolerance = math.atan(PICK_TOLERANCE_PX / view.focal_px) if view is not None else math.radians(1.0)
            index = pick(batches.drawn_positions(), radii, event.ray_origin, event.ray_direction, tolerance)
        if index is not None:
            self._clicked(index)

    def _reframe(self, snapshot: Snapshot) -> None:
        """Overview and top-down poses for this node set; new browsers open on the overview and
        connected ones move there."""
        pos = enu_positions(snapshot)
        if len(pos) == 0:
            return
        ground_layer = self.layers["ground"] if "ground" in self.layers.names() else None
        half_width = ground_layer.half_width_m if isinstance(ground_layer, GroundLayer) else 3000.0
        self._scene_radius_m = float(half_width)
        overview = cam.frame_points(pos, scene_radius_m=half_width)
        top = cam.frame_points(
            pos, azimuth_deg=0.0, elevation_deg=cam.TOP_DOWN_ELEVATION_DEG, scene_radius_m=half_width
        )
        self.director.set_targets(overview, top)
        self.director.apply_initial(overview)
        distance = float(np.linalg.norm(overview.look_at - overview.position))
        near, far = ground.fog_range(distance, half_width)
        self.server.scene.configure_fog(near, far, color=ground.HORIZON_RGB)
        self.director.go(cam.CameraPreset.OVERVIEW)

    def _primary_view(self) -> cam.CameraView | None:
        """The camera of the browser that moved last (None: no browser has reported one)."""
        best, best_t = None, -1.0
        for client in self.server.get_clients().values():
            try:
                stamp = client.camera.update_timestamp
            except AssertionError:
                continue
            if stamp > best_t:
                view = cam.CameraView.of_client(client.camera)
                if view is not None:
                    best, best_t = view, stamp
        return best

    def _cameras_moved(self) -> bool:
        stamps = {}
        for cid, client in self.server.get_clients().items():
            try:
                stamps[cid] = client.camera.update_timestamp
            except AssertionError:
                continue
        moved = stamps != self._camera_stamps
        self._camera_stamps = stamps
        return moved

    def _apply_boost(self, pos: np.ndarray, view: cam.CameraView | None) -> None:
        batches = self.vehicles
        if batches is None or batches.nodes is None or self._fixed_boost is not None:
            return
        if view is None:
            initial = self.server.initial_camera
            view = cam.CameraView.looking(initial.position, initial.look_at, float(initial.fov))
        boost = auto_boost(view, pos, self._sizes_m)
        if len(boost) != len(batches.boost) or not np.array_equal(boost, batches.boost):
            batches.set_boost(boost)

    def _selected_state(self, snapshot: Snapshot, pos: np.ndarray) -> tuple[np.ndarray | None, float | None, float]:
        index = self.focus.selected
        if index is None or index >= len(pos):
            return None, None, 2.0
        yaw = float(snapshot.states[index, FIELD_INDEX["yaw_rad"]])
        batches = self.vehicles
        size = float(self._sizes_m[index]) if index < len(self._sizes_m) else 2.0
        if batches is not None and index < len(batches.boost):
            size *= float(batches.boost[index])
        return pos[index], yaw, size

    # -- the frame -------------------------------------------------------------------
    def frame(self, snapshot: Snapshot | None = None) -> bool:
        """Bring the scene up to the moment the timeline shows, given the live ``snapshot``
        (default: the runner's latest), which joins the recent past.

        Returns whether anything in the scene changed. Safe to call from any thread.
        """
        latest = snapshot or self.runtime.runner.latest
        try:
            self.datalink_feed.feed(self.overlays, self.runtime.datalink, latest.time_s)
        except Exception:  # the data link's view must never stop the referee
            log.exception("referee: data-link feed failed")
        with self._lock:
            t0 = time.perf_counter()
            if self.timeline.live_available:
                self.past.record(latest)
            shown = self.timeline.current(latest)
            self._shown = shown
            rebuilt = shown.nodes is not self._nodes
            if rebuilt:
                self.sources.rebuild(shown)
            else:
                self.sources.update(shown)  # the status table; mission items where they changed
            new_frame = shown.frame != self._last_frame
            sources_changed = self._sources_version() != self._applied_sources
            cameras_moved = self._cameras_moved()
            changed = rebuilt or new_frame or sources_changed
            if new_frame:
                self.swarm_feed.update(self.runtime, shown, latest)
            ctx = self._context()
            with self.server.atomic():
                if rebuilt:
                    for layer in self.layers:
                        layer.rebuild(ctx, shown)
                    self.focus.rebuild(shown)
                    self._nodes = shown.nodes
                    self._sizes_m = drawn_sizes_m(shown.nodes)
                    if self._fixed_boost is not None and self.vehicles is not None:
                        self.vehicles.set_boost(self._fixed_boost)  # the chosen size holds for a new node set
                    self._reframe(shown)
                # else (a new snapshot, no rebuild) every layer's update below draws the ghosts
                self._feed_ghosts(ctx, shown, redraw=rebuilt or not new_frame)
                if changed:
                    fed = self._apply_sources(ctx, shown)
                    if rebuilt:
                        for layer in fed:
                            layer.update(ctx, shown)
                    else:
                        for layer in self.layers if new_frame else fed:
                            if layer.name != "labels":
                                layer.update(ctx, shown)
                for layer in self.layers:  # what a layer drew from was still arriving: it draws the moment again
                    if isinstance(layer, Layer) and layer.stale(ctx):
                        layer.update(ctx, shown)
                pos = enu_positions(shown)
                view = self._primary_view()
                if changed or cameras_moved:
                    self._apply_boost(pos, view)
                labels = self._labels_layer()
                if labels is not None:
                    labels.selected = self.focus.selected
                    batches = self.vehicles
                    if batches is not None and len(batches.boost) == len(self._sizes_m):
                        labels.lift_m = 0.6 * self._sizes_m * batches.boost + 0.5 + batches.lifts_m(shown)
                    if changed or cameras_moved:
                        labels.update(ctx, shown, view)
                node_pos, yaw, size = self._selected_state(shown, pos)
                self.director.update(node_pos, yaw, size, self._scene_radius_m)
            if changed:
                self._last_frame = shown.frame
                if not rebuilt:
                    self._frame_ms.append((time.perf_counter() - t0) * 1e3)
            if rebuilt:
                self.panel.on_rebuild(shown)
            self.panel.refresh(shown)
            self.weather.refresh()
            self.camera_pip.refresh(shown)
            return changed

    def _feed_ghosts(self, ctx: SceneContext, snapshot: Snapshot, redraw: bool) -> None:
        """The estimate ghosts follow the selected node and the vehicles' drawn size. A new selection or size
        is drawn at once when ``redraw`` (this frame's layer updates will not draw the ghosts: a rebuild, or no
        new snapshot), so a paused referee, or a frame that only changed a mission, still shows it."""
        batches = self.vehicles
        for name in ("ghost", "ghosts"):
            layer = self.layers[name] if name in self.layers.names() else None
            if not isinstance(layer, EstimateGhostLayer):
                continue
            scales = batches.scales() if batches is not None else layer.scales
            lifts = batches.lifts_m(snapshot) if batches is not None else layer.lifts_m
            moved = (
                layer.selected != self.focus.selected
                or not np.array_equal(scales, layer.scales)
                or not np.array_equal(lifts, layer.lifts_m)
            )
            layer.scales, layer.lifts_m = scales, lifts
            layer.selected = self.focus.selected
            if moved and redraw:
                layer.update(ctx, snapshot)

    def _sources_version(self) -> tuple[int, int]:
        return self.sources.missions_version, self.sources.homes_version

    def _apply_sources(self, ctx: SceneContext, snapshot: Snapshot) -> list:
        """Hand changed missions and homes to their layers; returns the layers fed."""
        missions_v, homes_v = self._sources_version()
        names = self.layers.names()
        fed = []
        if missions_v != self._applied_sources[0] and "missions" in names:
            paths = self.sources.mission_paths(snapshot.origin, ctx.scenario.terrain_elevation_m)
            layer = self.layers["missions"]
            layer.set_paths({i: p for i, (p, _) in paths.items()}, {i: w for i, (_, w) in paths.items()})
            fed.append(layer)
        if homes_v != self._applied_sources[1] and "homes" in names:
            layer = self.layers["homes"]
            layer.set_homes(self.sources.home_enu(snapshot.origin))
            fed.append(layer)
        self._applied_sources = (missions_v, homes_v)
        return fed

    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.perf_counter()
        while not self._stop.is_set():
            try:
                self.frame()
            except Exception:  # the referee must never take the server down
                log.exception("referee frame failed")
            next_t += period
            delay = next_t - time.perf_counter()
            if delay < 0:
                next_t = time.perf_counter()
                delay = 0
            self._stop.wait(delay)

    def close(self) -> None:
        """Stop the thread and the viser server; the port is free afterwards."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.server.stop()
