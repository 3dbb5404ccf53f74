"""What a camera's frame shows, built from a snapshot: the vehicles, the ground, the light and the heat.

The camera reads :class:`~imflysim.sim.snapshot.Snapshot` objects only (the shard
boundary): positions, attitudes, camps, control positions, airspeeds. A
:class:`SceneSource` holds what does not change during a run — the scenario's origin,
date, terrain and map image, each node's airframe (size and engine, from its JSBSim
model) — and each node's motor heat (:class:`~imflysim.camera.thermal.MotorHeat`); its
:meth:`SceneSource.world` gives a :class:`World` for one instant.

The ground is a :class:`Terrain`: flat at the scenario's terrain elevation today; the
sensors' terrain (heightmaps) plugs in here by giving another ``height_amsl_m``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Protocol

import numpy as np

from imflysim.camera import thermal
from imflysim.camera.sun import SunState, sun_state
from imflysim.camera.view import NED_TO_ENU, rotation_ned_from_frd
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, Airframe, airframe, resolve_model
from imflysim.schema.scenario import Scenario
from imflysim.sim.node import NodeInfo
from imflysim.sim.snapshot import FIELD_INDEX, Snapshot

log = logging.getLogger(__name__)

EARTH_RADIUS_M = 6_371_000.0
"""For the ground's drop below the origin's tangent plane (``d²/2R``; docs/conventions.md)."""


class Terrain(Protocol):
    """The ground's height: what the camera draws (and, later, what the sensors' terrain model gives)."""

    def height_amsl_m(self, east_m: np.ndarray, north_m: np.ndarray) -> np.ndarray:
        """Terrain height above mean sea level at local ENU points of the scenario frame."""
        ...


@dataclass(frozen=True)
class FlatTerrain:
    elevation_m: float

    def height_amsl_m(self, east_m: np.ndarray, north_m: np.ndarray) -> np.ndarray:
        return np.full(np.broadcast(east_m, north_m).shape, self.elevation_m)


@dataclass(frozen=True, eq=False)
class MapTexture:
    """The scenario's ground image, centred on the origin, its top edge to the north."""

    rgb: np.ndarray
    """(H, W, 3) uint8, row 0 the northern edge."""
    width_m: float
    height_m: float


@dataclass(frozen=True, eq=False)
class Vehicles:
    """Every vehicle a frame may show (n rows)."""

    index: np.ndarray
    """(n,) node index in the snapshot; the id buffer holds ``index + 1``."""
    position_enu_m: np.ndarray
    rotation_enu_from_frd: np.ndarray
    """(n, 3, 3)."""
    color_rgb: np.ndarray
    """(n, 3) camp colours, linear 0..1."""
    vehicle_type: tuple[str, ...]
    span_m: np.ndarray
    airframe_k: np.ndarray
    motor_k: np.ndarray
    """(n, 4) per motor slot."""
    propeller_k: np.ndarray


@dataclass(frozen=True, eq=False)
class World:
    """Everything a camera at one instant may see."""

    time_s: float
    frame: int
    sun: SunState
    heat: thermal.ThermalEnvironment
    terrain: Terrain
    origin_alt_m: float
    terrain_alt_m: float
    map: MapTexture | None
    vehicles: Vehicles


def srgb_to_linear(hex_color: str) -> np.ndarray:
    c = np.array([int(hex_color[k : k + 2], 16) for k in (1, 3, 5)]) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def throttle_per_slot(info: NodeInfo, controls: np.ndarray) -> np.ndarray:
    """(4,) throttle of each motor slot from a node's control positions (``ctrl0..3`` of the snapshot)."""
    out = np.zeros(4)
    if info.vehicle_type == "multicopter":
        out[:] = controls[:4]
    elif "throttle" in info.control_names[:4]:
        out[0] = controls[info.control_names.index("throttle")]
    return out


def load_map(scenario: Scenario, scenarios_dir: Path | None) -> MapTexture | None:
    """The scenario's map image, or ``None`` (none given, or unreadable: logged, the procedural ground instead)."""
    spec = scenario.environment.map
    if spec is None or scenarios_dir is None:
        return None
    try:
        from PIL import Image

        with Image.open(scenarios_dir / spec.image) as image:
            rgb = np.asarray(image.convert("RGB"))
    except Exception as exc:  # a broken map image must not stop the camera
        log.warning("map image %s not used by the cameras: %s", scenarios_dir / spec.image, exc)
        return None
    return MapTexture(rgb=rgb, width_m=spec.width_m, height_m=spec.height_m)


class SceneSource:
    """One scenario's static scene and each node's motor heat; :meth:`world` for each frame."""

    def __init__(
        self,
        scenario: Scenario,
        nodes: tuple[NodeInfo, ...],
        scenarios_dir: Path | None = None,
        aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR,
        terrain: Terrain | None = None,
    ):
        self.scenario = scenario
        self.nodes = nodes
        self.node_ids = tuple(n.node_id for n in nodes)
        self.terrain: Terrain = terrain or FlatTerrain(scenario.terrain_elevation_m)
        self.map = load_map(scenario, scenarios_dir)
        frames = {n.model: airframe(resolve_model(n.model, aircraft_dir)) for n in nodes}
        self.airframes: tuple[Airframe, ...] = tuple(frames[n.model] for n in nodes)
        self.span_m = np.array([a.span_m for a in self.airframes])
        self.full_rise_k = np.array([thermal.MOTOR_RISE_AT_FULL_THROTTLE_K[a.engine] for a in self.airframes])
        self.color_rgb = np.stack([srgb_to_linear(n.color) for n in nodes]) if nodes else np.zeros((0, 3))
        self.multicopter = np.array([n.vehicle_type == "multicopter" for n in nodes], dtype=bool)
        self.motor_heat = thermal.MotorHeat()
        self._heat_time_s: float | None = None
        self._motor_k = np.zeros((len(nodes), 4))

    def sun_at(self, time_s: float) -> SunState:
        o = self.scenario.origin
        return sun_state(self.scenario.start_time + timedelta(seconds=time_s), o.lat_deg, o.lon_deg)

    def world(self, snapshot: Snapshot) -> World:
        """The :class:`World` of ``snapshot`` (one of this scenario's)."""
        sc = self.scenario
        sun = self.sun_at(snapshot.time_s)
        heat = thermal.thermal_environment(sun, sc.terrain_elevation_m, sc.environment.wind.speed_mps)
        states = snapshot.states
        ctrl = states[:, [FIELD_INDEX[f"ctrl{k}"] for k in range(4)]]
        throttle = (
            np.stack([throttle_per_slot(info, ctrl[info.index]) for info in snapshot.nodes])
            if snapshot.nodes
            else np.zeros((0, 4))
        )
        if self._heat_time_s != snapshot.time_s:  # several cameras of one instant share one update
            self._motor_k = self.motor_heat.update(snapshot.time_s, self.node_ids, throttle, self.full_rise_k)
            self._heat_time_s = snapshot.time_s
        speed = np.where(
            self.multicopter,
            np.maximum(states[:, FIELD_INDEX["tas_mps"]], thermal.ROTOR_DOWNWASH_MPS),
            states[:, FIELD_INDEX["tas_mps"]],
        )
        chord = np.where(self.multicopter, 0.1 * self.span_m / 0.45, 0.125 * self.span_m)  # a wing's mean chord
        alt = states[:, FIELD_INDEX["alt_amsl_m"]]
        airframe_k = thermal.airframe_temperature_k(heat, alt, speed, chord)
        running = self.full_rise_k > 0
        motor_k = airframe_k[:, None] + np.where(running[:, None], self._motor_k, 0.0)
        propeller_k = np.asarray(thermal.air_temperature_k(alt, sun.local_solar_hour))
        rot = NED_TO_ENU @ rotation_ned_from_frd(snapshot.quat_wxyz)
        vehicles = Vehicles(
            index=np.arange(len(snapshot.nodes)),
            position_enu_m=snapshot.ned_m @ NED_TO_ENU.T,
            rotation_enu_from_frd=rot,
            color_rgb=self.color_rgb,
            vehicle_type=tuple(n.vehicle_type for n in snapshot.nodes),
            span_m=self.span_m,
            airframe_k=airframe_k,
            motor_k=motor_k,
            propeller_k=propeller_k,
        )
        return World(
            time_s=snapshot.time_s,
            frame=snapshot.frame,
            sun=sun,
            heat=heat,
            terrain=self.terrain,
            origin_alt_m=sc.origin.alt_m,
            terrain_alt_m=sc.terrain_elevation_m,
            map=self.map,
            vehicles=vehicles,
        )


def ground_drop_m(east_m: np.ndarray, north_m: np.ndarray) -> np.ndarray:
    """How far a point of the ellipsoid's surface lies below the origin's tangent plane (``d²/2R``)."""
    return (np.square(east_m) + np.square(north_m)) / (2.0 * EARTH_RADIUS_M)


def horizon_distance_m(height_m: float) -> float:
    return math.sqrt(max(height_m, 1.0) * 2.0 * EARTH_RADIUS_M)
