"""The estimate ghost: a translucent vehicle where a node's EKF believes it is, beside the truth.

Every node flown on the EKF carries its estimate in the snapshot's sensor rows (``est_*``:
latitude, longitude, altitude, roll, pitch, yaw; ``est_source`` 1). The ghost layers draw the
node's own model, translucent and amber, at that position and attitude (ENU about the origin,
body FLU, as the vehicles are drawn) and at the vehicle's drawn size, so the gap between the
ghost and the vehicle is the estimation error the autopilot flies with:

- **Estimate ghost** (layer ``ghost``, on by default): the selected node only;
- **Estimate ghosts, all nodes** (layer ``ghosts``, off by default): every node with an EKF.

A node without an EKF (``estimator: truth``, no autopilot) has no ghost. The estimates of all
nodes are converted at once (:func:`estimates_enu`); one batched mesh per vehicle kind holds
the ghosts, hidden ones at a vanishing scale.
"""

from __future__ import annotations

import numpy as np
import viser

from imflysim import frames
from imflysim.referee import meshes
from imflysim.sim.snapshot import SENSOR_INDEX, Snapshot

EKF_SOURCE = 1
"""``est_source`` of an EKF estimate (``sim/snapshot.py``: 0 none, 1 EKF, 2 truth)."""
GHOST_RGB = (255, 190, 0)
GHOST_OPACITY = 0.6
HIDDEN_SCALE = 1e-6


def estimates_enu(snapshot: Snapshot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every node's EKF estimate: ``(has (n,) bool, positions (n, 3) ENU m, wxyz (n, 4) body FLU → ENU)``."""
    n = len(snapshot.nodes)
    has = np.zeros(n, bool)
    pos = np.zeros((n, 3))
    wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    if snapshot.estimates is None or n == 0:
        return has, pos, wxyz
    rows = np.asarray(snapshot.sensor_rows)
    col = SENSOR_INDEX
    has = (rows[:, col["est_source"]] == EKF_SOURCE) & np.isfinite(rows[:, col["est_lat_deg"]])
    if not has.any():
        return has, pos, wxyz
    r = rows[has]
    east, north, up = frames.geodetic_to_enu(
        r[:, col["est_lat_deg"]], r[:, col["est_lon_deg"]], r[:, col["est_alt_amsl_m"]], *snapshot.origin
    )
    pos[has] = np.stack([east, north, up], axis=1)
    q = frames.euler_to_quat(r[:, col["est_roll_rad"]], r[:, col["est_pitch_rad"]], r[:, col["est_yaw_rad"]])
    wxyz[has] = np.stack(frames.quat_ned_to_enu(*q), axis=1)
    return has, pos, wxyz


def _model_mesh(kind: meshes.VehicleKind) -> tuple[np.ndarray, np.ndarray]:
    """The vehicle model's parts as one mesh (FLU metres): ``(vertices, faces)``."""
    import trimesh

    merged = trimesh.util.concatenate([part.mesh for part in meshes.load_model(kind)])
    assert isinstance(merged, trimesh.Trimesh)
    return np.asarray(merged.vertices, np.float32), np.asarray(merged.faces, np.uint32)


class EstimateGhostLayer:
    """Translucent vehicles at the EKF's estimates; a :class:`~imflysim.referee.layers.Layer`.

    The referee sets :attr:`selected` (the focus), :attr:`scales` (the vehicles' drawn scales) and
    :attr:`lifts_m` (their ground lifts) before each update.
    """

    def __init__(self, all_nodes: bool = False):
        self.all_nodes = all_nodes
        self.name = "ghosts" if all_nodes else "ghost"
        self.label = "Estimate ghosts, all nodes" if all_nodes else "Estimate ghost"
        self.default_visible = not all_nodes
        self.visible = self.default_visible
        self.selected: int | None = None
        self.scales = np.zeros(0, np.float32)
        self.lifts_m = np.zeros(0, np.float32)
        """Per node: how far its vehicle is drawn above its position (the ghost is raised as much)."""
        self.handles: dict[meshes.VehicleKind, viser.BatchedMeshHandle] = {}
        self.members: dict[meshes.VehicleKind, np.ndarray] = {}
        self.shown = np.zeros(0, bool)
        """Per node: a ghost is drawn (the layer shows it and the node has an estimate)."""
        self.positions_enu = np.zeros((0, 3))
        """Per node: where its ghost was drawn last (ENU m; meaningful where :attr:`shown`)."""
        self._server: viser.ViserServer | None = None

    def _handles(self) -> list:
        return list(self.handles.values())

    def set_visible(self, visible: bool) -> None:
        self.visible = bool(visible)
        for handle in self._handles():
            handle.visible = self.visible

    def rebuild(self, ctx, snapshot: Snapshot) -> None:
        for handle in self._handles():
            handle.remove()
        self.handles, self.members = {}, {}
        self._server = ctx.server
        n = len(snapshot.nodes)
        self.shown = np.zeros(n, bool)
        self.positions_enu = np.zeros((n, 3))
        kinds: dict[meshes.VehicleKind, list[int]] = {}
        for info in snapshot.nodes:
            kinds.setdefault(meshes.VehicleKind.of(info.vehicle_type), []).append(info.index)
        for kind, members in kinds.items():
            idx = np.asarray(members, np.int64)
            vertices, faces = _model_mesh(kind)
            self.members[kind] = idx
            self.handles[kind] = ctx.server.scene.add_batched_meshes_simple(
                f"/ghosts/{self.name}-{kind.value}",
                vertices,
                faces,
                batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(idx), 1)).astype(np.float32),
                batched_positions=np.zeros((len(idx), 3), np.float32),
                batched_scales=np.full(len(idx), HIDDEN_SCALE, np.float32),
                batched_colors=GHOST_RGB,
                opacity=GHOST_OPACITY,
                lod="auto",
                cast_shadow=False,
                receive_shadow=False,
                visible=self.visible,
            )
        self.update(ctx, snapshot)

    def update(self, ctx, snapshot: Snapshot) -> None:
        n = len(snapshot.nodes)
        if len(self.shown) != n:
            return
        wanted = self.visible and (self.all_nodes or (self.selected is not None and 0 <= self.selected < n))
        if not wanted and not self.shown.any():
            return  # nothing to draw now or to hide: no conversion, nothing sent
        has, pos, wxyz = estimates_enu(snapshot)
        want = has.copy() if self.all_nodes else np.zeros(n, bool)
        if not self.all_nodes and self.selected is not None and 0 <= self.selected < n:
            want[self.selected] = has[self.selected]
        want &= self.visible
        if not want.any() and not self.shown.any():
            return  # nothing drawn before or now: send nothing
        scales = self.scales if len(self.scales) == n else np.ones(n, np.float32)
        if len(self.lifts_m) == n:
            pos = pos.copy()
            pos[:, 2] += self.lifts_m
        for kind, idx in self.members.items():
            handle = self.handles[kind]
            handle.batched_positions = pos[idx].astype(np.float32)
            handle.batched_wxyzs = wxyz[idx].astype(np.float32)
            handle.batched_scales = np.where(want[idx], scales[idx], HIDDEN_SCALE).astype(np.float32)
        self.shown = want
        self.positions_enu = pos
