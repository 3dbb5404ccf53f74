"""The runtime: composes the simulation runner and the services around it.

One :class:`Runtime` per server process. It owns the :class:`SimRunner` and is the one
command path for every control action — REST handlers and the referee call these
methods, never the nodes. Later issues add the data-link server here. Start-up and
shut-down happen through the API's lifespan (``api/app.py``) or directly (tests, the
headless CLI).

With ``settings.record_dir`` it records (docs/recording.md): a
:class:`~imflysim.recording.recorder.Recorder` takes every snapshot from the sim thread
(a reference, nothing more), control actions and MAVLink commands become events, and
the MAVLink service writes each node's tlog into the open run's folder. Given a
recorded run instead of a scenario (``replay``) it serves that run as if live: a
:class:`~imflysim.recording.replay.ReplayRunner` stands in for the simulation, there are
no MAVLink endpoints, and anything that would change the run is refused.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from pydantic import ValidationError

from imflysim import access
from imflysim.autopilot.interface import CommandResult
from imflysim.camera.capture import ImageKind
from imflysim.camera.service import CachedFrame, CameraService
from imflysim.errors import NotFoundError, ScenarioError, SimStateError
from imflysim.mavlink.signing import node_keys
from imflysim.ports import MavlinkPorts, node_ports
from imflysim.px4sim.launcher import Px4Launcher
from imflysim.recording.events import COMMAND_MESSAGES, EventKind
from imflysim.recording.recorder import Recorder
from imflysim.recording.replay import RecordedRun, ReplayRunner
from imflysim.schema.camera import CameraKind
from imflysim.schema.scenario import MavlinkSigning, Scenario
from imflysim.settings import Settings
from imflysim.sim.boundary import SetRcChannels
from imflysim.sim.host_mavlink import HostMavlink
from imflysim.sim.hosting import FaultKind, HostFault
from imflysim.sim.runner import RunState, SimRunner
from imflysim.sim.scenarios import load_scenario, parse_scenario, validate_scenario
from imflysim.sim.simulation import Simulation

log = logging.getLogger(__name__)


def _mavlink_place(p: MavlinkPorts) -> dict:
    """A node's MAVLink system id and ports as ``GET /api/nodes`` gives them."""
    return {
        "system_id": p.system_id,
        "gcs_local_port": p.gcs_local,
        "gcs_remote_port": p.gcs_remote,
        "offboard_local_port": p.offboard_local,
        "offboard_remote_port": p.offboard_remote,
    }


class Runtime:
    """Everything a running IMFlySim server holds."""

    def __init__(
        self,
        settings: Settings,
        scenario: Scenario | None = None,
        speed: float | None = 1.0,
        replay: RecordedRun | None = None,
    ):
        self.settings = settings
        self.replay = replay
        """The recorded run this runtime replays (``None``: a live simulation)."""
        self.recorder: Recorder | None = None
        """Records every run into ``settings.record_dir`` (``None``: not recording)."""
        self._scenario_lock = threading.Lock()
        aircraft_dir = settings.aircraft_dir
        if replay is not None:
            self.runner: SimRunner | ReplayRunner = ReplayRunner(replay, speed=speed)
        else:
            source = "<scenario>" if scenario is not None else str(settings.scenario)
            if scenario is None:
                scenario = load_scenario(settings.scenario, settings.aircraft_dir)
            access.check_scenario(settings, scenario, source)  # its tokens with the settings' (imflysim/access.py)
            self.runner = SimRunner(
                scenario,
                factory=lambda s: Simulation(
                    s,
                    aircraft_dir,
                    workers=settings.workers,
                    host_kind=settings.host_kind,
                    barrier_timeout_s=settings.barrier_timeout_s,
                    in_process_shards=settings.in_process_shards,
                    host_mavlink=self._host_mavlink(settings, s),
                ),
                speed=speed,
            )
        self._services: list = []
        self._places_key: tuple = ()
        self._places: tuple[dict, ...] = ()
        if replay is None:
            self.runner.fault_listeners.append(self._host_fault)
        self.signing_defaults = MavlinkSigning(key=settings.mavlink_signing_key, camps=settings.mavlink_signing_keys)
        """The settings' MAVLink signing keys (a scenario's ``mavlink_signing`` section comes first)."""
        self.cameras = CameraService(settings.scenarios_dir, aircraft_dir)
        """Nodes' camera frames on request (renders nothing until asked; docs/camera.md)."""
        self.add_service(self.cameras)
        self.mavlink = None
        if replay is None and settings.record_dir is not None:
            self.recorder = Recorder(settings.record_dir, tlog=settings.mavlink)
            self.recorder.offer(self.runner.latest, self.runner.scenario)  # the run's first snapshot
            self.runner.add_listener(self.recorder.listener(self.runner))
        if settings.mavlink and replay is None:
            from imflysim.mavlink import MavlinkPortError, MavlinkService

            try:  # a PX4-style MAVLink endpoint per node (docs/mavlink.md); follows resets
                self.mavlink = MavlinkService.for_runner(
                    self.runner,
                    host=settings.host,
                    port_offset=settings.mavlink_port_offset,
                    signing_defaults=self.signing_defaults,
                )
                self.add_service(self.mavlink)
            except MavlinkPortError as exc:  # another server holds the ports: run without MAVLink
                log.warning("MAVLink disabled: %s", exc)
        if self.recorder is not None:
            self.recorder.tlog = self.mavlink is not None  # (its ports may have been taken)
            if self.mavlink is not None:
                self._record_mavlink(self.recorder, self.mavlink)
        self.referee = None
        if settings.referee_port:  # viser on its own port; 0 disables (docs/referee.md)
            from imflysim.referee import RefereeService

            try:  # after MAVLink: the referee's node table shows the endpoints' state
                self.referee = RefereeService(self)
            except BaseException:
                self.close()
                raise
            self.add_service(self.referee)
        self.px4 = Px4Launcher()
        """PX4 SITL instances for the PX4 groups that name a build (docs/px4.md)."""
        self.add_service(self.px4)
        try:
            if replay is None:
                self.px4.launch(scenario)
        except BaseException:
            self.close()
            raise
        if settings.autostart:
            self.start(source="autostart")

    def _host_mavlink(self, settings: Settings, scenario: Scenario) -> HostMavlink | None:
        """How shard hosts in other processes bind their nodes' MAVLink endpoints (``None``: the server does):
        ``mavlink_in_hosts``, auto: a Ray actor binds its own (its machine may be another), a worker process
        not (docs/architecture.md, "Where a node's MAVLink endpoint lives")."""
        kind = settings.host_kind or ("worker" if settings.workers > 1 else "in-process")
        wanted = settings.mavlink_in_hosts if settings.mavlink_in_hosts is not None else kind == "ray"
        if not settings.mavlink or not wanted:
            return None
        return HostMavlink(
            nodes=(),
            port_offset=settings.mavlink_port_offset,
            start_unix_s=scenario.start_time.timestamp(),
            signing=(
                scenario.mavlink_signing,
                MavlinkSigning(key=settings.mavlink_signing_key, camps=settings.mavlink_signing_keys),
            ),
        )

    def _record_mavlink(self, recorder: Recorder, service) -> None:
        """Each run's tlogs in its folder (a shard host that binds its nodes' endpoints logs those:
        ``sim/host_mavlink.py``); the commands the endpoints receive as events."""

        def open_tlogs(path, nodes) -> None:
            simulation = self.runner.simulation
            node_ids = {n.index: n.node_id for n in nodes}
            elsewhere = simulation.endpoints_elsewhere
            service.start_tlogs(path / "tlog", {i: v for i, v in node_ids.items() if i not in elsewhere})
            if elsewhere:
                simulation.start_host_tlogs(path / "tlog", node_ids)

        def close_tlogs(path) -> None:
            service.stop_tlogs()
            self.runner.simulation.stop_host_tlogs()

        recorder.on_run_open.append(open_tlogs)
        recorder.on_run_close.append(close_tlogs)

        def command(index: int, link, addr, msg) -> None:
            nodes = self.runner.latest.nodes
            node_id = nodes[index].node_id if index < len(nodes) else ""
            detail = msg.to_dict()
            detail.pop("mavpackettype", None)
            recorder.record(
                EventKind.MAVLINK_COMMAND,
                msg.get_type(),
                node=index,
                node_id=node_id,
                source=f"mavlink:{link} {addr[0]}:{addr[1]} sys {msg.get_srcSystem()}",
                detail=detail,
            )

        service.observe(COMMAND_MESSAGES, command)

    # -- recording -------------------------------------------------------------
    def record_event(self, kind: EventKind, name: str, **fields) -> None:
        """An event of the running run (``recording.events``); nothing when not recording."""
        if self.recorder is not None:
            self.recorder.record(kind, name, **fields)

    @property
    def recordings_root(self):
        """Where this server's run folders are: its record directory, or the replayed run's parent."""
        if self.replay is not None:
            return self.replay.path.parent
        return self.settings.record_dir

    def _live(self, action: str) -> None:
        if self.replay is not None:
            raise SimStateError(
                f"cannot {action}: this server replays a recorded run ({self.replay.path.name}); "
                f"it changes nothing (imflysim serve runs a live simulation)"
            )

    # -- scenario --------------------------------------------------------------
    @property
    def scenario(self) -> Scenario:
        return self.runner.scenario

    def signing_keys(self, nodes) -> list[bytes | None]:
        """The MAVLink signing key of each of ``nodes`` (``NodeInfo`` of the running scenario; ``None``:
        it does not sign), from the scenario's ``mavlink_signing`` section and the settings."""
        return node_keys(nodes, self.scenario.mavlink_signing, self.signing_defaults)

    def apply_scenario(self, scenario: Scenario, source: str = "<scenario>", by: str = "local") -> Scenario:
        """Replace the scenario and reset. A scenario that fails to build changes nothing, and so does
        one whose ``access`` section the settings refuse (:func:`imflysim.access.check_scenario`)."""
        self._live("load a scenario")
        access.check_scenario(self.settings, scenario, source)
        with self._scenario_lock:
            self.runner.reset(scenario)
            self.px4.relaunch(scenario)
            log.info("scenario %r loaded (%d nodes)", scenario.name, scenario.node_count)
            self.record_event(EventKind.RUN, "scenario", source=by, detail={"scenario": scenario.name, "from": source})
            return scenario

    def apply_scenario_text(self, text: str, source: str = "<request>", by: str = "local") -> Scenario:
        self._live("load a scenario")
        return self.apply_scenario(parse_scenario(text, source, self.settings.aircraft_dir), source, by)

    def apply_scenario_data(self, data: dict, source: str = "<request>", by: str = "local") -> Scenario:
        self._live("load a scenario")
        return self.apply_scenario(validate_scenario(data, source, self.settings.aircraft_dir), source, by)

    def apply_scenario_file(self, path: str | Path, by: str = "local") -> Scenario:
        self._live("load a scenario")
        return self.apply_scenario(load_scenario(path, self.settings.aircraft_dir), str(path), by)

    # -- simulation control (the one command path) -------------------------------
    # ``source`` says who acted (the API passes the caller's role and camp); it goes into the recording's events.
    def start(self, source: str = "local") -> None:
        self.runner.start()
        self.record_event(EventKind.RUN, "start", source=source)

    def pause(self, source: str = "local") -> None:
        self.runner.pause()
        self.record_event(EventKind.RUN, "pause", source=source)

    def resume(self, source: str = "local") -> None:
        self.runner.resume()
        self.record_event(EventKind.RUN, "resume", source=source)

    def reset(self, source: str = "local") -> None:
        self.record_event(EventKind.RUN, "reset", source=source)  # the run it ends records it
        with self._scenario_lock:
            self.runner.reset()
            if self.replay is None:  # a replay flies no PX4
                self.px4.relaunch(self.runner.scenario)

    def set_weather(self, data: dict, source: str = "local") -> dict:
        """Change the running simulation's weather (``environment``'s ``weather``, ``wind``, ``turbulence``);
        bad data raises :class:`ScenarioError` and changes nothing. Returns the new environment section."""
        from imflysim.schema.scenario import EnvironmentSpec

        self._live("change the weather")
        current = self.runner.simulation.scenario.environment
        base = {"terrain_elevation_m": current.terrain_elevation_m}
        try:
            spec = EnvironmentSpec.model_validate({**base, **data})
        except ValidationError as exc:
            raise ScenarioError(
                "<weather>", [(".".join(str(p) for p in e["loc"]), e["msg"]) for e in exc.errors(include_url=False)]
            ) from None
        self.runner.simulation.set_weather(spec)
        weather = spec.model_dump(include={"weather", "wind", "turbulence"})
        self.record_event(
            EventKind.RUN,
            "weather",
            source=source,
            detail=spec.model_dump(mode="json", include={"weather", "wind", "turbulence"}),
        )
        return weather

    def set_rc(self, node_index: int, channels: tuple[int, ...], source: str = "local") -> CommandResult:
        """Move the RC transmitter of a PX4 node (``px4.rc``): a :class:`SetRcChannels` command through the
        shard boundary; returns its result (FAILED, changing nothing, for a node without one)."""
        self._live("move an RC transmitter")
        assert isinstance(self.runner, SimRunner)  # _live: not a replay
        result = self.runner.command(node_index, SetRcChannels(channels))
        if result.ok:
            node_id = self.runner.latest.nodes[node_index].node_id
            detail = {"node_id": node_id, "channels": list(channels)}
            self.record_event(EventKind.RUN, "rc", source=source, detail=detail)
        return result

    def endpoint_hosts(self, nodes) -> list[str | None]:
        """Per node of ``nodes``, the address of its MAVLink endpoint when its shard's host binds it (a Ray
        actor's machine: ``sim/host_mavlink.py``); ``None``: the server binds it (or nobody does)."""
        out: list[str | None] = [None] * len(nodes)
        if self.replay is not None:
            return out
        for info in self.runner.simulation.host_infos():
            for i in info.nodes:
                if info.mavlink_host and i < len(out):
                    out[i] = info.mavlink_host
        return out

    def node_places(self, snapshot) -> tuple[dict, ...]:
        """Per node of ``snapshot``: its shard host and machine, its MAVLink endpoint's address and ports
        (``GET /api/nodes``). The same tuple while nothing changed (the node views key their cache on it)."""
        if self.replay is not None:
            return ()
        sim = self.runner.simulation
        service = self.mavlink
        endpoints = 0 if service is None else sum(1 for e in service.endpoints if e is not None)
        key = (id(sim), len(sim.faults), id(service), endpoints, len(snapshot.nodes))
        if key == self._places_key:
            return self._places
        places: list[dict] = [{} for _ in snapshot.nodes]
        for info in sim.host_infos():
            for i in info.nodes:
                if i < len(places):
                    places[i] = {"shard": info.id, "shard_host": info.host, "host": None, "mavlink": None}
        for info in sim.host_infos():
            if info.mavlink_host:  # the host binds its nodes' endpoints, on its machine (sim/host_mavlink.py)
                for i in info.nodes:
                    if i < len(places):
                        places[i]["host"] = info.mavlink_host
                        places[i]["mavlink"] = _mavlink_place(node_ports(i, self.settings.mavlink_port_offset))
        for i, place in enumerate(places):
            if service is not None and service.has_endpoint(i):
                place["host"] = service.host
                place["mavlink"] = _mavlink_place(service.ports(i))
        self._places_key, self._places = key, tuple(places)
        return self._places

    def workers(self) -> dict:
        """The shard hosts (``GET /api/sim/workers``) and what happened to them."""
        self._live("list the workers")
        sim = self.runner.simulation
        nodes = self.runner.latest.nodes
        return {
            "host_kind": sim.host_kind,
            "workers": [
                {
                    "id": h.id,
                    "kind": h.kind,
                    "pid": h.pid,
                    "host": h.host,
                    "nodes": [nodes[i].node_id for i in h.nodes],
                    "alive": h.alive,
                    "state": h.state.value,
                    "step_cost_ms": 1e3 * h.step_cost_s,
                    "round_trip_ms": 1e3 * h.round_trip_s,
                    "lost_reason": h.lost_reason or None,
                }
                for h in sim.host_infos()
            ],
            "faults": [
                {
                    "worker": f.host_id,
                    "kind": f.kind.value,
                    "frame": f.frame,
                    "detail": f.detail,
                    "wall_time": f.wall_time,
                }
                for f in list(sim.faults)
            ],
        }

    def restart_worker(self, worker_id: int, source: str = "local") -> dict:
        """Rebuild lost (or any) shard host ``worker_id``: its nodes fly again from their scenario start."""
        self._live("restart a worker")
        try:
            self.runner.restart_worker(worker_id)
        except IndexError as exc:
            raise NotFoundError(str(exc)) from None
        self.record_event(EventKind.RUN, "worker_restart", source=source, detail={"worker": worker_id})
        return self.workers()

    def _host_fault(self, fault: HostFault) -> None:
        if fault.kind is not FaultKind.RESTARTED:  # a restart is recorded with who asked for it
            self.record_event(
                EventKind.RUN,
                f"worker_{fault.kind.value}",
                source="simulation",
                detail={"worker": fault.host_id, "detail": fault.detail},
            )

    @property
    def datalink(self):
        """The running simulation's data link (``sim/datalink.py``); ``None`` on a replay or without nodes."""
        if not isinstance(self.runner, SimRunner):
            return None
        return self.runner.simulation.datalink

    def switch_jammer(self, name: str, active: bool | None, source: str = "local") -> None:
        """Force jammer ``name`` on or off, or back to its schedule (``None``); KeyError if there is none such."""
        self._live("switch a jammer")
        link = self.datalink
        if link is None:
            raise KeyError(name)
        link.switch_jammer(name, active, self.runner.latest.time_s)  # the MAVLink gates follow its ground link
        self.record_event(EventKind.DATALINK, "jammer", source=source, detail={"jammer": name, "active": active})

    def set_speed(self, speed: float | None, source: str = "local") -> None:
        self.runner.set_speed(speed)
        self.record_event(EventKind.RUN, "speed", source=source, detail={"speed": speed})

    def seek(self, time_s: float, source: str = "local") -> None:
        """Show the recorded run at simulated ``time_s`` (replay only)."""
        if self.replay is None:
            raise SimStateError("seek needs a recorded run: start the server with imflysim replay RUN_DIR")
        self.runner.seek(time_s)

    def status(self) -> dict:
        r = self.runner
        snap = r.latest
        recording = self.recorder.active_run if self.recorder is not None else None
        return {
            "mode": "replay" if self.replay is not None else "live",
            "recording": recording.name if recording is not None else None,
            "replay": None
            if self.replay is None
            else {
                "run": self.replay.path.name,
                "first_time_s": self.replay.span_s()[0],
                "last_time_s": self.replay.span_s()[1],
            },
            "state": r.state.value,
            "scenario": r.scenario.name,
            "time_s": snap.time_s,
            "frame": snap.frame,
            "speed": r.speed,
            "achieved_rtf": r.achieved_rtf,
            "node_count": len(snap.nodes),
            "crashed_count": int((snap.status != 0).sum()),
            "physics_rate_hz": r.scenario.physics.rate_hz,
            "error": r.step_error,
        }

    def camera_frame(
        self, node_id: str, kind: CameraKind, image: ImageKind | None = None, jpeg: bool = False
    ) -> CachedFrame:
        """The latest frame of ``node_id``'s ``kind`` camera: its labels, ``image`` as PNG if asked, with ``jpeg`` the
        preview as JPEG (blocks while the camera process renders: call it off the event loop)."""
        return self.cameras.frame(self.runner.scenario, self.runner.latest, node_id, kind, image, jpeg)

    @property
    def running(self) -> bool:
        return self.runner.state is RunState.RUNNING

    def add_service(self, service) -> None:
        """Register something with a ``close()`` to stop at shutdown (referee, MAVLink, …)."""
        self._services.append(service)

    def close(self) -> None:
        for service in reversed(self._services):
            try:
                service.close()
            except Exception:
                log.exception("service %r failed to close", service)
        self.runner.close()
        if self.recorder is not None:  # after the runner: nothing is offered any more; the open run is finished
            self.recorder.close()
