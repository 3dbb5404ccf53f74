"""Where a camera is and how it projects: its pose from a node's state and its mount, and the pinhole model.

A :class:`CameraView` is a pinhole camera (square pixels, principal point at the image
centre, pixel ``(0, 0)`` the top-left corner, ``u`` right and ``v`` down) at a position
in the scenario's local frame, as east-north-up metres (the referee's frame; the
snapshot's ``ned_m`` re-ordered). Its axes (right, down, forward) come from the node's
attitude and the mount (docs/camera.md): a body-fixed camera turns with the airframe;
a stabilised gimbal keeps only the heading. The renderer and the labels use the same
:meth:`CameraView.project`, so a label's projected centre is where the pixel is drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imflysim.schema.camera import CameraMount, CameraSpec

NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Re-expresses a NED vector in ENU (and back: it is its own inverse)."""
NEAR_M = 0.25
"""The near clipping plane."""


def rotation_ned_from_frd(quat_wxyz: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotation matrices body(FRD)→NED from (…, 4) quaternions, w first."""
    q = np.asarray(quat_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def mount_rotation_ned(mount: CameraMount, quat_wxyz: np.ndarray, yaw_rad: float) -> np.ndarray:
    """The camera's "look frame" (x optical axis, y right, z down: an FRD body looking along x) in NED."""
    gimbal = _rot_z(math.radians(mount.gimbal_yaw_deg)) @ _rot_y(math.radians(mount.gimbal_pitch_deg))
    base = _rot_z(yaw_rad) if mount.stabilized else rotation_ned_from_frd(quat_wxyz)
    return base @ gimbal


@dataclass(frozen=True, eq=False)
class CameraView:
    """A pinhole camera in the scenario's local ENU frame."""

    width_px: int
    height_px: int
    hfov_deg: float
    position_enu_m: np.ndarray
    """(3,) the optical centre."""
    axes_enu: np.ndarray
    """(3, 3) columns: the image's right, down and forward (optical axis) directions in ENU."""
    max_range_m: float

    @property
    def focal_px(self) -> float:
        return self.width_px / 2.0 / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def intrinsics(self) -> dict[str, float]:
        f = self.focal_px
        return {"fx": f, "fy": f, "cx": self.width_px / 2.0, "cy": self.height_px / 2.0}

    def camera_coordinates(self, points_enu: np.ndarray) -> np.ndarray:
        """(n, 3) points as (right, down, forward) metres from the optical centre."""
        return (np.asarray(points_enu, dtype=float) - self.position_enu_m) @ self.axes_enu

    def project(self, points_enu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 2) pixel coordinates ``(u, v)`` and (n,) forward distance; points behind have non-finite ``u, v``."""
        c = self.camera_coordinates(points_enu)
        fwd = c[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            f = self.focal_px
            uv = np.stack([self.width_px / 2.0 + f * c[:, 0] / fwd, self.height_px / 2.0 + f * c[:, 1] / fwd], axis=1)
        uv[fwd <= 0] = np.nan
        return uv, fwd

    def view_matrix(self) -> np.ndarray:
        """OpenGL view rotation (x right, y up, z backwards) for camera-relative ENU points."""
        right, down, fwd = self.axes_enu[:, 0], self.axes_enu[:, 1], self.axes_enu[:, 2]
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = right, -down, -fwd
        return m

    def projection_matrix(self) -> np.ndarray:
        """OpenGL projection with this camera's focal length (principal point at the centre)."""
        f, n, far = self.focal_px, NEAR_M, self.max_range_m
        m = np.zeros((4, 4))
        m[0, 0] = 2.0 * f / self.width_px
        m[1, 1] = 2.0 * f / self.height_px
        m[2, 2] = -(far + n) / (far - n)
        m[2, 3] = -2.0 * far * n / (far - n)
        m[3, 2] = -1.0
        return m


def camera_view(spec: CameraSpec, position_ned_m: np.ndarray, quat_wxyz: np.ndarray, yaw_rad: float) -> CameraView:
    """The view of a camera of ``spec`` on a vehicle at ``position_ned_m`` (scenario frame) with that attitude."""
    body = rotation_ned_from_frd(quat_wxyz)
    optical_ned = np.asarray(position_ned_m, dtype=float) + body @ np.asarray(spec.mount.offset_body_m, dtype=float)
    look = mount_rotation_ned(spec.mount, quat_wxyz, yaw_rad)  # columns: forward, right, down (NED)
    axes_enu = NED_TO_ENU @ look[:, [1, 2, 0]]
    return CameraView(
        width_px=spec.width_px,
        height_px=spec.height_px,
        hfov_deg=spec.hfov_deg,
        position_enu_m=NED_TO_ENU @ optical_ned,
        axes_enu=axes_enu,
        max_range_m=spec.max_range_m,
    )
