"""The runtime: composes the simulation runner and the services around it.

One :class:`Runtime` per server process. It owns the :class:`SimRunner` and is the one
command path for every control action — REST handlers and the referee call these
methods, never the nodes. Later issues add the MAVLink endpoints, the console
service and the data-link server here. Start-up and shut-down happen through the
API's lifespan (``api/app.py``) or directly (tests, the headless CLI).
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from pydantic import ValidationError

from imflysim import access
from imflysim.camera.capture import ImageKind
from imflysim.camera.service import CachedFrame, CameraService
from imflysim.errors import ScenarioError
from imflysim.mavlink.signing import node_keys
from imflysim.px4sim.launcher import Px4Launcher
from imflysim.schema.camera import CameraKind
from imflysim.schema.scenario import MavlinkSigning, Scenario
from imflysim.settings import Settings
from imflysim.sim.runner import RunState, SimRunner
from imflysim.sim.scenarios import load_scenario, parse_scenario, validate_scenario
from imflysim.sim.simulation import Simulation

log = logging.getLogger(__name__)


class Runtime:
    """Everything a running IMFlySim server holds."""

    def __init__(self, settings: Settings, scenario: Scenario | None = None, speed: float | None = 1.0):
        self.settings = settings
        source = "<scenario>" if scenario is not None else str(settings.scenario)
        if scenario is None:
            scenario = load_scenario(settings.scenario, settings.aircraft_dir)
        access.check_scenario(settings, scenario, source)  # its tokens with the settings' (imflysim/access.py)
        self._scenario_lock = threading.Lock()
        aircraft_dir = settings.aircraft_dir
        self.runner = SimRunner(scenario, factory=lambda s: Simulation(s, aircraft_dir), speed=speed)
        self._services: list = []
        self.signing_defaults = MavlinkSigning(key=settings.mavlink_signing_key, camps=settings.mavlink_signing_keys)
        """The settings' MAVLink signing keys (a scenario's ``mavlink_signing`` section comes first)."""
        self.cameras = CameraService(settings.scenarios_dir, aircraft_dir)
        """Nodes' camera frames on request (renders nothing until asked; docs/camera.md)."""
        self.add_service(self.cameras)
        self.mavlink = None
        if settings.mavlink:
            from imflysim.mavlink import MavlinkPortError, MavlinkService

            try:  # a PX4-style MAVLink endpoint per node (docs/mavlink.md); follows resets
                self.mavlink = MavlinkService.for_runner(self.runner, host=settings.host,
                                                         port_offset=settings.mavlink_port_offset,
                                                         signing_defaults=self.signing_defaults)
                self.add_service(self.mavlink)
            except MavlinkPortError as exc:  # another server holds the ports: run without MAVLink
                log.warning("MAVLink disabled: %s", exc)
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
            self.px4.launch(scenario)
        except BaseException:
            self.close()
            raise
        if settings.autostart:
            self.runner.start()

    # -- scenario --------------------------------------------------------------
    @property
    def scenario(self) -> Scenario:
        return self.runner.scenario

    def signing_keys(self, nodes) -> list[bytes | None]:
        """The MAVLink signing key of each of ``nodes`` (``NodeInfo`` of the running scenario; ``None``:
        it does not sign), from the scenario's ``mavlink_signing`` section and the settings."""
        return node_keys(nodes, self.scenario.mavlink_signing, self.signing_defaults)

    def apply_scenario(self, scenario: Scenario, source: str = "<scenario>") -> Scenario:
        """Replace the scenario and reset. A scenario that fails to build changes nothing, and so does
        one whose ``access`` section the settings refuse (:func:`imflysim.access.check_scenario`)."""
        access.check_scenario(self.settings, scenario, source)
        with self._scenario_lock:
            self.runner.reset(scenario)
            self.px4.relaunch(scenario)
            log.info("scenario %r loaded (%d nodes)", scenario.name, scenario.node_count)
            return scenario

    def apply_scenario_text(self, text: str, source: str = "<request>") -> Scenario:
        return self.apply_scenario(parse_scenario(text, source, self.settings.aircraft_dir), source)

    def apply_scenario_data(self, data: dict, source: str = "<request>") -> Scenario:
        return self.apply_scenario(validate_scenario(data, source, self.settings.aircraft_dir), source)

    def apply_scenario_file(self, path: str | Path) -> Scenario:
        return self.apply_scenario(load_scenario(path, self.settings.aircraft_dir), str(path))

    # -- simulation control (the one command path) -------------------------------
    def start(self) -> None:
        self.runner.start()

    def pause(self) -> None:
        self.runner.pause()

    def resume(self) -> None:
        self.runner.resume()

    def reset(self) -> None:
        with self._scenario_lock:
            self.runner.reset()
            self.px4.relaunch(self.runner.scenario)

    def set_weather(self, data: dict) -> dict:
        """Change the running simulation's weather (``environment``'s ``weather``, ``wind``, ``turbulence``);
        bad data raises :class:`ScenarioError` and changes nothing. Returns the new environment section."""
        from imflysim.schema.scenario import EnvironmentSpec

        current = self.runner.simulation.scenario.environment
        base = {"terrain_elevation_m": current.terrain_elevation_m}
        try:
            spec = EnvironmentSpec.model_validate({**base, **data})
        except ValidationError as exc:
            raise ScenarioError("<weather>", [(".".join(str(p) for p in e["loc"]), e["msg"])
                                              for e in exc.errors(include_url=False)]) from None
        self.runner.simulation.set_weather(spec)
        return spec.model_dump(include={"weather", "wind", "turbulence"})

    def set_speed(self, speed: float | None) -> None:
        self.runner.set_speed(speed)

    def status(self) -> dict:
        r = self.runner
        snap = r.latest
        return {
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

    def camera_frame(self, node_id: str, kind: CameraKind, image: ImageKind | None = None) -> CachedFrame:
        """The latest frame of ``node_id``'s ``kind`` camera: its labels, and ``image`` as PNG if asked (blocks while
        the camera process renders: call it off the event loop)."""
        return self.cameras.frame(self.runner.scenario, self.runner.latest, node_id, kind, image)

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
