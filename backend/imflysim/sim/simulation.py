"""The simulation: a scenario's nodes in shards, stepped in lockstep.

A plain synchronous object (no threads, no clocks): :meth:`Simulation.step` advances
every shard by one snapshot period — a fixed number of physics frames — and returns
an immutable :class:`Snapshot`. Pacing, pause and threads belong to ``runner.py``.

It is the coordinator of the shard boundary (``sim/boundary.py``): callers send nodes
commands with :meth:`Simulation.submit` (any thread; the result comes back through a
callback), each boundary's commands go to their shards with the step, and what callers
read comes back in the snapshot (states, the autopilot status table, the boundary's
events). :meth:`Simulation.apply_pending` applies the waiting commands without
stepping (a paused simulation answers at once); :meth:`Simulation.command` is the
synchronous form for whoever steps the simulation itself (headless scripts, tests).
Same scenario, seed and command schedule ⇒ the same trajectories, bit for bit.
"""

from __future__ import annotations

import dataclasses
import logging
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from imflysim.autopilot.estimator import EstimatorKind
from imflysim.autopilot.fleet import EstimateTable
from imflysim.autopilot.status import AutopilotTable
from imflysim.frames import ned_to_geodetic
from imflysim.physics.environment import Environment
from imflysim.physics.fdm import STATE_FIELDS, InitialState
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.physics.terrain import Heightmap, load_heightmap
from imflysim.px4sim.lockstep import Px4NodeSetup
from imflysim.schema.px4 import AutopilotKind, Px4Spec
from imflysim.schema.scenario import Scenario
from imflysim.sim.boundary import CommandQueue, Request, SetActuators
from imflysim.sim.layout import group_positions
from imflysim.sim.missions import apply_missions
from imflysim.sim.node import NodeInfo, NodeSpec
from imflysim.sim.sensing import SensorContext
from imflysim.sim.shard import Shard, ShardSample
from imflysim.sim.snapshot import Snapshot

log = logging.getLogger(__name__)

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
    if spec is None:
        return None
    o = scenario.origin
    return load_heightmap(spec, scenario.terrain_elevation_m, None, scenario.name, (o.lat_deg, o.lon_deg, o.alt_m))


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
                    environment=environment
                    if terrain is None
                    else dataclasses.replace(environment, terrain_elevation_m=float(terrain.elevation_m(north, east))),
                    seed=node_seed(scenario.seed, node_id),
                    trim=group.trim,
                    aircraft_dir=aircraft_dir,
                    autopilot=group.autopilot is AutopilotKind.BUILTIN,
                    px4=_px4_setup(scenario, group, len(specs)) if group.autopilot is AutopilotKind.PX4 else None,
                    sensors=group.sensors,
                    estimator=EstimatorKind(group.estimator),
                )
            )
    return specs


def _px4_setup(scenario: Scenario, group, index: int) -> Px4NodeSetup:
    """Node ``index`` of a PX4 group: TCP port ``tcp_port_base + index``, system id ``index + 1`` (PX4 ``-i index``)."""
    spec = group.px4 or Px4Spec()
    o = scenario.origin
    zones = tuple(scenario.environment.gps_outage_zones)
    return Px4NodeSetup(
        spec=spec,
        sensors=group.sensors,
        group=group.name,
        tcp_port=spec.tcp_port_base + index,
        system_id=index + 1,
        start_time=scenario.start_time,
        origin=(o.lat_deg, o.lon_deg, o.alt_m),
        outage_zones=zones,
    )


class Simulation:
    """All nodes of a scenario, stepped in lockstep at a fixed physics rate."""

    def __init__(
        self, scenario: Scenario, aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR, shard_size: int = DEFAULT_SHARD_SIZE
    ):
        self.scenario = scenario
        self.dt_s = 1.0 / scenario.physics.rate_hz
        self.frames_per_snapshot = int(round(scenario.physics.rate_hz / scenario.physics.snapshot_hz))
        specs = build_node_specs(scenario, aircraft_dir)
        self.nodes: tuple[NodeInfo, ...] = tuple(s.info for s in specs)
        self._origin = (scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
        context = SensorContext(
            scenario.physics.rate_hz, scenario.start_time, self._origin, tuple(scenario.environment.gps_outage_zones)
        )
        self.terrain = terrain_of(scenario)
        self.shards = [
            Shard(specs[i : i + shard_size], self.dt_s, self._origin, self.snapshot_period_s, context, self.terrain)
            for i in range(0, len(specs), shard_size)
        ]
        self._shard_of = (
            np.concatenate([np.full(len(sh.indices), k, dtype=np.intp) for k, sh in enumerate(self.shards)])
            if self.shards
            else np.zeros(0, dtype=np.intp)
        )
        self.commands = CommandQueue(len(self.nodes))
        """Commands waiting for the next boundary (:meth:`submit` puts them there)."""
        self._listeners: list[Callable[[Snapshot], None]] = []
        self.frame = 0
        self.latest = self._snapshot([s.sample() for s in self.shards])
        if any(g.mission is not None for g in scenario.groups):
            apply_missions(self)

    @property
    def time_s(self) -> float:
        return self.frame * self.dt_s

    @property
    def snapshot_period_s(self) -> float:
        return self.frames_per_snapshot * self.dt_s

    # -- the shard boundary ---------------------------------------------------------------
    def submit(self, node_index: int, command, on_reply: Callable | None = None) -> int:
        """Queue ``command`` (``autopilot.commands``, ``boundary.SetActuators``) for node ``node_index``;
        it is applied at the next snapshot boundary and ``on_reply(result)`` is called then, on the
        stepping thread. Thread-safe; returns the request id. Bad input raises here and queues nothing."""
        return self.commands.submit(node_index, command, on_reply)

    def close(self) -> None:
        """Release the shards' outside resources (PX4 links); the simulation is not stepped again."""
        for shard in self.shards:
            shard.close()

    def command(self, node_index: int, command):
        """Apply ``command`` now and return its result: :meth:`submit` and :meth:`apply_pending`.
        Only for whoever steps this simulation itself (no runner thread stepping it)."""
        box: list = []
        self.commands.submit(node_index, command, box.append)
        self.apply_pending()
        return box[0]

    def apply_pending(self) -> Snapshot:
        """Apply the waiting commands at the current frame without stepping; the snapshot (same frame,
        the status after the commands, their events) is published as :attr:`latest`."""
        requests = self.commands.take()
        if not requests:
            return self.latest
        return self._publish([shard.step(0, part) for shard, part in zip(self.shards, self._split(requests))])

    def add_listener(self, fn: Callable[[Snapshot], None]) -> None:
        """Call ``fn(snapshot)`` with every snapshot this simulation makes (a step, or commands applied),
        on the stepping thread, after the commands' callbacks. Keep it short."""
        self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[Snapshot], None]) -> None:
        if fn in self._listeners:
            self._listeners.remove(fn)

    def _split(self, requests: list[Request]) -> list[list[Request]]:
        """The requests per shard (submission order kept); logged with the frame they are applied at."""
        self.commands.record(self.frame, requests)
        if len(self.shards) == 1:
            return [requests]
        parts: list[list[Request]] = [[] for _ in self.shards]
        for r in requests:
            parts[int(self._shard_of[r.node_index])].append(r)
        return parts

    def step(self) -> Snapshot:
        """Apply the waiting commands, then advance one snapshot period (``frames_per_snapshot`` physics frames)."""
        requests = self.commands.take()
        parts = self._split(requests) if requests else [()] * len(self.shards)
        samples = [shard.step(self.frames_per_snapshot, part) for shard, part in zip(self.shards, parts)]
        self.frame += self.frames_per_snapshot
        return self._publish(samples)

    def _publish(self, samples: list[ShardSample]) -> Snapshot:
        self.latest = snapshot = self._snapshot(samples)
        for s in samples:
            if s.replies:
                self.commands.settle(s.replies)
        for fn in self._listeners:
            try:
                fn(snapshot)
            except Exception:  # a listener must never stop the simulation
                log.exception("snapshot listener failed")
        return snapshot

    def _snapshot(self, samples: list[ShardSample]) -> Snapshot:
        n = len(self.nodes)
        sensors = tuple(
            (s.indices[rows], frame) for s in samples if s.sensors is not None for rows, frame in s.sensors.groups
        )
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
            events = samples[0].events
        else:
            states = np.empty((n, len(STATE_FIELDS)))
            status = np.empty(n, dtype=np.int8)
            reasons = {}
            for s in samples:
                states[s.indices] = s.states
                status[s.indices] = s.status
                reasons.update(s.crash_reasons)
            parts = [(s.indices, s.autopilot) for s in samples if s.autopilot is not None]
            table = AutopilotTable.gather(n, parts) if parts else None
            events = tuple(e for s in samples for e in s.events)
        return Snapshot(
            self.frame,
            self.time_s,
            self.nodes,
            states,
            status,
            reasons,
            self._origin,
            table,
            events,
            sensors=sensors,
            estimates=estimates,
        )

    def set_weather(self, environment_spec) -> None:
        """Change the weather (wind with its profile and gusts, turbulence) from the next snapshot on.

        ``environment_spec`` is a :class:`~imflysim.schema.scenario.EnvironmentSpec` (already validated; a
        ``weather`` preset in it is applied). Terrain and outage zones stay the scenario's."""
        environment = environment_of(self.scenario, environment_spec)
        for shard in self.shards:
            shard.set_environment(environment)
        self.scenario = self.scenario.model_copy(
            update={
                "environment": self.scenario.environment.model_copy(
                    update={
                        "weather": environment_spec.weather,
                        "wind": environment_spec.wind,
                        "turbulence": environment_spec.turbulence,
                    }
                )
            }
        )

    def set_actuators(self, node_index: int, values) -> None:
        """Command one node's actuators (PX4 output order) from the next frame on (:meth:`command`)."""
        self.command(node_index, SetActuators(tuple(float(v) for v in values)))
