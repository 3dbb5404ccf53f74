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

The shards run where their hosts run them (``sim/hosting.py``): in this process
(default), in worker processes (``workers``), or wherever a registered host kind puts
them; a step begins every host's step, then waits for each (the barrier), so the shards
fly at the same time. A host that dies or misses the barrier is reported
(:attr:`Simulation.faults`, :attr:`Simulation.on_fault`) and its nodes are LOST until
:meth:`Simulation.restart_host`, which resumes them where the host's last live sample had them
(``sim/restore.py``: the coordinator keeps a :class:`~imflysim.sim.restore.CommandJournal` of
what it routed to every node for that); the results do not depend on the hosts.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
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
from imflysim.sim.boundary import CommandQueue, Request, SendMessage, SetActuators
from imflysim.sim.companion import CompanionBoard
from imflysim.sim.datalink import SimulationLink
from imflysim.sim.host_mavlink import HostMavlink
from imflysim.sim.hosting import (
    DEFAULT_BARRIER_TIMEOUT_S,
    FaultKind,
    HostFault,
    HostInfo,
    InProcessHost,
    ShardHost,
    ShardSetup,
    host_factory,
    place,
)
from imflysim.sim.layout import group_positions
from imflysim.sim.missions import apply_missions
from imflysim.sim.node import NodeInfo, NodeSpec
from imflysim.sim.onboard import attach_onboard
from imflysim.sim.restore import CommandJournal, restore_records
from imflysim.sim.sensing import SensorContext
from imflysim.sim.shard import Shard, ShardSample
from imflysim.sim.snapshot import Snapshot
from imflysim.sim.swarm import SwarmCoordinator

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
                autopilot=group.autopilot,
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
    return attach_onboard(scenario, specs)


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


def _quiet(sample: ShardSample) -> ShardSample:
    """A sample published again: its replies were settled, its events told and its messages sent already."""
    if sample.replies or sample.events or sample.outbox or sample.onboard_events:
        return dataclasses.replace(sample, replies=(), events=(), outbox=(), onboard_events=())
    return sample


@dataclass
class StepTiming:
    """Totals over the steps so far (seconds): what ``imflysim bench`` reports per part."""

    steps: int = 0
    wall_s: float = 0.0
    """Every host's step, from the first ``begin_step`` to the last sample in hand."""
    shard_max_s: float = 0.0
    """The slowest shard's own step time (inside its host), summed over the steps."""
    shard_min_s: float = 0.0
    """The fastest shard's."""
    assembly_s: float = 0.0
    """Building the snapshot from the samples (and applied commands' snapshots)."""
    shard_cpu_s: float = 0.0
    """The CPU time of every shard's step, summed (on a loaded machine, less than their wall time)."""
    messages_cpu_s: float = 0.0
    """The CPU time the hosts' messages cost: the coordinator's (sending, waiting aside, unpickling) and the
    workers' (unpickling the call, pickling the sample; a step late). Load-proof, unlike ``transfer``."""
    idle_s: float = 0.0
    """The worker processes' idle time at the barrier, summed over the workers: each one's wait for a step's
    call after sending the step before (the coordinator's work between the two, the other workers' steps, the
    pipe, the wake-ups; wall time, which a loaded machine inflates). Per worker: over :attr:`idle_hosts`."""
    idle_hosts: int = 0
    """How many hosts reported their idle time, summed over the steps (0: none measures it)."""

    def add(
        self,
        wall_s: float,
        shard_max_s: float,
        shard_min_s: float,
        shard_cpu_s: float = 0.0,
        messages_cpu_s: float = 0.0,
        idle_s: float = 0.0,
        idle_hosts: int = 0,
    ) -> None:
        self.steps += 1
        self.idle_s += idle_s
        self.idle_hosts += idle_hosts
        self.shard_cpu_s += shard_cpu_s
        self.messages_cpu_s += messages_cpu_s
        self.wall_s += wall_s
        self.shard_max_s += shard_max_s
        self.shard_min_s += shard_min_s

    def per_step_ms(self) -> dict[str, float]:
        """Per step, in ms: stepping (slowest shard), imbalance (slowest − fastest), transfer (the rest of
        the barrier: messages, pickling, wake-ups), assembly, and a worker's idle time at the barrier (per
        worker and period; 0 without worker processes)."""
        n = max(1, self.steps)
        return {
            "stepping_ms": 1e3 * self.shard_max_s / n,
            "barrier_imbalance_ms": 1e3 * (self.shard_max_s - self.shard_min_s) / n,
            "transfer_ms": 1e3 * (self.wall_s - self.shard_max_s) / n,
            "assembly_ms": 1e3 * self.assembly_s / n,
            "shards_cpu_ms": 1e3 * self.shard_cpu_s / n,
            "messages_cpu_ms": 1e3 * self.messages_cpu_s / n,
            "worker_idle_ms": 1e3 * self.idle_s / max(1, self.idle_hosts),
        }


class Simulation:
    """All nodes of a scenario, stepped in lockstep at a fixed physics rate."""

    def __init__(
        self,
        scenario: Scenario,
        aircraft_dir: Path = DEFAULT_AIRCRAFT_DIR,
        shard_size: int = DEFAULT_SHARD_SIZE,
        workers: int = 1,
        host_kind: str | None = None,
        barrier_timeout_s: float = DEFAULT_BARRIER_TIMEOUT_S,
        in_process_shards: int = 0,
        host_mavlink: HostMavlink | None = None,
    ):
        """``workers`` > 1 places the nodes in that many shards (a group kept together where it can,
        ``hosting.place``), each hosted by ``host_kind`` (default ``worker``: a worker process); 1 keeps
        them in this process in shards of ``shard_size``. ``barrier_timeout_s``: how long a step waits
        for one shard before it is reported and dropped (``hosting.py``). ``in_process_shards``: the first
        that many of the ``workers`` shards stay in this process (it steps them while the others fly).
        ``host_mavlink``: the shards in other processes (worker, Ray actor) bind their nodes' MAVLink endpoints
        there, as it says (``sim/host_mavlink.py``; its ``nodes`` are filled in here); the server's MAVLink
        service leaves those nodes (:attr:`endpoints_elsewhere`) to them."""
        if workers < 1:
            raise ValueError(f"workers must be 1 or more, not {workers}")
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
        kind = host_kind or ("worker" if workers > 1 else "in-process")
        factory = host_factory(kind)
        self.host_kind = kind
        parts = (
            place(specs, workers)
            if workers > 1
            else [specs[i : i + shard_size] for i in range(0, len(specs), shard_size)]
        )
        self.hosts: list[ShardHost] = []
        """The shards' hosts (``sim/hosting.py``); nothing outside them holds a shard."""
        self.commands = CommandQueue(len(self.nodes))
        """Commands waiting for the next boundary (:meth:`submit` puts them there)."""
        self._hosts_asking: set[int] = set()
        """The hosts whose own MAVLink endpoints wait for a boundary between steps (``sim/host_mavlink.py``;
        a host may ask as soon as it is built)."""
        self._asking_lock = threading.Lock()
        hosted = (
            None
            if host_mavlink is None or kind == "in-process"
            else dataclasses.replace(host_mavlink, nodes=self.nodes, origin=self._origin)
        )
        elsewhere: set[int] = set()
        try:
            for k, part in enumerate(p for p in parts if p):
                setup = ShardSetup(tuple(part), self.dt_s, self._origin, self.snapshot_period_s, context, self.terrain)
                make = InProcessHost if k < in_process_shards else factory
                if hosted is not None and make is not InProcessHost:
                    setup = dataclasses.replace(setup, mavlink=hosted)
                    elsewhere.update(int(i) for i in setup.indices)
                host = make(k, setup, barrier_timeout_s)
                host.on_fault = self._host_fault
                host.on_commands_waiting = self._host_commands_waiting
                self.hosts.append(host)
            initial = [h.sample() for h in self.hosts]
        except BaseException:
            for host in self.hosts:
                host.close()
            raise
        self.endpoints_elsewhere: frozenset[int] = frozenset(elsewhere)
        """The nodes whose MAVLink endpoints their shard's host binds (the server's service binds the others)."""
        self._shard_of = np.zeros(len(specs), dtype=np.intp)
        for k, host in enumerate(self.hosts):
            self._shard_of[host.indices] = k
        self.journal = CommandJournal()
        """What was routed to each node that the snapshot does not carry (missions, parameters, offboard):
        a restarted host's nodes resume with it (:meth:`restart_host`)."""
        self._listeners: list[Callable[[Snapshot], None]] = []
        self._pending_environment: Environment | None = None
        """A weather change for the shards at the next step (:meth:`set_weather`, any thread)."""
        self._weather_lock = threading.Lock()
        self.faults: list[HostFault] = []
        """What happened to the hosts (a worker died, missed the barrier, was restarted), in order."""
        self._faults_lock = threading.Lock()
        self.fault_seen = threading.Event()
        """Set when a host fault has not been shown in a snapshot yet (:meth:`refresh` clears it)."""
        self.on_fault: Callable[[HostFault], None] | None = None
        """Told of every host fault, on the thread that saw it (the runner wakes its thread)."""
        self.timing = StepTiming()
        """Where the steps' time went (benchmarks read it)."""
        self.swarm = SwarmCoordinator(scenario, self.nodes, self.submit)
        """Detections, engagements and formation metrics (``sim/swarm.py``)."""
        self.companion = CompanionBoard(scenario, self.nodes)
        """The nodes' inboxes and detections for outside companion computers (``sim/companion.py``, REST/WS)."""
        self.frame = 0
        self.datalink = (
            SimulationLink(scenario, [h.indices for h in self.hosts], self.terrain, self.snapshot_period_s)
            if specs
            else None
        )
        """The data link between the nodes (``sim/datalink.py``): the shards' outboxes in, their inboxes out."""
        self.inbox_follows = self.datalink is not None and all(h.inbox_follows for h in self.hosts)
        """Whether the data link routes a boundary's messages while the hosts fly the next step (every host
        a worker process): see :meth:`step`."""
        self._route_pending: tuple[float, Snapshot, list] | None = None
        """(time, snapshot, messages) of the boundary the data link routes at the next step (``inbox_follows``)."""
        self._samples = initial
        self.latest = self._snapshot(initial)
        if any(g.mission is not None for g in scenario.groups):
            apply_missions(self)

    @property
    def shards(self) -> list[Shard]:
        """The shards, when every host runs in this process (tests and benches look inside them)."""
        shards = [h.shard for h in self.hosts if isinstance(h, InProcessHost)]
        if len(shards) != len(self.hosts):
            raise AttributeError(f"the shards live in {self.host_kind} hosts, not in this process")
        return shards

    # -- the hosts ------------------------------------------------------------------------------
    def _host_fault(self, fault: HostFault) -> None:
        with self._faults_lock:
            self.faults.append(fault)
        self.fault_seen.set()
        hook = self.on_fault
        if hook is not None:
            hook(fault)

    def _host_commands_waiting(self, host_id: int) -> None:
        """A host's own endpoints wait for a boundary (its thread): :meth:`apply_pending` gives it one; the
        runner is woken as by a submission. Takes no lock but the set's."""
        with self._asking_lock:
            self._hosts_asking.add(host_id)
        hook = self.commands.on_submit
        if hook is not None:
            hook()

    @property
    def answer_due(self) -> bool:
        """Whether a command waits for its answer: here (``commands.answer_due``) or in a host's own endpoints."""
        return self.commands.answer_due or bool(self._hosts_asking)

    def start_host_tlogs(self, directory, node_ids: dict[int, str]) -> None:
        """The hosts that bind their nodes' endpoints log their traffic to ``directory`` (``ShardHost.start_tlogs``)."""
        for host in self.hosts:
            host.start_tlogs(str(directory), node_ids)

    def stop_host_tlogs(self) -> None:
        for host in self.hosts:
            host.stop_tlogs()

    def host_infos(self) -> list[HostInfo]:
        """Every host: id, kind, pid, machine, nodes, state, the last step's cost."""
        return [h.info() for h in self.hosts]

    def refresh(self) -> Snapshot:
        """Publish a snapshot at the current frame with the hosts' current state (a lost worker's
        nodes LOST at once, while paused too); stepping thread only."""
        self.fault_seen.clear()
        samples = [h.sample() if not h.alive else _quiet(s) for h, s in zip(self.hosts, self._samples)]
        return self._publish(samples)

    def restart_host(self, host_id: int, resume: bool = True) -> Snapshot:
        """Rebuild shard ``host_id`` (a lost worker) from its nodes' specs, joined at the current frame; with
        ``resume`` its nodes take up their flight where the host's last live sample had them (states,
        autopilots, missions: ``sim/restore.py``), else they fly again from their scenario start. Stepping
        thread only."""
        if not 0 <= host_id < len(self.hosts):
            raise IndexError(f"no shard host {host_id} (0..{len(self.hosts) - 1})")
        host = self.hosts[host_id]
        last = host.last_live
        restore = restore_records(last, self.journal) if resume and last is not None and self.frame else ()
        sample = host.restart(self.frame, restore)
        self._host_fault(HostFault(host_id, FaultKind.RESTARTED, self.frame, f"shard {host_id} restarted"))
        self.fault_seen.clear()
        samples = [_quiet(s) for s in self._samples]
        samples[host_id] = sample
        return self._publish(samples)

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
        if isinstance(command, SendMessage) and self.datalink is not None and 0 <= node_index < len(self.nodes):
            self.datalink.check(node_index, command)
        return self.commands.submit(node_index, command, on_reply)

    def close(self) -> None:
        """Release the shards' outside resources (PX4 links); the simulation is not stepped again."""
        for host in self.hosts:
            host.close()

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
        with self._asking_lock:
            asking, self._hosts_asking = self._hosts_asking, set()
        if not requests and not asking:
            return self.latest
        parts = self._split(requests)
        # only the shards with commands, here or in their own endpoints (no frames flown)
        asked = [k for k, part in enumerate(parts) if part or k in asking]
        for k in asked:
            self.hosts[k].begin_step(0, parts[k])
        samples = [_quiet(s) for s in self._samples]
        for k in asked:
            samples[k] = self.hosts[k].end_step()
        self._hosts_applied([self.hosts[k] for k in asked])
        return self._publish(samples)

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
        self.journal.routed(requests)
        if len(self.hosts) == 1:
            return [requests]
        parts: list[list[Request]] = [[] for _ in self.hosts]
        for r in requests:
            parts[int(self._shard_of[r.node_index])].append(r)
        return parts

    def step(self) -> Snapshot:
        """Apply the waiting commands, then advance one snapshot period (``frames_per_snapshot`` physics frames).

        With :attr:`inbox_follows` (every host a worker process) the data link routes the previous boundary's
        messages while the workers fly their frames, and each worker's shard gets its inbox just before its
        onboard step, which is where it first reads it: the same inbox at the same point of the step as when
        routed before the step (the same flight, bit for bit), with the routing off the barrier's path. What the
        data link shows (its statistics, ``datalink.last``, the companion inboxes) is then one boundary behind
        between two steps; a jammer switched at run time applies from the routing after the switch."""
        requests = self.commands.take()
        parts = self._split(requests) if requests else [[] for _ in self.hosts]
        extra = {}
        with self._weather_lock:
            if self._pending_environment is not None:
                extra["environment"], self._pending_environment = self._pending_environment, None
        if self.inbox_follows:
            inboxes = None
        else:
            inboxes = self.datalink.inboxes if self.datalink is not None else [None] * len(self.hosts)
        detections = self.swarm.detections_for([h.indices for h in self.hosts])
        samples = self._step_hosts(self.frames_per_snapshot, parts, inboxes, detections, **extra)
        self.frame += self.frames_per_snapshot
        return self._publish(samples, route=True)

    def _step_hosts(
        self, frames: int, parts: list[list[Request]], inboxes: list | None, detections: list, **extra
    ) -> list[ShardSample]:
        """Every host begins its step (with its shard's data-link deliveries and detections), then the barrier:
        each one's sample, in host order. ``inboxes`` ``None``: the inboxes follow (:meth:`step`): the pending
        boundary is routed once every host has begun, and each host is sent its share."""
        t0, c0 = time.perf_counter(), time.thread_time()
        if inboxes is None:
            for host, part, seen in zip(self.hosts, parts, detections):
                host.begin_step(frames, part, inbox_follows=True, detections=seen, **extra)
            self._route_pending_boundary()
            assert self.datalink is not None
            for host, inbox in zip(self.hosts, self.datalink.inboxes):
                host.send_inbox(inbox)
        else:
            for host, part, inbox, seen in zip(self.hosts, parts, inboxes, detections):
                host.begin_step(frames, part, inbox=inbox, detections=seen, **extra)
        samples = [host.end_step() for host in self.hosts]
        self._hosts_applied(self.hosts)
        if frames:
            hosts = self.hosts
            costs = [h.step_cost_s for h in hosts]
            local_cpu = sum(h.step_cpu_s for h in hosts if isinstance(h, InProcessHost))
            idle = [h.idle_s for h in hosts if h.idle_s > 0.0]
            self.timing.add(
                time.perf_counter() - t0,
                max(costs),
                min(costs),
                sum(h.step_cpu_s for h in hosts),
                time.thread_time() - c0 - local_cpu + sum(h.message_cpu_s for h in hosts),
                sum(idle),
                len(idle),
            )
        return samples

    def _hosts_applied(self, hosts: Sequence[ShardHost]) -> None:
        """What the hosts' own MAVLink endpoints applied at this boundary: logged at its frame and journalled,
        as if routed from here (``sim/host_mavlink.py``), so the log replays the run in one process."""
        for host in hosts:
            if host.applied_here:
                self.commands.record(self.frame, list(host.applied_here))
                self.journal.routed(host.applied_here)

    def _publish(self, samples: list[ShardSample], route: bool = False) -> Snapshot:
        t0 = time.perf_counter()
        self._samples = samples
        snapshot = self._snapshot(samples)
        self.timing.assembly_s += time.perf_counter() - t0
        if self.swarm.active:
            snapshot = dataclasses.replace(snapshot, swarm_events=self.swarm.observe(snapshot, samples))
        if self.datalink is not None:
            # the data link: the shards' outboxes are routed at a stepping boundary, the arrivals wait
            # for the shards' next step (a paused simulation's messages wait for the next step)
            self.datalink.collect([s.outbox for s in samples])
            if route and self.inbox_follows:  # routed while the next step flies (:meth:`step`)
                self._route_pending = (self.time_s, snapshot, self.datalink.take_unsent())
                self.datalink.update_ground(self.time_s, snapshot)
            elif route:
                routed = self.datalink.route(self.time_s, snapshot)
                if self.companion.any_open:
                    self.companion.record(None if routed is None else routed.deliveries, snapshot)
            if self.datalink.ground_state is not None:  # the ground links' one state goes with the snapshot
                snapshot = dataclasses.replace(snapshot, ground_link=self.datalink.ground_state)
        self.latest = snapshot
        for s in samples:
            if s.replies:
                self.journal.answered(s.replies)
                self.commands.settle(s.replies)
        for fn in self._listeners:
            try:
                fn(snapshot)
            except Exception:  # a listener must never stop the simulation
                log.exception("snapshot listener failed")
        return snapshot

    def _route_pending_boundary(self) -> None:
        """Route the boundary :meth:`_publish` left for this step (``inbox_follows``), as it would have routed it."""
        pending, self._route_pending = self._route_pending, None
        if pending is None or self.datalink is None:
            return
        time_s, snapshot, messages = pending
        routed = self.datalink.route(time_s, snapshot, messages, ground=False)
        if self.companion.any_open:
            self.companion.record(None if routed is None else routed.deliveries, snapshot)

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
        with self._weather_lock:
            self._pending_environment = environment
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
