"""One camera frame of one node: render, sense, label — and the frame's images as PNG.

:func:`capture` puts the parts together for a node's camera at a snapshot: its view
(:mod:`~imflysim.camera.view`), the world (:mod:`~imflysim.camera.scene`), the
renderer, for ``ir`` the sensor model (:func:`~imflysim.camera.thermal.sense`, its noise
seeded from the scenario seed, the node and the camera frame number, so a frame is the
same every time it is made), and the labels from the id buffer. A :class:`CameraFrame`
holds the images and the labels; :meth:`CameraFrame.png` encodes one of its images, :meth:`CameraFrame.jpeg`
its preview (what a stream to a browser sends when bandwidth matters more than exact pixels).
"""

from __future__ import annotations

import enum
import io
import math
from dataclasses import dataclass

import numpy as np

from imflysim.camera import thermal
from imflysim.camera.labels import VehicleLabel, labels_from_ids
from imflysim.camera.renderer import Renderer
from imflysim.camera.scene import SceneSource
from imflysim.camera.view import CameraView, camera_view
from imflysim.schema.camera import CameraKind, CameraSpec
from imflysim.sim.snapshot import FIELD_INDEX, Snapshot

JPEG_QUALITY = 85
"""The preview's JPEG quality (Pillow's scale, 1–95)."""
DEPTH_PNG_M_PER_COUNT = 0.1
"""The depth PNG's unit: decimetres (0 = sky, nothing within range; saturates at 6,553.5 m)."""


class ImageEncoding(enum.StrEnum):
    """How an image travels: PNG (lossless, every image) or JPEG (lossy, the 8-bit preview only)."""

    PNG = "png"
    JPEG = "jpeg"


class ImageKind(enum.StrEnum):
    """Which image of a frame: what a person sees (EO colour or the IR palette), IR temperatures, or range."""

    PREVIEW = "preview"
    RADIOMETRIC = "radiometric"
    """16-bit grey, brightness temperature in centikelvin (``ir`` only)."""
    DEPTH = "depth"
    """16-bit grey, range from the optical centre in decimetres."""


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """A rendered frame of one node's camera, its labels and where it was taken."""

    node_id: str
    kind: CameraKind
    frame: int
    """The snapshot's physics frame."""
    time_s: float
    camera_frame: int
    """``floor(time_s · frame_rate_hz)``: frames of one camera period are one frame."""
    view: CameraView
    image: np.ndarray
    """EO: (H, W, 3) uint8 sRGB; IR: (H, W) uint8 preview in the camera's palette."""
    radiometric_ck: np.ndarray | None
    """IR: (H, W) uint16 brightness temperature, centikelvin."""
    range_m: np.ndarray
    """(H, W) float32 distance of what each pixel shows, 0 for the sky."""
    labels: tuple[VehicleLabel, ...]
    sun_elevation_deg: float

    @property
    def width_px(self) -> int:
        return self.view.width_px

    @property
    def height_px(self) -> int:
        return self.view.height_px

    def image_array(self, which: ImageKind = ImageKind.PREVIEW) -> np.ndarray:
        if which is ImageKind.PREVIEW:
            return self.image
        if which is ImageKind.RADIOMETRIC:
            if self.radiometric_ck is None:
                raise ValueError(f"an {self.kind.value} camera has no radiometric image (only ir)")
            return self.radiometric_ck
        counts = np.rint(self.range_m / DEPTH_PNG_M_PER_COUNT)
        return np.clip(counts, 0, 65535).astype(np.uint16)

    def png(self, which: ImageKind = ImageKind.PREVIEW) -> bytes:
        """The image as PNG: 8-bit RGB (EO) or grey (IR preview), 16-bit grey (radiometric, depth)."""
        from PIL import Image

        array = self.image_array(which)
        image = Image.fromarray(np.ascontiguousarray(array))  # uint16 arrays become 16-bit grey (I;16)
        out = io.BytesIO()
        image.save(out, format="PNG", compress_level=1)
        return out.getvalue()

    def jpeg(self) -> bytes:
        """The preview as JPEG (RGB for EO, grey for the IR palette), quality :data:`JPEG_QUALITY`."""
        from PIL import Image

        out = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(self.image)).save(out, format="JPEG", quality=JPEG_QUALITY)
        return out.getvalue()

    def describe(self) -> dict:
        """The frame's metadata and labels as plain data (the REST labels body, a dataset's record)."""
        return {
            "node_id": self.node_id,
            "kind": self.kind.value,
            "frame": self.frame,
            "time_s": self.time_s,
            "camera_frame": self.camera_frame,
            "width_px": self.width_px,
            "height_px": self.height_px,
            "intrinsics": self.view.intrinsics,
            "position_enu_m": [float(v) for v in self.view.position_enu_m],
            "axes_enu": [[float(v) for v in row] for row in self.view.axes_enu.T],
            "sun_elevation_deg": self.sun_elevation_deg,
            "labels": [label.as_dict() for label in self.labels],
        }


def camera_frame_index(spec: CameraSpec, time_s: float) -> int:
    return int(math.floor(time_s * spec.frame_rate_hz + 1e-9))


_KIND_SEED = {CameraKind.EO: 0, CameraKind.IR: 1}


def capture(
    renderer: Renderer, source: SceneSource, snapshot: Snapshot, node_index: int, spec: CameraSpec
) -> CameraFrame:
    """Render ``spec`` on node ``node_index`` at ``snapshot`` (its own vehicle is not drawn)."""
    world = source.world(snapshot)
    yaw = float(snapshot.states[node_index, FIELD_INDEX["yaw_rad"]])
    view = camera_view(spec, snapshot.ned_m[node_index], snapshot.quat_wxyz[node_index], yaw)
    band = spec.ir.band_um if spec.ir is not None else (7.5, 13.5)
    raw = renderer.render(view, world, spec.kind, exclude_index=node_index, band_um=band)
    index = camera_frame_index(spec, snapshot.time_s)
    radiometric = None
    if spec.kind is CameraKind.IR:
        rng = np.random.default_rng([source.scenario.seed, node_index, index, _KIND_SEED[spec.kind]])
        assert spec.ir is not None, "an IR camera has its ir block (schema default)"
        sensed = thermal.sense(raw.picture, spec.ir, rng)
        image, radiometric = sensed.preview, sensed.radiometric_ck
    else:
        image = raw.picture
    labels = labels_from_ids(raw.ids, view, world, snapshot.nodes)
    return CameraFrame(
        node_id=snapshot.nodes[node_index].node_id,
        kind=spec.kind,
        frame=snapshot.frame,
        time_s=snapshot.time_s,
        camera_frame=index,
        view=view,
        image=image,
        radiometric_ck=radiometric,
        range_m=raw.range_m,
        labels=tuple(labels),
        sun_elevation_deg=world.sun.elevation_deg,
    )
