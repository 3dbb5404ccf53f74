"""Camera frames in an agent's observation: :class:`CameraFeed`, the node's EO or IR preview as a uint8 array.

The frames come from the cameras' own path (``camera/service.py``): rendered in the camera process from the
snapshot (moderngl on EGL there; this process never holds an OpenGL context), cached per camera period, so a
30 Hz camera under a 50 Hz control period repeats a frame between two of its periods, as a real camera would.
The image is the preview (EO: 8-bit RGB; IR: the 8-bit palette image), decoded from its PNG, shape
``(height_px, width_px, 3)`` or ``(height_px, width_px, 1)``. The node's group must carry a camera of the kind
(scenario ``groups[].cameras``, docs/camera.md). A swarm's feeds share one :class:`CameraService` (one camera
process renders every agent's frames); the feed that made the service closes it.
"""

from __future__ import annotations

import io

import gymnasium
import numpy as np

from imflysim.camera.capture import ImageKind
from imflysim.camera.service import CameraService
from imflysim.schema.camera import CameraKind, CameraSpec
from imflysim.schema.scenario import Scenario
from imflysim.sim.node import NodeInfo
from imflysim.sim.snapshot import Snapshot


def camera_spec(scenario: Scenario, node: NodeInfo, kind: CameraKind, where: str) -> CameraSpec:
    """The node's camera of ``kind``; a ``ValueError`` naming the node and its group's cameras when it has none."""
    group = next(g for g in scenario.groups if g.name == node.group)
    for spec in group.cameras:
        if spec.kind is kind:
            return spec
    have = ", ".join(c.kind.value for c in group.cameras) or "none"
    raise ValueError(
        f"{where}: node {node.node_id!r} has no {kind.value} camera (its group {group.name!r} carries: {have}; "
        "scenario groups[].cameras, docs/camera.md)"
    )


class CameraFeed:
    """One node's camera frames for its observations (see module docstring)."""

    def __init__(
        self, scenario: Scenario, node: NodeInfo, kind: CameraKind, where: str, service: CameraService | None = None
    ):
        """``service``: the camera service to render through (shared by a swarm's feeds); ``None``: one of its own."""
        self.node = node
        self.kind = kind
        self.spec = camera_spec(scenario, node, kind, where)
        channels = 3 if kind is CameraKind.EO else 1
        self.shape = (self.spec.height_px, self.spec.width_px, channels)
        self.space = gymnasium.spaces.Box(0, 255, self.shape, np.uint8)
        self._owns_service = service is None
        self.service = CameraService() if service is None else service

    def frame(self, scenario: Scenario, snapshot: Snapshot) -> np.ndarray:
        """The node's frame at ``snapshot`` (``scenario``: the running simulation's, one object per run)."""
        from PIL import Image

        cached = self.service.frame(scenario, snapshot, self.node.node_id, self.kind, ImageKind.PREVIEW)
        with Image.open(io.BytesIO(cached.png[ImageKind.PREVIEW])) as image:
            array = np.asarray(image.convert("RGB" if self.shape[2] == 3 else "L"), dtype=np.uint8)
        return array.reshape(self.shape).copy()

    def close(self) -> None:
        if self._owns_service:
            self.service.close()
