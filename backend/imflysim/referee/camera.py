"""The referee's cameras: what a browser's camera sees, framing the swarm, presets, smooth moves.

A :class:`CameraView` is one browser's camera as viser reports it (pose in OpenCV
convention — x right, y down, z forward — vertical field of view, canvas size); it
projects world (ENU) points to pixels, which is what the label declutter, the size
boost and the tests use.

:func:`frame_points` places a camera so every given point lands inside a screen
region (the part of the canvas the panel does not cover), as close as that allows:
for a fixed viewing direction the camera's position is a small linear program (each
point inside four frustum planes), solved by bisection on the distance along the
view axis; the lateral position then centres the points. :class:`CameraPreset`
names the views the panel offers (overview, top-down, follow a node, chase a node);
:class:`CameraDirector` moves every connected browser's camera to a preset smoothly
(eased over :data:`TRANSITION_S`, one pose per referee frame) and keeps following
the node in the follow and chase presets. A user can still orbit after an overview
or top-down move and while following; the chase view is held behind the node.

Near and far planes are set from the scene's size (viser's default far plane is
1 km, which cut the default scenario's ground off at the grid's edge).
"""

from __future__ import annotations

import enum
import math
import threading
import time
from dataclasses import dataclass

import numpy as np
import viser

TRANSITION_S = 0.8
"""Duration of a camera move between presets."""
OVERVIEW_ELEVATION_DEG = 32.0
"""How far the overview looks down."""
OVERVIEW_AZIMUTH_DEG = 20.0
"""Overview direction of view, clockwise from north (the camera stands south-south-west)."""
TOP_DOWN_ELEVATION_DEG = 89.0
"""Straight down (one degree off, so north stays up on screen)."""
MIN_FRAMING_DISTANCE_M = 25.0
FRAME_MARGIN = 0.08
"""Fraction of the free screen region kept empty on each side when framing."""
PANEL_WIDTH_PX = 420.0
"""Width of viser's control panel, which floats over the right of the canvas."""
TOP_RESERVED_PX = 60.0
"""Kept clear at the top of the canvas (viser's notices, the title bar)."""
LEFT_RESERVED_PX = 80.0
"""Kept clear on the left (viser's axes gizmo sits in the bottom-left corner)."""
DEFAULT_IMAGE_SIZE = (1280, 800)
"""(width, height) assumed before a browser has reported its canvas."""
DEFAULT_FOV_RAD = math.radians(55.0)
CHASE_BACK_M, CHASE_UP_M, CHASE_AHEAD_M = 14.0, 5.0, 20.0
"""Chase camera offset for a 2 m vehicle; scaled with the drawn vehicle size."""
FOLLOW_OFFSET_M = np.array([-25.0, -25.0, 15.0])
"""Camera position relative to the node when following starts (south-west, above)."""


class CameraPreset(enum.Enum):
    OVERVIEW = "Overview"
    TOP_DOWN = "Top-down"
    FOLLOW = "Follow node"
    CHASE = "Chase node"

    @property
    def needs_node(self) -> bool:
        return self in (CameraPreset.FOLLOW, CameraPreset.CHASE)


@dataclass(frozen=True)
class CameraPose:
    """Where a camera is and what it looks at (world ENU, metres), and its clip planes."""

    position: np.ndarray
    look_at: np.ndarray
    near_m: float = 0.1
    far_m: float = 5000.0

    def lerp(self, other: CameraPose, t: float) -> CameraPose:
        return CameraPose(
            self.position + (other.position - self.position) * t,
            self.look_at + (other.look_at - self.look_at) * t,
            other.near_m,
            other.far_m,
        )


def _quat_to_matrix(wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = (float(c) for c in wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class CameraView:
    """A camera as a browser reports it: ``R_world_camera`` (OpenCV axes), position, fov, canvas."""

    position: np.ndarray
    rotation: np.ndarray
    """(3, 3): columns are the camera's right, down and forward axes in the world."""
    fov_y_rad: float
    width_px: int
    height_px: int

    @classmethod
    def of_client(cls, camera: viser.CameraHandle) -> CameraView | None:
        """The view of a connected browser (None until it has reported its camera)."""
        try:
            position, wxyz, fov = np.array(camera.position), np.array(camera.wxyz), float(camera.fov)
            width, height = int(camera.image_width), int(camera.image_height)
        except AssertionError:  # viser: no camera message from this client yet
            return None
        if width <= 0 or height <= 0:
            return None
        return cls(position, _quat_to_matrix(wxyz), fov, width, height)

    @classmethod
    def looking(
        cls, position, look_at, fov_y_rad: float = DEFAULT_FOV_RAD, size: tuple[int, int] = DEFAULT_IMAGE_SIZE
    ) -> CameraView:
        """The view of a camera at ``position`` looking at ``look_at`` with +z up (as viser orients it)."""
        position, look_at = np.asarray(position, float), np.asarray(look_at, float)
        forward = look_at - position
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, (0.0, 0.0, 1.0))
        if np.linalg.norm(right) < 1e-9:
            right = np.array([1.0, 0.0, 0.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return cls(position, np.stack([right, down, forward], axis=1), fov_y_rad, size[0], size[1])

    def same_as(self, other: CameraView | None) -> bool:
        return (
            other is not None
            and self.width_px == other.width_px
            and self.height_px == other.height_px
            and self.fov_y_rad == other.fov_y_rad
            and float(np.abs(self.position - other.position).max()) < 1e-3
            and float(np.abs(self.rotation - other.rotation).max()) < 1e-6
        )

    @property
    def focal_px(self) -> float:
        return (self.height_px / 2) / math.tan(self.fov_y_rad / 2)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) points in camera axes (x right, y down, z forward)."""
        return (np.asarray(points, float).reshape(-1, 3) - self.position) @ self.rotation

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(pixels (n, 2), depth_m (n,))``; points behind the camera get NaN pixels."""
        c = self.to_camera(points)
        z = c[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            px = np.stack(
                [self.width_px / 2 + self.focal_px * c[:, 0] / z, self.height_px / 2 + self.focal_px * c[:, 1] / z],
                axis=1,
            )
        px[z <= 1e-6] = np.nan
        return px, z

    def in_view(self, points: np.ndarray, region: tuple[float, float, float, float] | None = None) -> np.ndarray:
        """Per point: in front of the camera and inside ``region`` (x0, y0, x1, y1 px; default the canvas)."""
        x0, y0, x1, y1 = region or (0.0, 0.0, float(self.width_px), float(self.height_px))
        px, z = self.project(points)
        with np.errstate(invalid="ignore"):
            return (z > 0) & (px[:, 0] >= x0) & (px[:, 0] <= x1) & (px[:, 1] >= y0) & (px[:, 1] <= y1)


def free_region(width_px: int, height_px: int) -> tuple[float, float, float, float]:
    """The part of the canvas that viser's panel does not cover (x0, y0, x1, y1 px)."""
    right = width_px - PANEL_WIDTH_PX if width_px > 2.2 * PANEL_WIDTH_PX else float(width_px)
    return min(LEFT_RESERVED_PX, width_px / 8), min(TOP_RESERVED_PX, height_px / 8), right, float(height_px)


def view_basis(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """(3, 3) columns right, down, forward of a camera looking along azimuth (from north,
    clockwise) and down by ``elevation_deg``, world +z up."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    forward = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), -math.sin(el)])
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(forward, right), forward], axis=1)


def clip_planes(distance_m: float, scene_radius_m: float) -> tuple[float, float]:
    """Near and far planes for a camera ``distance_m`` from its target in a scene of that radius."""
    far = max(2000.0, 2.5 * (distance_m + scene_radius_m))
    near = float(np.clip(distance_m / 2000.0, 0.05, 5.0))
    return near, far


def frame_points(
    points: np.ndarray,
    azimuth_deg: float = OVERVIEW_AZIMUTH_DEG,
    elevation_deg: float = OVERVIEW_ELEVATION_DEG,
    fov_y_rad: float = DEFAULT_FOV_RAD,
    size: tuple[int, int] = DEFAULT_IMAGE_SIZE,
    region: tuple[float, float, float, float] | None = None,
    margin: float = FRAME_MARGIN,
    min_distance_m: float = MIN_FRAMING_DISTANCE_M,
    scene_radius_m: float = 0.0,
) -> CameraPose:
    """The closest camera looking along (azimuth, elevation) that sees every point inside ``region``.

    ``region`` defaults to :func:`free_region`; ``margin`` of it stays empty on each side.
    """
    pts = np.asarray(points, float).reshape(-1, 3)
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise ValueError(f"frame_points needs finite points, got {len(pts)} of them")
    width, height = size
    x0, y0, x1, y1 = region or free_region(width, height)
    f = (height / 2) / math.tan(fov_y_rad / 2)
    dx, dy = (x1 - x0) * margin, (y1 - y0) * margin
    # tangent-space bounds of the region: x_c / z_c in [a_lo, a_hi], y_c / z_c in [b_lo, b_hi]
    a_lo, a_hi = (x0 + dx - width / 2) / f, (x1 - dx - width / 2) / f
    b_lo, b_hi = (y0 + dy - height / 2) / f, (y1 - dy - height / 2) / f
    basis = view_basis(azimuth_deg, elevation_deg)
    local = pts @ basis  # (right, down, forward) coordinates of each point
    px, py, pz = local[:, 0], local[:, 1], local[:, 2]

    def lateral(w: float) -> tuple[float, float, float, float]:
        """Feasible camera right/down coordinates (u, v) for camera forward coordinate ``w``."""
        z = pz - w
        u_lo, u_hi = float(np.max(px - a_hi * z)), float(np.min(px - a_lo * z))
        v_lo, v_hi = float(np.max(py - b_hi * z)), float(np.min(py - b_lo * z))
        return u_lo, u_hi, v_lo, v_hi

    def feasible(w: float) -> bool:
        u_lo, u_hi, v_lo, v_hi = lateral(w)
        return u_lo <= u_hi and v_lo <= v_hi and float(np.min(pz - w)) > 0

    extent = float(np.ptp(local, axis=0).max()) + 1.0
    hi = float(pz.min()) - min_distance_m  # at least this far behind the nearest point
    lo = hi - 4.0 * extent / min(a_hi - a_lo, b_hi - b_lo) - 10.0
    while not feasible(lo):
        lo -= 2.0 * (hi - lo)
    if not feasible(hi):
        for _ in range(60):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
        w = lo
    else:
        w = hi
    u_lo, u_hi, v_lo, v_hi = lateral(w)
    u, v = (u_lo + u_hi) / 2, (v_lo + v_hi) / 2
    position = basis @ np.array([u, v, w])
    depth = float(np.median(pz) - w)
    look_at = position + basis[:, 2] * depth
    near, far = clip_planes(depth, max(scene_radius_m, extent))
    return CameraPose(position, look_at, near, far)


def chase_pose(node_pos: np.ndarray, yaw_rad: float, size_m: float, scene_radius_m: float) -> CameraPose:
    """Behind and above a node along its heading (``yaw_rad`` from north, clockwise), looking ahead of it."""
    k = max(1.0, size_m / 2.0)
    heading = np.array([math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    position = node_pos - heading * CHASE_BACK_M * k + np.array([0.0, 0.0, CHASE_UP_M * k])
    look_at = node_pos + heading * CHASE_AHEAD_M * k
    near, far = clip_planes(CHASE_BACK_M * k, scene_radius_m)
    return CameraPose(position, look_at, near, far)


def _ease(t: float) -> float:
    t = min(max(t, 0.0), 1.0)
    return t * t * (3 - 2 * t)


class _Move:
    """One client's camera move in progress."""

    def __init__(self, start: CameraPose, started_s: float):
        self.start = start
        self.started_s = started_s


class CameraDirector:
    """Moves every connected browser's camera to the chosen preset, smoothly (see module docstring).

    Presets that need a node (follow, chase) read it from the caller each frame through
    :meth:`update`; the overview and top-down targets are given by :meth:`set_targets`
    (the service recomputes them on a scenario change).
    """

    def __init__(self, server: viser.ViserServer, transition_s: float = TRANSITION_S):
        self._server = server
        self._lock = threading.Lock()
        self.transition_s = transition_s
        self.preset = CameraPreset.OVERVIEW
        self.targets: dict[CameraPreset, CameraPose] = {}
        self._moves: dict[int, _Move] = {}
        self._pending = False
        self._last_node_pos: np.ndarray | None = None
        self._chase_yaw: float | None = None
        self.moves_sent = 0
        """Camera poses sent to browsers (for tests and the bench)."""

    def set_targets(self, overview: CameraPose, top_down: CameraPose) -> None:
        with self._lock:
            self.targets = {CameraPreset.OVERVIEW: overview, CameraPreset.TOP_DOWN: top_down}

    def go(self, preset: CameraPreset) -> None:
        """Move every camera to ``preset`` (from the next frame on)."""
        with self._lock:
            self.preset = preset
            self._pending = True
            self._last_node_pos = None
            self._chase_yaw = None

    def _begin(self, now: float) -> None:
        self._moves = {}
        for client in self._server.get_clients().values():
            pose = _client_pose(client.camera)
            if pose is not None:
                self._moves[client.client_id] = _Move(pose, now)

    def update(
        self,
        node_pos: np.ndarray | None,
        node_yaw_rad: float | None,
        node_size_m: float,
        scene_radius_m: float,
        now: float | None = None,
    ) -> None:
        """One referee frame: advance moves in progress, follow or chase the node."""
        now = time.monotonic() if now is None else now
        with self._lock:
            preset, pending = self.preset, self._pending
            self._pending = False
            targets = dict(self.targets)
        if pending:
            self._begin(now)
        target: CameraPose | None
        if preset.needs_node:
            if node_pos is None:
                return
            target = self._node_target(preset, node_pos, node_yaw_rad, node_size_m, scene_radius_m)
        else:
            target = targets.get(preset)
            if target is None:
                return
        for client in list(self._server.get_clients().values()):
            move = self._moves.get(client.client_id)
            if move is not None:
                t = _ease((now - move.started_s) / self.transition_s) if self.transition_s > 0 else 1.0
                self._send(client, move.start.lerp(target, t))
                if t >= 1.0:
                    del self._moves[client.client_id]
            elif preset is CameraPreset.CHASE:
                self._send(client, target)
            elif preset is CameraPreset.FOLLOW and self._last_node_pos is not None:
                current = _client_pose(client.camera)
                if current is not None:
                    delta = node_pos - self._last_node_pos
                    self._send(
                        client,
                        CameraPose(current.position + delta, current.look_at + delta, target.near_m, target.far_m),
                    )
        self._last_node_pos = None if node_pos is None else np.array(node_pos, float)

    def _node_target(
        self, preset: CameraPreset, node_pos: np.ndarray, yaw: float | None, size_m: float, scene_radius_m: float
    ) -> CameraPose:
        if preset is CameraPreset.CHASE:
            yaw = 0.0 if yaw is None or not math.isfinite(yaw) else yaw
            if self._chase_yaw is None:
                self._chase_yaw = yaw
            else:  # low-pass the heading so the view does not shake with the vehicle
                d = (yaw - self._chase_yaw + math.pi) % (2 * math.pi) - math.pi
                self._chase_yaw += 0.25 * d
            return chase_pose(node_pos, self._chase_yaw, size_m, scene_radius_m)
        k = max(1.0, size_m / 2.0)
        near, far = clip_planes(float(np.linalg.norm(FOLLOW_OFFSET_M)) * k, scene_radius_m)
        return CameraPose(node_pos + FOLLOW_OFFSET_M * k, np.array(node_pos, float), near, far)

    def _send(self, client: viser.ClientHandle, pose: CameraPose) -> None:
        camera = client.camera
        with client.atomic():
            camera.far = pose.far_m
            camera.near = pose.near_m
            camera.position = pose.position  # drags look_at along; set look_at last
            camera.look_at = pose.look_at
        self.moves_sent += 1

    def apply_initial(self, pose: CameraPose) -> None:
        """The camera new browsers open with."""
        initial = self._server.initial_camera
        initial.position = tuple(pose.position)
        initial.look_at = tuple(pose.look_at)
        initial.near = pose.near_m
        initial.far = pose.far_m
        initial.fov = DEFAULT_FOV_RAD


def _client_pose(camera: viser.CameraHandle) -> CameraPose | None:
    try:
        return CameraPose(np.array(camera.position), np.array(camera.look_at), float(camera.near), float(camera.far))
    except AssertionError:
        return None
