"""The scenario's camera section: the cameras a node group carries (``groups[i].cameras``).

A group carries at most one camera of each :class:`CameraKind` (the REST route names a
node's camera by its kind). Every field has a default from a real part, so ``cameras:
[{kind: eo}, {kind: ir}]`` fits a group with both; the defaults depend on the kind:

- ``eo``: the Raspberry Pi Camera Module 2 (Sony IMX219) at 640×480, 62.2° horizontal
  field of view, 30 Hz (Raspberry Pi camera hardware documentation);
- ``ir``: a FLIR Boson 320 with its 50° lens: 320×256, 60 Hz, NETD < 50 mK, band
  7.5–13.5 µm (FLIR Boson product specifications).

The mount is in the body frame (FRD, metres from the centre of gravity); the gimbal's
pitch and yaw are relative to the body, or — ``stabilized`` (a gimbal's default) — to
the local horizontal with the vehicle's heading. See docs/camera.md.
"""

from __future__ import annotations

import enum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from imflysim.schema.base import Strict


class CameraKind(enum.StrEnum):
    """What a camera sees: visible light (electro-optical) or long-wave infrared (thermal)."""

    EO = "eo"
    IR = "ir"


class Palette(enum.StrEnum):
    """How an infrared camera's 8-bit preview maps temperature to grey."""

    WHITE_HOT = "white-hot"
    BLACK_HOT = "black-hot"


class CameraMount(Strict):
    """Where the camera sits and where it looks."""

    offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Position in the body frame (x forward, y right, z down), metres from the centre of gravity."""
    gimbal_pitch_deg: float = Field(0.0, ge=-90.0, le=90.0)
    """Optical axis above (+) or below (−) the reference plane; −90 looks straight down."""
    gimbal_yaw_deg: float = Field(0.0, ge=-180.0, le=180.0)
    """Optical axis to the right (+) or left (−) of the nose."""
    stabilized: bool = True
    """A stabilised gimbal: pitch and yaw are about the local horizontal and the vehicle's heading (its roll
    and pitch do not move the picture). ``false``: a camera fixed to the airframe."""

    @model_validator(mode="after")
    def _finite_offset(self) -> CameraMount:
        if any(abs(v) > 100.0 for v in self.offset_body_m):
            raise ValueError(f"offset_body_m {self.offset_body_m} is more than 100 m from the centre of gravity")
        return self


class InfraredSpec(Strict):
    """The thermal sensor model of an ``ir`` camera (defaults: FLIR Boson 320)."""

    palette: Palette = Palette.WHITE_HOT
    netd_mk: float = Field(50.0, ge=0.0, le=1000.0)
    """Noise-equivalent temperature difference at a 300 K scene, millikelvin (temporal noise, 1σ)."""
    band_um: tuple[float, float] = (7.5, 13.5)
    """Spectral band, micrometres (long-wave infrared)."""
    blur_sigma_px: float = Field(0.5, ge=0.0, le=5.0)
    """Optical blur: the standard deviation of a Gaussian point-spread function, pixels."""

    @model_validator(mode="after")
    def _band(self) -> InfraredSpec:
        lo, hi = self.band_um
        if not 1.0 <= lo < hi <= 20.0:
            raise ValueError(f"band_um {self.band_um} must be (low, high) with 1 ≤ low < high ≤ 20 µm")
        return self


_DEFAULTS: dict[str, dict[str, Any]] = {
    CameraKind.EO.value: {"width_px": 640, "height_px": 480, "hfov_deg": 62.2, "frame_rate_hz": 30.0},
    CameraKind.IR.value: {"width_px": 320, "height_px": 256, "hfov_deg": 50.0, "frame_rate_hz": 60.0},
}


class CameraSpec(Strict):
    """One camera of every node of a group."""

    kind: CameraKind
    width_px: int = Field(ge=16, le=4096)
    height_px: int = Field(ge=16, le=4096)
    hfov_deg: float = Field(gt=1.0, lt=170.0)
    """Horizontal field of view (a pinhole camera: the vertical one follows from the aspect ratio)."""
    frame_rate_hz: float = Field(gt=0.0, le=240.0)
    """Frames per simulated second: requests within one frame period get the same frame."""
    mount: CameraMount = CameraMount()
    max_range_m: float = Field(20_000.0, ge=10.0, le=200_000.0)
    """Nothing farther is drawn (the far clipping plane)."""
    ir: InfraredSpec | None = None
    """The thermal sensor model; an ``ir`` camera always has one (the defaults when omitted)."""

    @model_validator(mode="before")
    @classmethod
    def _kind_defaults(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        kind = data.get("kind")
        defaults = _DEFAULTS.get(kind.value if isinstance(kind, CameraKind) else str(kind))
        if defaults is None:
            return data  # the kind's own error says what is wrong
        data = {**defaults, **data}
        if data["kind"] == CameraKind.IR and data.get("ir") is None:
            data["ir"] = {}
        return data

    @model_validator(mode="after")
    def _ir_block(self) -> CameraSpec:
        if self.kind is CameraKind.EO and self.ir is not None:
            raise ValueError("ir: only a camera of kind ir takes an ir block")
        return self


def check_cameras(cameras: list[CameraSpec]) -> None:
    """Raise ``ValueError`` unless every kind appears at most once (the REST route names a camera by its kind)."""
    seen: dict[CameraKind, int] = {}
    for k, camera in enumerate(cameras):
        if camera.kind in seen:
            raise ValueError(
                f"cameras[{k}]: a second {camera.kind.value} camera (cameras[{seen[camera.kind]}] is "
                f"one); a group carries at most one camera of each kind"
            )
        seen[camera.kind] = k


# -- REST: what GET /api/nodes/{node_id}/camera/labels answers -------------------------------------------
class CameraLabel(BaseModel):
    """One vehicle a frame shows (ground truth from the renderer's id buffer: occlusion respected)."""

    model_config = ConfigDict(frozen=True)

    node_id: str
    index: int
    camp: str
    vehicle_type: str
    bbox_px: tuple[int, int, int, int]
    """``[x_min, y_min, x_max, y_max]``: pixel edges, origin at the top-left corner, x right, y down."""
    visible_px: int
    """How many pixels show the vehicle."""
    center_px: tuple[float, float] | None
    """Where its centre of gravity projects; ``None`` when it is behind the camera."""
    range_m: float


class CameraIntrinsics(BaseModel):
    model_config = ConfigDict(frozen=True)

    fx: float
    fy: float
    cx: float
    cy: float


class CameraFrameLabels(BaseModel):
    """A camera frame's metadata and its labels."""

    model_config = ConfigDict(frozen=True)

    node_id: str
    kind: CameraKind
    frame: int
    """The snapshot's physics frame the picture shows."""
    time_s: float
    camera_frame: int
    """``floor(time_s · frame_rate_hz)``: the same number for the PNG (header ``X-IMFlySim-Camera-Frame``)."""
    width_px: int
    height_px: int
    intrinsics: CameraIntrinsics
    position_enu_m: tuple[float, float, float]
    """The optical centre in the scenario's local ENU frame."""
    axes_enu: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
    """The image's right, down and forward (optical axis) unit vectors in ENU."""
    sun_elevation_deg: float
    labels: list[CameraLabel]
