"""Detections: which other vehicles each node's camera sees, as bearing, elevation and range with noise.

What an onboard algorithm gets from its camera without rendering a frame (the picture
itself is ``camera/``'s): every vehicle inside the camera's rectangular field of view
and range, measured from the camera's position at the node's centre of gravity. The
optical axis follows the mount as ``camera/view.py`` builds it (a stabilised gimbal keeps
only the heading; a fixed camera turns with the airframe; pitch up positive, yaw right
positive). Bearing is from north, clockwise; elevation above the local horizontal;
both in the swarm's common frame (docs/conventions.md), so algorithms need no attitude
to use them. Occlusion by terrain or other vehicles is not modelled.

Vectorised over observer × target pairs with plain ufuncs (no sort, no matrix product:
nothing that lets go of the GIL on the sim thread, docs/architecture.md). Noise and the
probability of detection are counter-based draws (``datalink/randomness.py``) keyed by
the seed, the two node ids and the instant, so a detection does not depend on which
shard computes it or in what order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imflysim import frames
from imflysim.datalink import randomness
from imflysim.swarm.observation import Detection

_STREAM = randomness.key_of("swarm.detections")


@dataclass(frozen=True)
class DetectionSensor:
    """The camera (and detector) of a group of observers."""

    hfov_deg: float = 62.2
    """Horizontal field of view (default: the EO camera, Raspberry Pi Camera Module 2)."""
    vfov_deg: float = 48.8
    """Vertical field of view (the EO camera at 4:3)."""
    max_range_m: float = 500.0
    """How far the detector finds a small UAV."""
    gimbal_pitch_deg: float = 0.0
    gimbal_yaw_deg: float = 0.0
    stabilized: bool = True
    bearing_sigma_deg: float = 0.5
    elevation_sigma_deg: float = 0.5
    range_sigma_fraction: float = 0.05
    """Range noise (1σ) as a fraction of the range (a monocular detector's range is coarse)."""
    detection_probability: float = 1.0
    """Chance that a vehicle inside the field of view is reported at one instant."""

    def __post_init__(self):
        problems = []
        for name in ("hfov_deg", "vfov_deg"):
            v = getattr(self, name)
            if not 0.0 < v < 180.0:
                problems.append(f"{name} {v} outside (0, 180)")
        if not self.max_range_m > 0:
            problems.append(f"max_range_m {self.max_range_m} must be positive")
        for name in ("bearing_sigma_deg", "elevation_sigma_deg", "range_sigma_fraction"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                problems.append(f"{name} {v} must be ≥ 0")
        if not 0.0 <= self.detection_probability <= 1.0:
            problems.append(f"detection_probability {self.detection_probability} outside [0, 1]")
        if problems:
            raise ValueError("detection sensor: " + "; ".join(problems))

    @staticmethod
    def from_camera(camera, max_range_m: float = 500.0, **noise) -> DetectionSensor:
        """The detector of a scenario camera (``schema.camera.CameraSpec``): its fields of view and mount."""
        half_h = math.radians(camera.hfov_deg) / 2
        vfov = math.degrees(2 * math.atan(math.tan(half_h) * camera.height_px / camera.width_px))
        m = camera.mount
        return DetectionSensor(
            camera.hfov_deg,
            vfov,
            min(max_range_m, camera.max_range_m),
            m.gimbal_pitch_deg,
            m.gimbal_yaw_deg,
            m.stabilized,
            **noise,
        )


@dataclass(frozen=True)
class Detections:
    """Columns, one row per (observer, target) detected: what :func:`detect` returns."""

    time_s: float
    observer: np.ndarray
    """Node index of the observer (int64)."""
    target: np.ndarray
    bearing_rad: np.ndarray
    """From north, clockwise, in [−π, π)."""
    elevation_rad: np.ndarray
    range_m: np.ndarray

    def __len__(self) -> int:
        return len(self.observer)

    def for_observer(self, index: int) -> Detections:
        m = self.observer == index
        return Detections(
            self.time_s, self.observer[m], self.target[m], self.bearing_rad[m], self.elevation_rad[m], self.range_m[m]
        )

    def observation(self, index: int, node_ids, node_camps) -> tuple[Detection, ...]:
        """What observer ``index`` is given in its :class:`~imflysim.swarm.observation.Observation`."""
        m = np.nonzero(self.observer == index)[0]
        return tuple(
            Detection(node_ids[t], node_camps[t], float(b), float(e), float(r))
            for t, b, e, r in zip(self.target[m].tolist(), self.bearing_rad[m], self.elevation_rad[m], self.range_m[m])
        )


def node_keys(node_ids) -> np.ndarray:
    """The 64-bit keys of node ids (the data link's: CRC-32 of the id)."""
    return np.array([randomness.key_of(i) for i in node_ids], dtype=np.uint64)


def _time_key(time_s: float) -> int:
    return round(time_s * 1e6) & randomness.MASK64


def detect(
    positions_ned_m: np.ndarray,
    quat_wxyz: np.ndarray,
    observers: np.ndarray,
    sensor: DetectionSensor,
    time_s: float,
    seed: int,
    keys: np.ndarray,
    alive: np.ndarray | None = None,
) -> Detections:
    """Detections of every node by each of ``observers`` (node indices) at ``time_s``.

    ``positions_ned_m`` (n, 3) and ``quat_wxyz`` (n, 4, body FRD → NED) are every node's (a
    snapshot's ``ned_m`` and ``quat_wxyz``); ``keys`` (n,) are :func:`node_keys` of the node ids;
    ``alive`` (n,) masks the vehicles that can be seen (default all). A node never detects itself.
    """
    pos = np.asarray(positions_ned_m, dtype=float)
    quat = np.asarray(quat_wxyz, dtype=float)
    obs = np.asarray(observers, dtype=np.int64)
    n = len(pos)
    if pos.shape != (n, 3) or quat.shape != (n, 4) or len(keys) != n:
        raise ValueError(
            f"positions (n, 3), quaternions (n, 4) and keys (n,) must agree: {pos.shape}, {quat.shape}, {len(keys)}"
        )
    if len(obs) and (obs.min() < 0 or obs.max() >= n):
        raise ValueError(f"observer indices outside 0..{n - 1}")
    empty = np.zeros(0)
    if len(obs) == 0 or n < 2:
        return Detections(time_s, obs[:0], obs[:0], empty, empty, empty)
    d = pos[None, :, :] - pos[obs][:, None, :]  # (k, n, 3) observer → target, NED
    if sensor.stabilized:
        w, z = quat[obs, 0], quat[obs, 3]
        x, y = quat[obs, 1], quat[obs, 2]
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        body = np.empty_like(d)
        body[..., 0] = c * d[..., 0] + s * d[..., 1]
        body[..., 1] = -s * d[..., 0] + c * d[..., 1]
        body[..., 2] = d[..., 2]
    else:
        body = frames.quat_rotate_ned_to_body(quat[obs][:, None, :], d)
    # the look frame: body turned by the gimbal's yaw, then its pitch (camera/view.py's order)
    gy, gp = math.radians(sensor.gimbal_yaw_deg), math.radians(sensor.gimbal_pitch_deg)
    cy, sy, cp, sp = math.cos(gy), math.sin(gy), math.cos(gp), math.sin(gp)
    bx, by, bz = body[..., 0], body[..., 1], body[..., 2]
    yx, yy = cy * bx + sy * by, -sy * bx + cy * by  # undo the yaw
    lx, lz = cp * yx - sp * bz, sp * yx + cp * bz  # undo the pitch
    rng = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)
    th, tv = math.tan(math.radians(sensor.hfov_deg) / 2), math.tan(math.radians(sensor.vfov_deg) / 2)
    seen = (lx > 0) & (np.abs(yy) <= lx * th) & (np.abs(lz) <= lx * tv) & (rng <= sensor.max_range_m) & (rng > 0)
    if alive is not None:
        seen &= np.asarray(alive, dtype=bool)[None, :]
    oi, ti = np.nonzero(seen)
    observer, target = obs[oi], ti.astype(np.int64)
    dn, de, dd = d[oi, ti, 0], d[oi, ti, 1], d[oi, ti, 2]
    r = rng[oi, ti]
    pair = randomness.combine_array(
        randomness.combine(seed, _STREAM, _time_key(time_s)),
        np.asarray(keys, dtype=np.uint64)[observer],
        np.asarray(keys, dtype=np.uint64)[target],
    )
    if sensor.detection_probability < 1.0:
        kept = randomness.uniform_array(pair ^ np.uint64(0x5EED)) < sensor.detection_probability
        observer, target, dn, de, dd, r, pair = (a[kept] for a in (observer, target, dn, de, dd, r, pair))
    z1 = randomness.normal_array(pair ^ np.uint64(1))
    z2 = randomness.normal_array(pair ^ np.uint64(2))
    z3 = randomness.normal_array(pair ^ np.uint64(3))
    bearing = frames.wrap_pi(np.arctan2(de, dn) + math.radians(sensor.bearing_sigma_deg) * z1)
    elevation = np.clip(
        np.arctan2(-dd, np.hypot(dn, de)) + math.radians(sensor.elevation_sigma_deg) * z2, -math.pi / 2, math.pi / 2
    )
    measured = np.maximum(r * (1.0 + sensor.range_sigma_fraction * z3), 0.0)
    return Detections(time_s, observer, target, np.asarray(bearing, dtype=float), elevation, measured)
