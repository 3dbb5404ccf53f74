"""The vehicle scene: what the referee draws for one :class:`Snapshot`.

Frame (docs/referee.md): viser's world is the scenario's local ENU frame — x east,
y north, z up, metres, origin at the scenario origin (its ``alt_m`` is z = 0).
Vehicles are posed body(FLU)→ENU, converted from the snapshot's NED positions and
body(FRD)→NED quaternions with :func:`imflysim.frames.quat_ned_to_enu`.

Vehicles are the glTF models of ``meshes.py``, drawn as one batched glTF per
(vehicle kind, camp) — never one scene node per vehicle — so a frame is a handful
of array assignments inside ``server.atomic()``. The camp's colour is painted into
its batch's model; a crashed node is hidden in its camp's batch and shown in the
kind's wreck batch (:data:`CRASHED_RGB`), where it stays where it came down.
Each instance is scaled to its aircraft model's real size (``meshes.true_scale``)
times a size boost (``VehicleBatches.set_boost``: 1 = true size; the service's
automatic boost keeps far vehicles a few pixels big). A boosted vehicle near the
ground is raised so that its model does not sink into it (:func:`ground_lifts_m`):
a quadrotor resting on a field or a hilltop stands on it at any drawn size, while
one in the air is drawn about its centre of gravity. :func:`scene_state` is the
pure part (numpy only) and is what the tests compare with the snapshots.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import viser

from imflysim import frames
from imflysim.referee import meshes
from imflysim.sim.node import NodeInfo, NodeStatus
from imflysim.sim.snapshot import FIELD_INDEX, Snapshot

_AGL = FIELD_INDEX["alt_agl_m"]

CRASHED_RGB = (70, 70, 70)
"""Dark grey: a crashed or destroyed vehicle."""

BatchKey = tuple[str, str]
"""(vehicle type, camp)."""


def hex_to_rgb(color: str) -> tuple[int, int, int]:
    """``"#rrggbb"`` → ``(r, g, b)`` 0..255."""
    c = color.lstrip("#")
    return int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16)


_last_enu: list = [None, None]
"""The last snapshot :func:`enu_positions` converted, and its result (a frame asks several times)."""


def enu_positions(snapshot: Snapshot) -> np.ndarray:
    """(n, 3) ENU positions about the scenario origin, metres (read-only)."""
    last, cached = _last_enu
    if last is snapshot:
        return cached
    ned = snapshot.ned_m
    out = np.stack([ned[:, 1], ned[:, 0], -ned[:, 2]], axis=1)
    out.flags.writeable = False
    _last_enu[0], _last_enu[1] = snapshot, out
    return out


def enu_quats(snapshot: Snapshot) -> np.ndarray:
    """(n, 4) body(FLU)→ENU quaternions, w first."""
    q = snapshot.quat_wxyz
    return np.stack(frames.quat_ned_to_enu(q[:, 0], q[:, 1], q[:, 2], q[:, 3]), axis=1)


@dataclass(frozen=True)
class SceneState:
    """The vehicle scene for one snapshot, as plain arrays (node-index order)."""

    positions_enu: np.ndarray
    """(n, 3) float32."""
    wxyz_enu: np.ndarray
    """(n, 4) float32, body(FLU)→ENU."""
    colors: np.ndarray
    """(n, 3) uint8: camp colour, or :data:`CRASHED_RGB` for crashed nodes."""
    batches: dict[BatchKey, np.ndarray]
    """(vehicle type, camp) → node indices in that batch."""


def batch_members(nodes: tuple[NodeInfo, ...]) -> dict[BatchKey, np.ndarray]:
    """Group node indices by (vehicle type, camp), in first-seen order."""
    groups: dict[BatchKey, list[int]] = {}
    for info in nodes:
        groups.setdefault((info.vehicle_type, info.camp), []).append(info.index)
    return {k: np.asarray(v, dtype=np.int64) for k, v in groups.items()}


def camp_colors(nodes: tuple[NodeInfo, ...]) -> np.ndarray:
    """(n, 3) uint8 camp colours."""
    return np.array([hex_to_rgb(info.color) for info in nodes], dtype=np.uint8).reshape(-1, 3)


def scene_state(snapshot: Snapshot) -> SceneState:
    """Everything the vehicle layer shows for ``snapshot``."""
    colors = camp_colors(snapshot.nodes)
    colors[snapshot.status == NodeStatus.CRASHED] = CRASHED_RGB
    return SceneState(
        positions_enu=enu_positions(snapshot).astype(np.float32),
        wxyz_enu=enu_quats(snapshot).astype(np.float32),
        colors=colors,
        batches=batch_members(snapshot.nodes),
    )


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in text)


HIDDEN_SCALE = 1e-6
"""Instance scale of a vehicle drawn in another batch (crashed: in the wreck batch)."""


@functools.lru_cache(maxsize=256)
def _model_scale(model: str, kind: meshes.VehicleKind) -> float:
    return meshes.true_scale(kind, meshes.aircraft_size_m(model))


@functools.lru_cache(maxsize=8)
def _depth_below_cg(kind: meshes.VehicleKind) -> float:
    """How far the model as built reaches below its centre of gravity (m, ≥ 0)."""
    return max(0.0, -float(meshes.bounds_flu(kind)[0, 2]))


def depths_below_cg_m(nodes: tuple[NodeInfo, ...]) -> np.ndarray:
    """(n,) how far each node's model at true size reaches below its centre of gravity, metres."""
    return np.array(
        [_depth_below_cg(meshes.VehicleKind.of(info.vehicle_type)) for info in nodes], np.float32
    ) * true_scales(nodes)


def ground_lifts_m(depth_below_cg_m: np.ndarray, boost: np.ndarray, alt_agl_m: np.ndarray) -> np.ndarray:
    """(n,) how far to raise each drawn vehicle so that its boosted model stays above the ground.

    A model drawn ``boost`` × its true size about its centre of gravity reaches ``boost × depth``
    below it; at ``alt_agl_m`` above the ground that sinks ``boost × depth − alt_agl_m`` into it.
    The lift is that, and never more than the growth of the part below the centre
    (``(boost − 1) × depth``): a vehicle resting on the ground (its gear's height above it)
    stands on it at any size, one in the air above its boosted depth is not moved, and one
    that is below the ground (a wreck) is not raised out of it.
    """
    grown = np.asarray(boost, np.float32) * depth_below_cg_m
    agl = np.nan_to_num(np.asarray(alt_agl_m, np.float32), nan=np.inf)
    return np.clip(grown - agl, 0.0, np.maximum(grown - depth_below_cg_m, 0.0)).astype(np.float32)


def true_scales(nodes: tuple[NodeInfo, ...]) -> np.ndarray:
    """(n,) scale that draws each node's model at its aircraft's real size."""
    return np.array([_model_scale(info.model, meshes.VehicleKind.of(info.vehicle_type)) for info in nodes], np.float32)


def drawn_sizes_m(nodes: tuple[NodeInfo, ...]) -> np.ndarray:
    """(n,) real span / diagonal of each node's aircraft, metres."""
    return np.array(
        [meshes.VehicleKind.of(info.vehicle_type).reference_size_m for info in nodes], np.float32
    ) * true_scales(nodes)


def pick(positions_enu: np.ndarray, radii_m: np.ndarray, ray_origin, ray_direction, min_angle_rad: float) -> int | None:
    """The vehicle a click ray hits: the nearest along the ray of those passing within their drawn
    radius, or within ``min_angle_rad`` of the ray (small or far vehicles), else None.

    Clicks are resolved here, on the server, from the scene-wide click viser reports:
    per-batch click handlers make viser's client build a picking tree that throws on
    batched glTF models (viser 1.1.1, ``BatchedMeshBase`` reads an unset bounding sphere).
    """
    o = np.asarray(ray_origin, float)
    d = np.asarray(ray_direction, float)
    norm = np.linalg.norm(d)
    if len(positions_enu) == 0 or not np.isfinite(norm) or norm == 0:
        return None
    d = d / norm
    rel = np.asarray(positions_enu, float) - o
    along = rel @ d
    perp = np.linalg.norm(rel - along[:, None] * d, axis=1)
    reach = np.maximum(np.asarray(radii_m, float), np.maximum(along, 0.0) * np.tan(min_angle_rad))
    hits = np.nonzero((along > 0) & (perp <= reach))[0]
    if len(hits) == 0:
        return None
    return int(hits[np.argmin(perp[hits] / reach[hits] + along[hits] * 1e-6)])


class VehicleBatches:
    """The batched vehicle models in a viser scene, kept in step with snapshots."""

    ROOT = "/vehicles"

    def __init__(self, server: viser.ViserServer):
        self._server = server
        self.handles: dict[BatchKey, viser.BatchedGlbHandle] = {}
        self.members: dict[BatchKey, np.ndarray] = {}
        self.wrecks: dict[str, viser.BatchedGlbHandle] = {}
        """vehicle type → the wreck batch (every node of that type; only crashed ones visible)."""
        self.wreck_members: dict[str, np.ndarray] = {}
        self._nodes: tuple[NodeInfo, ...] | None = None
        self._status: np.ndarray | None = None
        self.true_scales = np.zeros(0, np.float32)
        self.boost = np.zeros(0, np.float32)
        """Per node: size boost over true size (1 = true size)."""
        self.depths_m = np.zeros(0, np.float32)
        """Per node: how far the true-size model reaches below its centre of gravity (m)."""
        self._positions_enu = np.zeros((0, 3), np.float32)
        """Per node: the true (centre of gravity) position drawn last."""
        self._wxyz_enu = np.zeros((0, 4), np.float32)
        self._agl_m = np.zeros(0, np.float32)
        """Per node: the height above the ground drawn last (what the ground lift is computed from)."""
        self._visible = True

    @property
    def nodes(self) -> tuple[NodeInfo, ...] | None:
        return self._nodes

    def scales(self) -> np.ndarray:
        """(n,) instance scale: true size × boost."""
        return self.true_scales * self.boost

    def lifts_m(self, snapshot: Snapshot | None = None) -> np.ndarray:
        """(n,) how far each vehicle is (or, at ``snapshot``, will be) drawn above its true position
        (:func:`ground_lifts_m`)."""
        if snapshot is not None and len(snapshot.nodes) == len(self.depths_m):
            return ground_lifts_m(self.depths_m, self.boost, snapshot.states[:, _AGL])
        return ground_lifts_m(self.depths_m, self.boost, self._agl_m)

    def drawn_positions(self, snapshot: Snapshot | None = None) -> np.ndarray:
        """(n, 3) where each vehicle's model is (or, at ``snapshot``, will be) drawn (ENU m): its
        position, raised by its ground lift."""
        if snapshot is not None and len(snapshot.nodes) == len(self.depths_m):
            drawn = np.array(enu_positions(snapshot), np.float64)
        else:
            drawn = self._positions_enu.astype(np.float64)
        drawn[:, 2] += self.lifts_m(snapshot)
        return drawn

    def _keep_pose(self, snapshot: Snapshot, pos: np.ndarray, quat: np.ndarray) -> None:
        self._positions_enu = np.asarray(pos, np.float32)
        self._wxyz_enu = np.asarray(quat, np.float32)
        self._agl_m = np.asarray(snapshot.states[:, _AGL], np.float32)

    def rebuild(self, snapshot: Snapshot) -> None:
        """(Re)create the batches for a new node set (a new or reset scenario)."""
        self.clear()
        self._nodes = snapshot.nodes
        self.members = batch_members(snapshot.nodes)
        self.true_scales = true_scales(snapshot.nodes)
        self.depths_m = depths_below_cg_m(snapshot.nodes)
        if len(self.boost) != len(snapshot.nodes):
            self.boost = np.ones(len(snapshot.nodes), np.float32)
        state = scene_state(snapshot)
        self._keep_pose(snapshot, state.positions_enu, state.wxyz_enu)
        drawn = self.drawn_positions()
        crashed = np.asarray(snapshot.status) == NodeStatus.CRASHED
        scales = self.scales()
        camp_rgb = {info.camp: hex_to_rgb(info.color) for info in snapshot.nodes}
        for key, idx in self.members.items():
            vehicle_type, camp = key
            kind = meshes.VehicleKind.of(vehicle_type)
            handle = self._server.scene.add_batched_glb(
                f"{self.ROOT}/{_slug(vehicle_type)}-{_slug(camp)}",
                meshes.camp_glb(kind, camp_rgb[camp]),
                batched_wxyzs=state.wxyz_enu[idx],
                batched_positions=drawn[idx],
                batched_scales=np.where(crashed[idx], HIDDEN_SCALE, scales[idx]).astype(np.float32),
                lod="auto",  # "off" leaves the bounding sphere unset and a clickable batch throws in the browser
                cast_shadow=False,
                receive_shadow=False,
                visible=self._visible,
            )
            self.handles[key] = handle
        by_type: dict[str, list[int]] = {}
        for info in snapshot.nodes:
            by_type.setdefault(info.vehicle_type, []).append(info.index)
        for vehicle_type, members in by_type.items():
            idx = np.asarray(members, np.int64)
            self.wreck_members[vehicle_type] = idx
            self.wrecks[vehicle_type] = self._server.scene.add_batched_glb(
                f"{self.ROOT}/wrecks-{_slug(vehicle_type)}",
                meshes.camp_glb(meshes.VehicleKind.of(vehicle_type), CRASHED_RGB),
                batched_wxyzs=state.wxyz_enu[idx],
                batched_positions=drawn[idx],
                batched_scales=np.where(crashed[idx], scales[idx], HIDDEN_SCALE).astype(np.float32),
                lod="auto",  # "off" leaves the bounding sphere unset and a clickable batch throws in the browser
                cast_shadow=False,
                receive_shadow=False,
                visible=self._visible,
            )
        self._status = np.array(snapshot.status)

    def update(
        self, snapshot: Snapshot, positions_enu: np.ndarray | None = None, wxyz_enu: np.ndarray | None = None
    ) -> None:
        """Move every vehicle to ``snapshot`` (poses; who is a wreck only when a status changed).

        Call inside ``server.atomic()`` so a frame lands in the browser at once.
        """
        if snapshot.nodes is not self._nodes:
            self.rebuild(snapshot)
            return
        pos = (enu_positions(snapshot) if positions_enu is None else positions_enu).astype(np.float32)
        quat = (enu_quats(snapshot) if wxyz_enu is None else wxyz_enu).astype(np.float32)
        self._keep_pose(snapshot, pos, quat)
        drawn = self.drawn_positions()
        for key, idx in self.members.items():
            handle = self.handles[key]
            handle.batched_positions = drawn[idx]
            handle.batched_wxyzs = quat[idx]
        if self._status is None or not np.array_equal(self._status, snapshot.status):
            self._status = np.array(snapshot.status)
            self._apply_scales(wrecks_moved=True)

    def _apply_scales(self, wrecks_moved: bool = False) -> None:
        """Draw every instance at its size; a new size also moves it (its ground lift follows the size)."""
        if self._status is None:
            return
        drawn = self.drawn_positions()
        crashed = self._status == NodeStatus.CRASHED
        gone = crashed | (self._status == NodeStatus.OUT)  # out of an engagement ("remove"): off the scene
        scales = self.scales()
        for key, idx in self.members.items():
            handle = self.handles[key]
            if not wrecks_moved:  # a new size (update() has just drawn the poses otherwise)
                handle.batched_positions = drawn[idx]
            handle.batched_scales = np.where(gone[idx], HIDDEN_SCALE, scales[idx]).astype(np.float32)
        for vehicle_type, idx in self.wreck_members.items():
            wreck = self.wrecks[vehicle_type]
            if wrecks_moved or crashed[idx].any():
                wreck.batched_positions = drawn[idx]
                wreck.batched_wxyzs = self._wxyz_enu[idx]
            wreck.batched_scales = np.where(crashed[idx], scales[idx], HIDDEN_SCALE).astype(np.float32)

    def set_boost(self, boost) -> None:
        """Draw vehicles ``boost`` × true size: one number for all, or one per node."""
        n = len(self.true_scales)
        b = np.broadcast_to(np.asarray(boost, np.float32), (n,)).copy()
        if not np.all(np.isfinite(b)) or np.any(b <= 0):
            raise ValueError("vehicle size boost must be positive and finite")
        self.boost = b
        self._apply_scales()

    def set_visible(self, visible: bool) -> None:
        self._visible = bool(visible)
        for handle in [*self.handles.values(), *self.wrecks.values()]:
            handle.visible = self._visible

    def clear(self) -> None:
        for handle in [*self.handles.values(), *self.wrecks.values()]:
            handle.remove()
        self.handles.clear()
        self.wrecks.clear()
        self.members = {}
        self.wreck_members = {}
        self._nodes = None
