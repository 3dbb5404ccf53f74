"""The referee service: a viser server on its own port, kept in step with the simulation.

:class:`RefereeService` owns a :class:`viser.ViserServer` and one thread that reads
``runtime.runner.latest`` at :attr:`rate_hz` (20 Hz) and updates the scene — it never
steps JSBSim and never touches nodes; control goes through the Runtime (see
``panel.py``). Autopilot and MAVLink state (node table, HUD, labels, missions,
homes) come from :class:`~imflysim.referee.live.NodeSources`, which reads the
snapshot's autopilot table, ``runtime.mavlink``'s link state and, round-robin, the
autopilot handles. A frame with no new snapshot (paused) sends nothing but the
panel's status — and the mission/home layers when an autopilot's mission or home
changed. viser has no authentication: its own port listens on loopback unless the
server's host is loopback itself (``settings.referee_host``); browsers elsewhere reach
the referee through the API origin's proxy, under the access policy. The port is checked before viser starts, because viser would silently move
to the next free port: a taken port raises :class:`RefereePortInUse`. ``close()``
stops the thread and the server and frees the port.

The same page is served through the API server at ``/referee/`` by
``api/referee_proxy.py``; see docs/referee.md.
"""

from __future__ import annotations

import collections
import logging
import socket
import statistics
import threading
import time
from typing import TYPE_CHECKING

import numpy as np
import viser

from imflysim.errors import IMFlySimError
from imflysim.referee.focus import Focus
from imflysim.referee.hud import Hud
from imflysim.referee.layers import LayerList, SceneContext, VehiclesLayer, default_layers
from imflysim.referee.live import NodeSources
from imflysim.referee.panel import RefereePanel
from imflysim.referee.scene import enu_positions
from imflysim.referee.status import StatusTable
from imflysim.sim.snapshot import Snapshot

if TYPE_CHECKING:
    from imflysim.runtime import Runtime

log = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 20.0


class RefereePortInUse(IMFlySimError):
    """The referee's port is taken (viser would otherwise move to another one)."""

    def __init__(self, host: str, port: int, detail: str = ""):
        self.host, self.port = host, port
        msg = (f"referee port {port} on {host} is already in use{': ' + detail if detail else ''}; "
               "stop whatever holds it or choose another with --referee-port P (0 disables the referee)")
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


OVERVIEW_METRES_PER_SCALE = 100.0
"""Initial vehicle scale: one step of magnification per this many metres of swarm spread."""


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
        self._scenario = None
        self.server.scene.set_up_direction("+z")
        self.layers = layers or default_layers()
        self.focus = Focus(self.server)
        self.status_table = StatusTable()
        self.hud = Hud()
        self.sources = NodeSources(runtime, rate_hz=rate_hz)
        """Autopilot and MAVLink state (``live.py``): table columns, HUD fields, missions, homes."""
        for column in self.sources.columns():
            self.status_table.set_column(column)
        for field in self.sources.hud_fields():
            self.hud.set_field(field)
        self._applied_sources = (-1, -1)
        snapshot = runtime.runner.latest
        labels = self.layers["labels"] if "labels" in self.layers.names() else None
        if labels is not None:
            labels.visible = len(snapshot.nodes) <= labels.AUTO_OFF_ABOVE
        self.panel = RefereePanel(
            self.server, runtime, self.layers, self.focus, self.status_table, self.hud,
            set_vehicle_scale=self._apply_vehicle_scale, frame_stats=self.frame_ms_median,
        )
        if "vehicles" in self.layers.names():
            self._vehicles_layer().on_click = self._clicked
        self.frame()
        self._place_initial_camera(snapshot)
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

    def _context(self) -> SceneContext:
        return SceneContext(self.server, self.runtime.scenario, self.runtime.settings.scenarios_dir)

    def frame_ms_median(self) -> float | None:
        with self._lock:
            samples = list(self._frame_ms)
        return statistics.median(samples) if samples else None

    def set_vehicle_scale(self, scale: float) -> None:
        """Draw vehicles ``scale`` × true size (the panel's slider follows)."""
        self.panel.scale.value = float(scale)  # its callback applies it

    def _apply_vehicle_scale(self, scale: float) -> None:
        with self._lock:
            if self.vehicles is not None:
                self.vehicles.set_scale(scale)

    def _clicked(self, index: int) -> None:
        node_id = self._nodes[index].node_id if self._nodes and index < len(self._nodes) else None
        if node_id is not None:
            self.panel.node.value = node_id  # fires the panel's selection callback

    def _place_initial_camera(self, snapshot: Snapshot) -> None:
        pos = enu_positions(snapshot)
        if len(pos) == 0:
            return
        center = pos.mean(axis=0)
        spread = float(np.ptp(pos[:, :2], axis=0).max()) if len(pos) > 1 else 0.0
        dist = max(40.0, 1.0 * spread)
        self.server.initial_camera.look_at = tuple(center)
        self.server.initial_camera.position = tuple(center + np.array([-0.6, -0.8, 0.5]) * dist)
        # True-scale vehicles are sub-pixel when a kilometre-wide swarm is framed: start
        # magnified so every vehicle is visible (the slider goes back to 1 = true size).
        self.set_vehicle_scale(float(np.clip(round(spread / OVERVIEW_METRES_PER_SCALE), 1.0, 50.0)))

    # -- the frame -------------------------------------------------------------------
    def frame(self, snapshot: Snapshot | None = None) -> bool:
        """Bring the scene up to ``snapshot`` (default: the runner's latest).

        Returns whether anything in the scene changed. Safe to call from any thread.
        """
        snapshot = snapshot or self.runtime.runner.latest
        with self._lock:
            t0 = time.perf_counter()
            rebuilt = snapshot.nodes is not self._nodes
            if rebuilt:
                self.sources.rebuild(snapshot)
            else:
                self.sources.update(snapshot)  # the status table; mission items where they changed
            new_frame = snapshot.frame != self._last_frame
            sources_changed = self._sources_version() != self._applied_sources
            changed = rebuilt or new_frame or sources_changed
            if changed:
                ctx = self._context()
                with self.server.atomic():
                    if rebuilt:
                        for layer in self.layers:
                            layer.rebuild(ctx, snapshot)
                        self.focus.rebuild(snapshot)
                        self._nodes = snapshot.nodes
                    fed = self._apply_sources(ctx, snapshot)
                    if rebuilt:
                        for layer in fed:
                            layer.update(ctx, snapshot)
                    else:
                        for layer in (self.layers if new_frame else fed):
                            layer.update(ctx, snapshot)
                    self.focus.update(snapshot)
                self._last_frame = snapshot.frame
                if not rebuilt:
                    self._frame_ms.append((time.perf_counter() - t0) * 1e3)
            if rebuilt:
                self.panel.on_rebuild(snapshot)
            self.panel.refresh(snapshot)
            return changed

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
