"""Vehicle shapes for the cameras: a fixed wing and a quadrotor, to scale, each triangle tagged with its material.

The shapes are those of the referee (``referee/meshes.py``: a high-wing UAV with a
nose cone, an X-frame quadrotor with four rotor discs), built here in the body frame
the dynamics use (FRD: x forward, y right, z down; metres from the centre of
gravity) and scaled to the model's real size (:func:`imflysim.physics.models.airframe`:
the JSBSim wingspan of a fixed wing, the motor-to-motor diagonal of a multicopter), so a
Cessna is drawn 11 m wide and our UAV 2 m. Every triangle carries a :class:`Material`
(what the infrared camera heats) and, for motors, the motor's slot (PX4 output order
for a quadrotor: 1 front right, 2 rear left, 3 front left, 4 rear right).
Triangles are flat-shaded: each has its own three vertices and its face normal.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass

import numpy as np
import trimesh

BASE_FIXED_WING_SPAN_M = 2.0
"""The span the fixed-wing shape is drawn at before scaling (fuselage 1.2 m)."""
BASE_QUAD_DIAGONAL_M = 0.45


class Material(enum.IntEnum):
    """What a triangle is made of (the infrared camera gives each its own temperature and emissivity)."""

    AIRFRAME = 0
    ENGINE = 1
    """A motor or an engine cowling: heated by the throttle."""
    PROPELLER = 2


NO_SLOT = -1


@dataclass(frozen=True, eq=False)
class VehicleMesh:
    """Flat-shaded triangles: ``vertices`` (N, 8) float32 rows of x, y, z, nx, ny, nz, material, motor slot."""

    vertices: np.ndarray
    span_m: float

    @property
    def triangle_count(self) -> int:
        return len(self.vertices) // 3


def _box(extents, center) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(center))


def _flat(parts: list[tuple[trimesh.Trimesh, Material, int]], scale: float) -> np.ndarray:
    rows = []
    flip = np.array([1.0, -1.0, -1.0])  # FLU (how the parts are written) → FRD
    for mesh, material, slot in parts:
        tri = mesh.vertices[mesh.faces] * flip * scale  # (F, 3, 3)
        normals = np.repeat((mesh.face_normals * flip)[:, None, :], 3, axis=1)
        tags = np.broadcast_to(np.array([float(material), float(slot)]), (*tri.shape[:2], 2))
        # flipping two axes keeps the winding's handedness: no face reordering needed
        rows.append(np.concatenate([tri, normals, tags], axis=2).reshape(-1, 8))
    return np.ascontiguousarray(np.concatenate(rows), dtype=np.float32)


@functools.lru_cache(maxsize=16)
def fixed_wing(span_m: float = BASE_FIXED_WING_SPAN_M) -> VehicleMesh:
    """A high-wing tractor UAV: fuselage, wing, tailplane, fin, engine cowling and propeller disc."""
    length, span = 1.2, BASE_FIXED_WING_SPAN_M
    parts: list[tuple[trimesh.Trimesh, Material, int]] = [
        (_box((length, 0.12, 0.12), (0.0, 0.0, 0.0)), Material.AIRFRAME, NO_SLOT),
        (_box((0.25, span, 0.03), (0.08, 0.0, 0.07)), Material.AIRFRAME, NO_SLOT),
        (_box((0.16, 0.60, 0.02), (-0.52, 0.0, 0.03)), Material.AIRFRAME, NO_SLOT),
        (_box((0.18, 0.02, 0.24), (-0.52, 0.0, 0.16)), Material.AIRFRAME, NO_SLOT),
    ]
    nose = trimesh.creation.cone(radius=0.07, height=0.18, sections=12)
    nose.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (0, 1, 0)))  # +z → +x
    nose.apply_translation((length / 2, 0.0, 0.0))
    parts.append((nose, Material.ENGINE, 0))
    prop = trimesh.creation.cylinder(radius=0.15, height=0.01, sections=20)
    prop.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (0, 1, 0)))
    prop.apply_translation((length / 2 + 0.12, 0.0, 0.0))
    parts.append((prop, Material.PROPELLER, NO_SLOT))
    return VehicleMesh(_flat(parts, span_m / BASE_FIXED_WING_SPAN_M), span_m)


QUAD_MOTOR_ANGLES_DEG = (45.0, -135.0, -45.0, 135.0)
"""Where motors 1–4 sit, counter-clockwise from the nose in FLU: front right, rear left, front left, rear right."""


@functools.lru_cache(maxsize=16)
def quadrotor(diagonal_m: float = BASE_QUAD_DIAGONAL_M) -> VehicleMesh:
    """An X-frame quadrotor: body, two crossed arms, four motors and rotor discs, a nose marker."""
    arm_len = BASE_QUAD_DIAGONAL_M
    parts: list[tuple[trimesh.Trimesh, Material, int]] = [
        (_box((0.14, 0.10, 0.06), (0.0, 0.0, 0.0)), Material.AIRFRAME, NO_SLOT)
    ]
    for angle in (math.pi / 4, -math.pi / 4):
        arm = trimesh.creation.box(extents=(arm_len, 0.025, 0.02))
        arm.apply_transform(trimesh.transformations.rotation_matrix(angle, (0, 0, 1)))
        parts.append((arm, Material.AIRFRAME, NO_SLOT))
    r = arm_len / 2
    for slot, angle_deg in enumerate(QUAD_MOTOR_ANGLES_DEG):
        a = math.radians(-angle_deg)  # FRD's "right" is FLU's −y
        x, y = r * math.cos(a), r * math.sin(a)
        motor = trimesh.creation.cylinder(radius=0.014, height=0.03, sections=12)
        motor.apply_translation((x, y, 0.02))
        parts.append((motor, Material.ENGINE, slot))
        disc = trimesh.creation.cylinder(radius=0.12, height=0.006, sections=20)
        disc.apply_translation((x, y, 0.04))
        parts.append((disc, Material.PROPELLER, NO_SLOT))
    parts.append((_box((0.06, 0.04, 0.03), (0.09, 0.0, 0.02)), Material.AIRFRAME, NO_SLOT))
    return VehicleMesh(_flat(parts, diagonal_m / BASE_QUAD_DIAGONAL_M), diagonal_m)


def mesh_for(vehicle_type: str, span_m: float) -> VehicleMesh:
    """The shape for a ``vehicle_type`` (``multicopter``, else a fixed wing) at its real size."""
    return quadrotor(span_m) if vehicle_type == "multicopter" else fixed_wing(span_m)
