"""The server's cameras: frames on request, from the latest snapshot, rendered in a child process.

Nothing is rendered until someone asks. :meth:`CameraService.frame` finds the node's
camera of the asked kind in the scenario (``groups[i].cameras``) and answers from its
cache when the node's last frame of that kind is of the same camera period
(``floor(time_s · frame_rate_hz)``) of the same run — so any number of clients cost
one render per camera period — else it sends the snapshot to the camera process
(:mod:`imflysim.camera.process`, started at the first request and again if it dies),
which renders, labels and encodes. The service reads snapshots only (never a node
object), and the simulation process never holds an OpenGL context.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

from imflysim.camera.capture import ImageKind, camera_frame_index
from imflysim.camera.process import CameraProcess, RenderRequest
from imflysim.errors import NotFoundError
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR
from imflysim.schema.camera import CameraKind, CameraSpec
from imflysim.schema.scenario import Scenario
from imflysim.sim.snapshot import Snapshot


def camera_of(scenario: Scenario, snapshot: Snapshot, node_id: str, kind: CameraKind) -> tuple[int, CameraSpec]:
    """``(node index, camera spec)``; :class:`NotFoundError` for an unknown node or a node without that camera."""
    try:
        index = snapshot.index_of(node_id)
    except KeyError:
        raise NotFoundError(f"no node {node_id!r} (GET /api/nodes lists them)") from None
    group = snapshot.nodes[index].group
    cameras = next((g.cameras for g in scenario.groups if g.name == group), [])
    for spec in cameras:
        if spec.kind is kind:
            return index, spec
    have = ", ".join(c.kind.value for c in cameras) or "none"
    raise NotFoundError(
        f"node {node_id!r} has no {kind.value} camera (its group {group!r} carries: {have}; "
        f"scenario groups[].cameras, docs/camera.md)"
    )


@dataclass
class CachedFrame:
    """What the service keeps of a node's last frame of one kind: its labels and the PNGs asked for so far."""

    run: int
    camera_frame: int
    describe: dict
    png: dict[ImageKind, bytes] = field(default_factory=dict)
    jpeg: bytes | None = None
    """The preview as JPEG, once asked for."""


class CameraService:
    """Renders nodes' camera frames on request; one per server (``Runtime.cameras``)."""

    def __init__(self, scenarios_dir: Path | None = None, aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR):
        self.scenarios_dir = scenarios_dir
        self.aircraft_dir = aircraft_dir
        self._lock = threading.Lock()
        self._process: CameraProcess | None = None
        self._run = 0
        self._run_scenario: Scenario | None = None
        self._run_nodes: tuple = ()
        self._last_frame = -1
        self._scenario_sent = False
        self._cache: dict[tuple[str, CameraKind], CachedFrame] = {}
        self.renders = 0
        """How many frames the camera process drew (the rest came from a cache)."""
        self._closed = False

    def frame(
        self,
        scenario: Scenario,
        snapshot: Snapshot,
        node_id: str,
        kind: CameraKind,
        image: ImageKind | None = None,
        jpeg: bool = False,
    ) -> CachedFrame:
        """The frame of ``node_id``'s ``kind`` camera at ``snapshot`` (its labels, ``image`` as PNG if asked, and
        with ``jpeg`` its preview as JPEG)."""
        index, spec = camera_of(scenario, snapshot, node_id, kind)
        with self._lock:
            if self._closed:
                raise RuntimeError("the camera service is closed")
            self._follow_run(scenario, snapshot)
            cached = self._cache.get((node_id, kind))
            wanted = camera_frame_index(spec, snapshot.time_s)
            if (
                cached is not None
                and cached.run == self._run
                and cached.camera_frame == wanted
                and (image is None or image in cached.png)
                and (not jpeg or cached.jpeg is not None)
            ):
                return cached
            if self._process is None or not self._process.alive:
                self._process = CameraProcess(self.scenarios_dir, self.aircraft_dir)
                self._scenario_sent = False
            request = RenderRequest(
                run=self._run,
                scenario=None if self._scenario_sent else scenario,
                snapshot=snapshot,
                node_index=index,
                spec=spec,
                images=() if image is None else (image,),
                jpeg=jpeg,
            )
            reply = self._process.render(request)
            self._scenario_sent = True
            self.renders += int(reply.rendered)
            camera_frame = reply.describe["camera_frame"]
            if cached is None or cached.run != self._run or cached.camera_frame != camera_frame:
                cached = CachedFrame(run=self._run, camera_frame=camera_frame, describe=reply.describe)
                self._cache[(node_id, kind)] = cached
            cached.png.update(reply.png)
            if reply.jpeg is not None:
                cached.jpeg = reply.jpeg
            return cached

    def cached(self, node_id: str, kind: CameraKind) -> CachedFrame | None:
        """The last frame of ``node_id``'s ``kind`` camera, if any."""
        with self._lock:
            return self._cache.get((node_id, kind))

    def _follow_run(self, scenario: Scenario, snapshot: Snapshot) -> None:
        """A new scenario, other nodes or time gone back (a reset) start a new run: a new scene, no old frames."""
        if scenario is not self._run_scenario or snapshot.nodes != self._run_nodes or snapshot.frame < self._last_frame:
            self._run += 1
            self._run_scenario, self._run_nodes = scenario, snapshot.nodes
            self._scenario_sent = False
            self._cache.clear()
        self._last_frame = snapshot.frame

    def close(self) -> None:
        with self._lock:
            self._closed = True
            process, self._process = self._process, None
        if process is not None:
            process.close()
