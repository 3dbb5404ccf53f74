"""Real MAVLink endpoints (``imflysim.mavlink.MavlinkService``) over stub autopilots.

For the console's fast tests: the endpoints, sockets and microservices are the real
ones; only the autopilot behind them is a small thread-safe stand-in that keeps
PX4's parameter table (``autopilot.params.ParamStore``), stores missions and accepts
commands. ``silent`` endpoints can be made by closing nothing: use a port where no
endpoint listens. The acceptance tests fly real nodes (test_console_nodes.py).
"""

from __future__ import annotations

import threading
from dataclasses import replace
from types import SimpleNamespace

from imflysim.autopilot.interface import (
    AutopilotStatus,
    Battery,
    CommandResult,
    FlightMode,
    Home,
    LandedState,
    MissionItem,
    Result,
)
from imflysim.autopilot.mission import validate_mission
from imflysim.autopilot.params import ParamStore
from imflysim.mavlink.service import MavlinkService
from imflysim.mavlink.testing import FakeShard

OK = CommandResult(Result.ACCEPTED)


class StubAutopilot:
    def __init__(self, vehicle_type: str = "multicopter"):
        self._lock = threading.Lock()
        self.vehicle_type = vehicle_type
        self.params = ParamStore(vehicle_type)
        self.mission: list[MissionItem] = []
        self.mode = FlightMode.HOLD
        self.armed = False
        self.commands: list[tuple] = []
        self.deny_arm = ""

    def status(self) -> AutopilotStatus:
        with self._lock:
            return AutopilotStatus(
                self.vehicle_type,
                self.mode,
                self.armed,
                LandedState.ON_GROUND,
                "standby",
                not self.deny_arm,
                self.deny_arm,
                Battery(16.0, 1.0, 90.0, 100.0),
                Home(47.0, 8.0, 400.0),
                len(self.mission),
                0,
                0,
            )

    def param_list(self):
        with self._lock:
            return self.params.list()

    def param_get(self, key):
        with self._lock:
            return self.params.info(key)

    def param_set(self, name, value):
        with self._lock:
            return self.params.set(name, value)

    def _cmd(self, *what) -> CommandResult:
        with self._lock:
            self.commands.append(what)
        return OK

    def arm(self, force=False):
        if self.deny_arm and not force:
            return CommandResult(Result.DENIED, self.deny_arm)
        self.armed = True
        return self._cmd("arm", force)

    def disarm(self, force=False):
        self.armed = False
        return self._cmd("disarm", force)

    def set_mode(self, mode):
        self.mode = mode
        return self._cmd("set_mode", mode)

    def takeoff(self, alt_m=None):
        return self._cmd("takeoff", alt_m)

    def land(self):
        return self._cmd("land")

    def return_to_launch(self):
        return self._cmd("rtl")

    def hold(self):
        self.mode = FlightMode.HOLD
        return self._cmd("hold")

    def mission_start(self, first=0):
        self.mode = FlightMode.MISSION
        return self._cmd("mission_start", first)

    def reposition(self, lat_deg, lon_deg, alt_amsl_m, speed_mps=None):
        return self._cmd("reposition", lat_deg, lon_deg, alt_amsl_m, speed_mps)

    def change_speed(self, speed_mps):
        return self._cmd("change_speed", speed_mps)

    def mission_upload(self, items):
        reason = validate_mission(items)
        if reason:
            return CommandResult(Result.DENIED, reason)
        with self._lock:
            self.mission = [replace(it) for it in items]
        return OK

    def mission_items(self):
        with self._lock:
            return list(self.mission)

    def mission_clear(self):
        with self._lock:
            self.mission = []
        return OK

    def mission_set_current(self, seq, reset=False):
        return OK

    def offboard_setpoint(self, setpoint):
        pass

    def drain_events(self):
        return []


def stub_endpoints(count: int, port_offset: int, vehicle_type: str = "multicopter", signing_keys=None):
    """(started MavlinkService, [StubAutopilot]) for ``count`` nodes ``n0 … n{count-1}``
    (``signing_keys``: each node's MAVLink signing key, ``None`` for none)."""
    autopilots = [StubAutopilot(vehicle_type) for _ in range(count)]
    nodes = [SimpleNamespace(node_id=f"n{i}", vehicle_type=vehicle_type, control_names=()) for i in range(count)]
    service = MavlinkService(
        FakeShard(None, autopilots, nodes=nodes), port_offset=port_offset, signing_keys=signing_keys
    ).start()
    return service, autopilots


def free_stub_endpoints(count: int, vehicle_type: str = "multicopter", signing_keys=None):
    """:func:`stub_endpoints` at the first port offset where every port is free (tests run side by side)."""
    import random

    from imflysim.mavlink.service import MavlinkPortError

    offsets = random.Random().sample(range(3000, 9000, 300), 12)
    for offset in offsets:
        try:
            service, autopilots = stub_endpoints(count, offset, vehicle_type, signing_keys)
        except MavlinkPortError:
            continue
        return service, autopilots, offset
    raise RuntimeError("no free MAVLink port block for the stub endpoints")


def real_swarm(scenario, speed: float | None = 1.0, workers: int = 1):
    """Real nodes (JSBSim + autopilots) behind real endpoints: (runner, MavlinkService, port offset);
    ``workers`` > 1: the shards in that many worker processes.

    What the runtime does with MAVLink on, at a free port block of its own (tests run side
    by side, and a second simulator stands in for an external PX4 SITL instance).
    """
    import random

    from imflysim.mavlink.service import MavlinkPortError
    from imflysim.sim.runner import SimRunner
    from imflysim.sim.simulation import Simulation

    runner = SimRunner(scenario, factory=lambda s: Simulation(s, workers=workers), speed=speed)
    try:
        for offset in random.Random().sample(range(3000, 9000, 300), 12):
            try:
                service = MavlinkService.for_runner(runner, port_offset=offset)
            except MavlinkPortError:
                continue
            runner.start()
            return runner, service, offset
    except BaseException:
        runner.close()
        raise
    runner.close()
    raise RuntimeError("no free MAVLink port block")
