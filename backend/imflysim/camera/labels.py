"""Ground-truth labels of a frame: which vehicles it shows, where, and how much of each.

Labels come from the renderer's id buffer, so occlusion is exactly what the depth test
decided: a vehicle hidden behind another (or behind the ground) has no pixels and no
label; a partly hidden one has the box of its visible pixels. Each label also carries
where the vehicle's centre of gravity projects (:meth:`CameraView.project`, the same
pinhole the renderer uses) and how far it is.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from imflysim.camera.scene import World
from imflysim.camera.view import CameraView
from imflysim.sim.node import NodeInfo


@dataclass(frozen=True)
class VehicleLabel:
    """One vehicle seen in a frame. Pixel boxes are ``[x_min, y_min, x_max, y_max]``, edges of pixels, so
    a vehicle filling pixel columns 10..12 has ``x_min = 10`` and ``x_max = 13``."""

    node_id: str
    index: int
    camp: str
    vehicle_type: str
    bbox_px: tuple[int, int, int, int]
    visible_px: int
    """How many pixels show it."""
    center_px: tuple[float, float] | None
    """Where its centre of gravity projects (``None`` when behind the camera)."""
    range_m: float
    """From the optical centre to its centre of gravity."""

    def as_dict(self) -> dict:
        return asdict(self)


def labels_from_ids(ids: np.ndarray, view: CameraView, world: World, nodes: tuple[NodeInfo, ...]) -> list[VehicleLabel]:
    """Labels of every vehicle with at least one pixel in ``ids`` (node index + 1 per pixel), by node index."""
    height, width = ids.shape
    flat = ids.ravel()
    where = np.flatnonzero(flat)
    if where.size == 0:
        return []
    values = flat[where]
    order = np.argsort(values, kind="stable")
    values, where = values[order], where[order]
    starts = np.flatnonzero(np.r_[True, values[1:] != values[:-1]])
    xs, ys = where % width, where // width
    x_min, x_max = np.minimum.reduceat(xs, starts), np.maximum.reduceat(xs, starts)
    y_min, y_max = np.minimum.reduceat(ys, starts), np.maximum.reduceat(ys, starts)
    counts = np.diff(np.r_[starts, len(values)])
    indices = values[starts] - 1
    positions = world.vehicles.position_enu_m[indices]
    uv, _ = view.project(positions)
    ranges = np.linalg.norm(positions - view.position_enu_m, axis=1)
    out = []
    for k, i in enumerate(indices):
        info = nodes[int(i)]
        centre = None if not np.all(np.isfinite(uv[k])) else (float(uv[k, 0]), float(uv[k, 1]))
        out.append(
            VehicleLabel(
                node_id=info.node_id,
                index=int(i),
                camp=info.camp,
                vehicle_type=info.vehicle_type,
                bbox_px=(int(x_min[k]), int(y_min[k]), int(x_max[k]) + 1, int(y_max[k]) + 1),
                visible_px=int(counts[k]),
                center_px=centre,
                range_m=float(ranges[k]),
            )
        )
    return out
