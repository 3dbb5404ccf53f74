"""The simulation: a scenario's nodes in shards, stepped in lockstep.

A plain synchronous object (no threads, no clocks): :meth:`Simulation.step` advances
every shard by one snapshot period — a fixed number of physics frames — and returns
an immutable :class:`Snapshot`. Pacing, pause and threads belong to ``runner.py``.
Same scenario and seed ⇒ the same trajectories, bit for bit.
"""

from __future__ import annotations

import dataclasses
import zlib
from pathlib import Path

import numpy as np

from imflysim.physics.environment import Environment
from imflysim.physics.terrain import Heightmap, load_heightmap
from imflysim.physics.fdm import STATE_FIELDS, InitialState
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.frames import ned_to_geodetic
from imflysim.schema.scenario import Scenario
from imflysim.sim.layout import group_positions
from imflysim.sim.node import NodeInfo, NodeSpec
from imflysim.autopilot.fleet import AutopilotTable, EstimateTable
from imflysim.autopilot.vehicle import Autopilot
from imflysim.sim.missions import apply_missions
from imflysim.sim.sensing import SensorContext
from imflysim.sim.shard import Shard
from imflysim.sim.snapshot import Snapshot

DEFAULT_SHARD_SIZE = 10_000


def node_seed(scenario_seed: int, node_id: str) -> int:
    """A per-node seed derived from the scenario seed and the node id (stable across runs)."""
    return zlib.crc32(f"{scenario_seed}:{node_id}".encode()) & 0x7FFFFFFF


def environment_of(scenario: Scenario, env_spec=None) -> Environment:
    """The physics environment of a scenario's ``environment`` section (or of ``env_spec``, a new one)."""
    env_spec = scenario.environment if env_spec is None else env_spec
    wind = env_spec.wind
    return Environment(
        terrain_elevation_m=scenario.terrain_elevation_m,
        wind_speed_mps=wind.speed_mps,
        wind_from_deg=wind.from_deg,
        turbulence=env_spec.turbulence.type,
        turbulence_severity=env_spec.turbulence.severity,
        wind_profile=wind.profile.type,
        wind_reference_height_m=wind.profile.reference_height_m,
        wind_profile_exponent=wind.profile.exponent,
        wind_roughness_m=wind.profile.roughness_m,
        gust_amplitude_mps=wind.gusts.amplitude_mps,
        gust_duration_s=wind.gusts.duration_s,
        gust_interval_s=wind.gusts.interval_s,
    )


def terrain_of(scenario: Scenario) -> Heightmap | None:
    """The scenario's heightmap (``None``: flat terrain at ``terrain_elevation_m``)."""
    spec = scenario.environment.terrain
    return None if spec is None else load_heightmap(spec, scenario.terrain_elevation_m, None, scenario.name)


def build_node_specs(scenario: Scenario, aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR) -> list[NodeSpec]:
    """Turn a scenario into one :class:`NodeSpec` per node, in node-index order."""
    environment = environment_of(scenario)
    colors = {c.name: c.color for c in scenario.camps}
    o = scenario.origin
    terrain = terrain_of(scenario)
    specs: list[NodeSpec] = []
    for group in scenario.groups:
        model = resolve_model(group.model, aircraft_dir)
        airspeed = group.airspeed_mps
        if airspeed is None:
            airspeed = (model.cruise_airspeed_mps or 0.0) if model.type == "fixed_wing" else 0.0
        for node_id, (north, east) in zip(group.node_ids(), group_positions(group)):
            lat, lon, _ = ned_to_geodetic(north, east, 0.0, o.lat_deg, o.lon_deg, o.alt_m)
            info = NodeInfo(
                index=len(specs),
                node_id=node_id,
                group=group.name,
                camp=group.camp,
                color=colors[group.camp],
                model=model.name,
                vehicle_type=model.type,
                link=group.link,
                control_names=model.control_names,
            )
            specs.append(
                NodeSpec(
                    info=info,
                    initial=InitialState(
                        lat_deg=float(lat),
                        lon_deg=float(lon),
                        alt_agl_m=group.altitude_m,
                        heading_deg=group.heading_deg,
                        airspeed_mps=airspeed if group.altitude_m > 0 else 0.0,
                    ),
                    environment=environment if terrain is None else dataclasses.replace(
                        environment, terrain_elevation_m=float(terrain.elevation_m(north, east))),
                    seed=node_seed(scenario.seed, node_id),
                    trim=group.trim,
                    aircraft_dir=aircraft_dir,
                    autopilot=group.autopilot,
                    sensors=group.sensors,
                    estimator=group.estimator,
                )
            )
    return specs


class Simulation:
    """All nodes of a scenario, stepped in lockstep at a fixed physics rate."""

    def __init__(self, scenario: Scenario, aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR,
                 shard_size: int = DEFAULT_SHARD_SIZE):
        self.scenario = scenario
        self.dt_s = 1.0 / scenario.physics.rate_hz
        self.frames_per_snapshot = int(round(scenario.physics.rate_hz / scenario.physics.snapshot_hz))
        specs = build_node_specs(scenario, aircraft_dir)
        self.nodes: tuple[NodeInfo, ...] = tuple(s.info for s in specs)
        self._origin = (scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
        context = SensorContext(scenario.physics.rate_hz, scenario.start_time, self._origin,
                                tuple(scenario.environment.gps_outage_zones))
        self.terrain = terrain_of(scenario)
        self.shards = [Shard(specs[i : i + shard_size], self.dt_s, self._origin, self.snapshot_period_s, context,
                             self.terrain) for i in range(0, len(specs), shard_size)]
        self.frame = 0
        self.latest = self._snapshot([s.sample() for s in self.shards])
        if any(g.mission is not None for g in scenario.groups):
            apply_missions(self)
            self.latest = self._snapshot([s.sample() for s in self.shards])

    @property
    def time_s(self) -> float:
        return self.frame * self.dt_s

    @property
    def snapshot_period_s(self) -> float:
        return self.frames_per_snapshot * self.dt_s

    def step(self) -> Snapshot:
        """Advance one snapshot period (``frames_per_snapshot`` physics frames)."""
        samples = [shard.step(self.frames_per_snapshot) for shard in self.shards]
        self.frame += self.frames_per_snapshot
        self.latest = self._snapshot(samples)
        return self.latest

    def _snapshot(self, samples) -> Snapshot:
        n = len(self.nodes)
        sensors = tuple((s.indices[rows], frame) for s in samples if s.sensors is not None
                        for rows, frame in s.sensors.groups)
        estimates = None
        if any(s.estimates is not None for s in samples):
            if len(samples) == 1:
                estimates = samples[0].estimates
            else:
                cols = [np.array(a) for a in EstimateTable.empty(n).__dict__.values()]
                for s in samples:
                    if s.estimates is not None:
                        for col, part in zip(cols, s.estimates.__dict__.values()):
                            col[s.indices] = part
                estimates = EstimateTable(*cols)
        if len(samples) == 1:
            states, status, reasons = samples[0].states, samples[0].status, samples[0].crash_reasons
            table = samples[0].autopilot
        else:
            states = np.empty((n, len(STATE_FIELDS)))
            status = np.empty(n, dtype=np.int8)
            reasons = {}
            table = None
            if any(s.autopilot is not None for s in samples):
                cols = [np.array(a) for a in AutopilotTable.empty(n).__dict__.values()]
            for s in samples:
                states[s.indices] = s.states
                status[s.indices] = s.status
                reasons.update(s.crash_reasons)
                if s.autopilot is not None:
                    for col, part in zip(cols, s.autopilot.__dict__.values()):
                        col[s.indices] = part
            if any(s.autopilot is not None for s in samples):
                table = AutopilotTable(*cols)
        return Snapshot(self.frame, self.time_s, self.nodes, states, status, reasons, self._origin, table, sensors,
                        estimates)

    # -- autopilots ------------------------------------------------------------------
    def autopilot(self, node_index: int) -> Autopilot | None:
        """The node's :class:`~imflysim.autopilot.interface.AutopilotHandle` (``None``: no autopilot)."""
        for shard in self.shards:
            hit = np.nonzero(shard.indices == node_index)[0]
            if hit.size:
                return shard.fleet.handle(int(hit[0])) if shard.fleet is not None else None
        raise IndexError(node_index)

    def autopilots(self) -> list[Autopilot | None]:
        """Every node's handle, in node-index order."""
        return [self.autopilot(i) for i in range(len(self.nodes))]

    def set_weather(self, environment_spec) -> None:
        """Change the weather (wind with its profile and gusts, turbulence) from the next snapshot on.

        ``environment_spec`` is a :class:`~imflysim.schema.scenario.EnvironmentSpec` (already validated; a
        ``weather`` preset in it is applied). Terrain and outage zones stay the scenario's."""
        environment = environment_of(self.scenario, environment_spec)
        for shard in self.shards:
            shard.set_environment(environment)
        self.scenario = self.scenario.model_copy(update={"environment": self.scenario.environment.model_copy(
            update={"weather": environment_spec.weather, "wind": environment_spec.wind,
                    "turbulence": environment_spec.turbulence})})

    def set_actuators(self, node_index: int, values) -> None:
        """Command one node's actuators (PX4 output order) from the next frame on."""
        for shard in self.shards:
            hit = np.nonzero(shard.indices == node_index)[0]
            if hit.size:
                shard.set_actuators(int(hit[0]), values)
                return
        raise IndexError(node_index)
