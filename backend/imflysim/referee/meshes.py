"""Vehicle models for the referee: a fixed-wing UAV and a quadrotor, as glTF, to scale.

The models are generated here, programmatically with trimesh (no third-party art, so
no licence to track), and kept as glTF binaries in ``referee/assets/``
(``fixed_wing.glb``, ``quadrotor.glb``; regenerate with
``python -m imflysim.referee.meshes``, a test checks the files match this code).
The files follow the glTF convention (+Y up, +Z forward, +X left, metres) so any
glTF viewer shows them the right way up; :func:`load_model` turns them into the body
frame the referee poses, FLU (x forward, y left, z up), origin at the centre of gravity.

Reference sizes: the fixed wing spans :data:`FIXED_WING_SPAN_M` (our ``imfly_fw``),
the quadrotor measures :data:`QUAD_DIAGONAL_M` motor to motor (``imfly_quad``, an
F450-class frame); :func:`true_scale` scales them to another model's real size.

Every part carries one of the materials in :class:`Material`. The camp colour is not
baked in: :func:`camp_glb` paints :attr:`Material.CAMP` (fuselage, wing, body, arms)
with the camp's colour and :attr:`Material.CAMP_LIGHT` (rotor discs) with a lighter
shade of it, and leaves trim (propeller, canopy, motors, legs) dark grey and the
navigation lights red (left) and green (right), so roll and heading read at a glance.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from trimesh.visual.material import PBRMaterial

ASSETS_DIR = Path(__file__).with_name("assets")
FIXED_WING_SPAN_M = 2.0
FIXED_WING_LENGTH_M = 1.2
QUAD_DIAGONAL_M = 0.45
"""Motor-to-motor distance across the frame."""
QUAD_PROP_DIAMETER_M = 0.254
"""10 in propellers, as ``imfly_quad``."""


class Material(enum.Enum):
    """The materials a vehicle model's parts use (the glTF material names)."""

    CAMP = "camp"
    CAMP_LIGHT = "camp_light"
    TRIM = "trim"
    NAV_LEFT = "nav_red"
    NAV_RIGHT = "nav_green"


FIXED_RGB: dict[Material, tuple[int, int, int]] = {
    Material.TRIM: (48, 48, 52),
    Material.NAV_LEFT: (230, 30, 30),
    Material.NAV_RIGHT: (30, 200, 60),
}
"""Colours that do not depend on the camp."""
PLACEHOLDER_RGB = (200, 200, 200)
"""What the camp materials show in the asset files (any glTF viewer)."""


class VehicleKind(enum.Enum):
    FIXED_WING = "fixed_wing"
    QUADROTOR = "multicopter"

    @classmethod
    def of(cls, vehicle_type: str) -> VehicleKind:
        """The model for a :class:`~imflysim.sim.node.NodeInfo` ``vehicle_type`` (others: fixed wing)."""
        return cls.QUADROTOR if vehicle_type == cls.QUADROTOR.value else cls.FIXED_WING

    @property
    def asset(self) -> Path:
        return ASSETS_DIR / ("quadrotor.glb" if self is VehicleKind.QUADROTOR else "fixed_wing.glb")

    @property
    def reference_size_m(self) -> float:
        """Span (fixed wing) or motor-to-motor diagonal (quadrotor) of the model as built."""
        return QUAD_DIAGONAL_M if self is VehicleKind.QUADROTOR else FIXED_WING_SPAN_M


@dataclass(frozen=True)
class Part:
    """One piece of a vehicle model, in FLU metres."""

    name: str
    mesh: trimesh.Trimesh
    material: Material


# -- building blocks (FLU) -----------------------------------------------------------


def _prism(bottom: np.ndarray, top: np.ndarray) -> trimesh.Trimesh:
    """A closed solid between two convex quads given counter-clockwise seen from +top."""
    v = np.vstack([bottom, top]).astype(float)
    faces = [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7]]
    for k in range(4):
        a, b = k, (k + 1) % 4
        faces += [[a, b, 4 + b], [a, 4 + b, 4 + a]]
    mesh = trimesh.Trimesh(v, np.array(faces), process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh


def _panel(
    root_le: tuple[float, float, float],
    tip_le: tuple[float, float, float],
    root_chord: float,
    tip_chord: float,
    thickness: float,
) -> trimesh.Trimesh:
    """A tapered flat panel (wing, tailplane) from its root and tip leading edges (x forward)."""
    r, t = np.array(root_le, float), np.array(tip_le, float)
    quad = np.array([r, r - (root_chord, 0, 0), t - (tip_chord, 0, 0), t])
    if np.cross(quad[1] - quad[0], quad[2] - quad[0])[2] < 0:
        quad = quad[::-1]
    half = np.array([0, 0, thickness / 2])
    return _prism(quad - half, quad + half)


def _fin(
    root_le: tuple[float, float, float],
    height: float,
    root_chord: float,
    tip_chord: float,
    sweep: float,
    thickness: float,
) -> trimesh.Trimesh:
    """A vertical fin: a tapered panel standing on the x–z plane."""
    r = np.array(root_le, float)
    quad = np.array([r, r - (root_chord, 0, 0), r + (-sweep - tip_chord, 0, height), r + (-sweep, 0, height)])
    half = np.array([0, thickness / 2, 0])
    # counter-clockwise seen from +y
    return _prism(quad[::-1] - half, quad[::-1] + half)


def _along_x(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Turn a mesh built along +z (trimesh's revolve, cylinder) to lie along +x."""
    mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (0, 1, 0)))
    return mesh


def _fuselage(profile: list[tuple[float, float]], sections: int = 20) -> trimesh.Trimesh:
    """A body of revolution about x from (x, radius) stations, tail first."""
    line = np.array([(r, x) for x, r in profile])
    return _along_x(trimesh.creation.revolve(line, sections=sections))


def _disc(radius: float, height: float, center, axis_x: bool = False, sections: int = 24) -> trimesh.Trimesh:
    disc = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    if axis_x:
        _along_x(disc)
    disc.apply_translation(center)
    return disc


def _rod(a, b, radius: float, sections: int = 8) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, segment=np.array([a, b], float), sections=sections)


# -- the two models ------------------------------------------------------------------


def fixed_wing_parts() -> list[Part]:
    """A 2 m high-wing tractor UAV: fuselage, dihedral wing, tailplane, fin, propeller, canopy, nav lights."""
    half_span = FIXED_WING_SPAN_M / 2
    dihedral = math.tan(math.radians(4.0)) * half_span
    wing_z, wing_le_x = 0.06, 0.16
    fuselage = _fuselage(
        [
            (-0.64, 0.0),
            (-0.60, 0.022),
            (-0.35, 0.035),
            (-0.05, 0.062),
            (0.20, 0.07),
            (0.42, 0.062),
            (0.52, 0.045),
            (0.56, 0.0),
        ]
    )
    wing = trimesh.util.concatenate(
        [
            _panel((wing_le_x, 0.0, wing_z), (wing_le_x - 0.05, side * half_span, wing_z + dihedral), 0.24, 0.15, 0.028)
            for side in (1.0, -1.0)
        ]
    )
    tail = trimesh.util.concatenate(
        [_panel((-0.46, 0.0, 0.02), (-0.50, side * 0.32, 0.02), 0.16, 0.10, 0.016) for side in (1.0, -1.0)]
    )
    fin = _fin((-0.44, 0.0, 0.03), 0.22, 0.18, 0.09, 0.08, 0.014)
    spinner = trimesh.creation.cone(radius=0.028, height=0.06, sections=12)
    _along_x(spinner).apply_translation((0.56, 0.0, 0.0))
    prop = _disc(0.152, 0.006, (0.60, 0.0, 0.0), axis_x=True)  # 12 in propeller arc
    canopy = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    canopy.apply_scale((0.16, 0.05, 0.04))
    canopy.apply_translation((0.28, 0.0, 0.06))
    tip = half_span - 0.02
    lights = [(Material.NAV_LEFT, +tip), (Material.NAV_RIGHT, -tip)]
    parts = [
        Part("fuselage", fuselage, Material.CAMP),
        Part("wing", wing, Material.CAMP),
        Part("tailplane", tail, Material.CAMP),
        Part("fin", fin, Material.CAMP),
        Part("spinner", spinner, Material.TRIM),
        Part("propeller", prop, Material.TRIM),
        Part("canopy", canopy, Material.TRIM),
    ]
    for material, y in lights:
        light = trimesh.creation.icosphere(subdivisions=1, radius=0.025)
        light.apply_translation((wing_le_x - 0.09, y, wing_z + dihedral * abs(y) / half_span))
        parts.append(Part(material.value, light, material))
    return parts


def quadrotor_parts() -> list[Part]:
    """An X-frame quadrotor: body plate, arms, motors, rotor discs, canopy, camera, legs, nav lights."""
    r = QUAD_DIAGONAL_M / 2
    body = trimesh.util.concatenate(
        [
            _prism(
                np.array([(-0.08, -0.055, -0.02), (0.08, -0.055, -0.02), (0.08, 0.055, -0.02), (-0.08, 0.055, -0.02)]),
                np.array([(-0.08, -0.055, 0.02), (0.08, -0.055, 0.02), (0.08, 0.055, 0.02), (-0.08, 0.055, 0.02)]),
            ),
        ]
    )
    arms, motors, rotors = [], [], []
    for k in range(4):
        a = math.pi / 4 + k * math.pi / 2  # front-left, rear-left, rear-right, front-right
        end = (r * math.cos(a), r * math.sin(a), 0.0)
        arms.append(_rod((0.0, 0.0, 0.0), end, 0.014))
        motors.append(_disc(0.022, 0.035, (end[0], end[1], 0.02)))
        rotors.append(_disc(QUAD_PROP_DIAMETER_M / 2, 0.004, (end[0], end[1], 0.042), sections=28))
    canopy = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    canopy.apply_scale((0.07, 0.05, 0.035))
    canopy.apply_translation((0.0, 0.0, 0.025))
    camera = trimesh.creation.icosphere(subdivisions=1, radius=0.025)
    camera.apply_translation((0.10, 0.0, -0.025))  # gimbal under the nose: which way is forward
    legs = trimesh.util.concatenate(
        [_rod((0.0, s * 0.05, -0.02), (0.0, s * 0.09, -0.12), 0.006) for s in (1, -1)]
        + [_rod((-0.08, s * 0.09, -0.12), (0.08, s * 0.09, -0.12), 0.006) for s in (1, -1)]
    )
    parts = [
        Part("body", body, Material.CAMP),
        Part("arms", trimesh.util.concatenate(arms), Material.CAMP),
        Part("rotors", trimesh.util.concatenate(rotors), Material.CAMP_LIGHT),
        Part("motors", trimesh.util.concatenate(motors), Material.TRIM),
        Part("canopy", canopy, Material.TRIM),
        Part("camera", camera, Material.TRIM),
        Part("legs", legs, Material.TRIM),
    ]
    for material, y in ((Material.NAV_LEFT, 1.0), (Material.NAV_RIGHT, -1.0)):
        light = trimesh.creation.icosphere(subdivisions=1, radius=0.012)
        light.apply_translation((r * math.cos(math.pi / 4), y * r * math.sin(math.pi / 4), -0.012))
        parts.append(Part(material.value, light, material))
    return parts


def build_parts(kind: VehicleKind) -> list[Part]:
    return quadrotor_parts() if kind is VehicleKind.QUADROTOR else fixed_wing_parts()


# -- glTF ----------------------------------------------------------------------------

FLU_TO_GLTF = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], float)
"""Body FLU (x forward, y left, z up) → glTF (+X left, +Y up, +Z forward); a rotation."""
GLTF_TO_FLU = FLU_TO_GLTF.T


def srgb_to_linear(rgb: tuple[int, int, int]) -> list[float]:
    """glTF colour factors are linear; camp colours are sRGB."""
    out = []
    for c in rgb:
        x = c / 255.0
        out.append(x / 12.92 if x <= 0.04045 else ((x + 0.055) / 1.055) ** 2.4)
    return out


def _pbr(material: Material, rgb: tuple[int, int, int]) -> PBRMaterial:
    linear = srgb_to_linear(rgb)
    emissive = [c * 0.6 for c in linear] if material in (Material.NAV_LEFT, Material.NAV_RIGHT) else None
    return PBRMaterial(
        name=material.value,
        baseColorFactor=[*linear, 1.0],
        metallicFactor=0.0,
        roughnessFactor=0.9,
        emissiveFactor=emissive,
        doubleSided=True,
    )


def _scene(parts: list[Part], colors: dict[Material, tuple[int, int, int]], transform: np.ndarray) -> trimesh.Scene:
    scene = trimesh.Scene()
    for part in parts:
        mesh = part.mesh.copy()
        mesh.apply_transform(transform)
        mesh.visual = trimesh.visual.TextureVisuals(material=_pbr(part.material, colors[part.material]))
        scene.add_geometry(mesh, geom_name=part.name, node_name=part.name)
    return scene


def asset_glb(kind: VehicleKind) -> bytes:
    """The asset file's bytes as this module builds them (glTF axes, placeholder camp colour)."""
    colors = {**FIXED_RGB, Material.CAMP: PLACEHOLDER_RGB, Material.CAMP_LIGHT: PLACEHOLDER_RGB}
    return _scene(build_parts(kind), colors, FLU_TO_GLTF).export(file_type="glb")


def write_assets(directory: Path = ASSETS_DIR) -> list[Path]:
    """(Re)generate the glTF files."""
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for kind in VehicleKind:
        path = directory / kind.asset.name
        path.write_bytes(asset_glb(kind))
        out.append(path)
    return out


@functools.cache
def load_model(kind: VehicleKind) -> tuple[Part, ...]:
    """The model's parts read from its glTF file, in FLU metres."""
    path = kind.asset
    try:
        scene = trimesh.load(path, file_type="glb", force="scene")
    except Exception as exc:
        raise FileNotFoundError(
            f"vehicle model {path} cannot be read ({exc}); regenerate it with `python -m imflysim.referee.meshes`"
        ) from exc
    parts = []
    for name, mesh in _named_meshes(scene):
        material = Material(mesh.visual.material.name)
        flu = mesh.copy()
        flu.apply_transform(GLTF_TO_FLU)
        parts.append(Part(name, flu, material))
    return tuple(parts)


def _named_meshes(scene: trimesh.Scene) -> list[tuple[str, trimesh.Trimesh]]:
    """(node name, mesh in the scene's frame) for every geometry node."""
    out = []
    for node in scene.graph.nodes_geometry:
        transform, geom_name = scene.graph[node]
        mesh = scene.geometry[geom_name].copy()
        mesh.apply_transform(transform)
        out.append((node, mesh))
    return out


def lighter(rgb: tuple[int, int, int], amount: float = 0.45) -> tuple[int, int, int]:
    """``rgb`` mixed with white (rotor discs: the camp colour, lighter)."""
    return tuple(int(round(c + (255 - c) * amount)) for c in rgb)  # type: ignore[return-value]


@functools.lru_cache(maxsize=64)
def camp_glb(kind: VehicleKind, camp_rgb: tuple[int, int, int]) -> bytes:
    """The model in FLU (the frame the referee poses) with the camp's colours, as GLB bytes.

    One mesh with its colours per vertex: viser draws a batched glTF's meshes merged
    into one geometry, and with several materials it painted parts in the wrong one.
    Vertex colours are linear, as glTF's are.
    """
    colors = {**FIXED_RGB, Material.CAMP: camp_rgb, Material.CAMP_LIGHT: lighter(camp_rgb)}
    pieces = []
    for part in load_model(kind):
        mesh = trimesh.Trimesh(np.asarray(part.mesh.vertices), np.asarray(part.mesh.faces), process=False)
        linear = np.array(srgb_to_linear(colors[part.material]))
        rgba = np.append(np.round(linear * 255), 255).astype(np.uint8)
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.tile(rgba, (len(mesh.vertices), 1)))
        pieces.append(mesh)
    return trimesh.util.concatenate(pieces).export(file_type="glb")


def bounds_flu(kind: VehicleKind) -> np.ndarray:
    """(2, 3) min/max corner of the model in FLU metres."""
    return np.array(trimesh.util.concatenate([p.mesh for p in load_model(kind)]).bounds)


def vertices_faces(vehicle_type: str) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices float32 (V, 3), faces uint32 (F, 3))`` of the whole model (FLU), for picking and tests."""
    mesh = trimesh.util.concatenate([p.mesh for p in load_model(VehicleKind.of(vehicle_type))])
    return np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces, dtype=np.uint32)


# -- true size per aircraft model ------------------------------------------------------


def true_scale(kind: VehicleKind, size_m: float | None) -> float:
    """Scale that draws ``kind``'s model at a real span (or diagonal) of ``size_m`` (None: as built)."""
    if size_m is None or not math.isfinite(size_m) or size_m <= 0:
        return 1.0
    return float(size_m) / kind.reference_size_m


@functools.cache
def aircraft_size_m(model: str, aircraft_dir: Path | None = None) -> float | None:
    """The real span (fixed wing) or motor-to-motor diagonal (multicopter) of an aircraft model.

    Ours: ``span_m`` / ``diagonal_m`` in ``aircraft/<model>/imflysim.yaml``; stock JSBSim
    models: ``metrics/wingspan`` of their XML. None when neither says (then the
    reference size is drawn).
    """
    import xml.etree.ElementTree as ET

    import yaml

    from imflysim.physics import models

    try:
        spec = models.resolve_model(model, aircraft_dir or models.DEFAULT_AIRCRAFT_DIR)
    except Exception:
        return None
    own = spec.aircraft_path / model / "imflysim.yaml"
    if own.is_file():
        data = yaml.safe_load(own.read_text()) or {}
        for key in ("span_m", "diagonal_m"):
            if isinstance(data.get(key), (int, float)):
                return float(data[key])
    xml = spec.aircraft_path / model / f"{model}.xml"
    try:
        span = ET.parse(xml).getroot().find("metrics/wingspan")
    except (OSError, ET.ParseError):
        return None
    if span is None or not (span.text or "").strip():
        return None
    unit = {"FT": 0.3048, "M": 1.0, "IN": 0.0254}.get((span.get("unit") or "FT").upper())
    return None if unit is None else float(span.text) * unit


if __name__ == "__main__":
    for p in write_assets():
        print(p, p.stat().st_size, "bytes")
