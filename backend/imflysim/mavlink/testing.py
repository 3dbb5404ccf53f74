"""A scripted autopilot double for MAVLink protocol tests and tools, and a shard host of them.

:class:`FakeAutopilot` keeps state only (mode, armed, parameters, mission, setpoints,
events) and flies nothing; it is thread-safe and never blocks. :class:`FakeShard` serves
a list of them to a :class:`~imflysim.mavlink.service.MavlinkService` the way a shard
serves its autopilots — commands in (``submit``, applied at once on the caller's
thread, through one ``match``), status and events out in the snapshot — over a real
simulation's states. Useful to exercise a MAVLink client without flying anything.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import replace

import numpy as np

from imflysim.autopilot import commands as C
from imflysim.autopilot.interface import (
    AutopilotStatus,
    Battery,
    CommandResult,
    Event,
    FlightMode,
    Home,
    LandedState,
    LocalOrigin,
    MissionItem,
    MissionState,
    OffboardSetpoint,
    ParamInfo,
    Result,
)
from imflysim.autopilot.status import AutopilotTable
from imflysim.frames import LocalFrame
from imflysim.physics.fdm import STATE_FIELDS
from imflysim.sim.boundary import NodeEvent
from imflysim.sim.snapshot import Snapshot

OK = CommandResult(Result.ACCEPTED)
MISSION_COMMANDS = {16, 17, 18, 19, 20, 21, 22, 177, 178}

_PARAMS = [
    ("MPC_XY_CRUISE", "float", 5.0, 3.0, 20.0, "Horizontal cruise speed in mission, m/s"),
    ("MIS_TAKEOFF_ALT", "float", 2.5, 0.0, 80.0, "Takeoff altitude, m"),
    ("NAV_ACC_RAD", "float", 10.0, 0.05, 200.0, "Acceptance radius, m"),
    ("COM_RC_IN_MODE", "int32", 1, 0, 4, "RC control input mode"),
    ("MAV_SYS_ID", "int32", 1, 1, 250, "MAVLink system id"),
]


DEFAULT_HOME = Home(47.0, 8.0, 400.0)
"""Where a fake autopilot's home is unless told."""


class FakeAutopilot:
    def __init__(self, vehicle_type: str = "multicopter", home: Home | None = DEFAULT_HOME):
        self._lock = threading.Lock()
        self.vehicle_type = vehicle_type
        self.mode = FlightMode.HOLD
        self.armed = False
        self.home = home
        self.local_origin = (
            None if home is None else LocalOrigin(LocalFrame(home.lat_deg, home.lon_deg, home.alt_amsl_m), 0.0)
        )
        """The local frame's origin: home, as the real autopilot's (settable)."""
        self.ready = True
        self.params = {
            name: ParamInfo(name, t, float(d), float(d), lo, hi, desc, i)
            for i, (name, t, d, lo, hi, desc) in enumerate(_PARAMS)
        }
        self.mission: list[MissionItem] = []
        self.current = 0
        self.setpoints: list[OffboardSetpoint] = []
        self.last_setpoint_t = -1e9
        self.events: list[Event] = []
        self.calls: list[tuple] = []
        self.t0 = time.monotonic()
        self.mission_version = 0

    # -- status ----------------------------------------------------------------------
    def status(self) -> AutopilotStatus:
        with self._lock:
            return AutopilotStatus(
                vehicle_type=self.vehicle_type,
                mode=self.mode,
                armed=self.armed,
                landed=LandedState.IN_AIR if self.armed else LandedState.ON_GROUND,
                system_status="active" if self.armed else "standby",
                ready_to_arm=self.ready,
                not_ready_reason="" if self.ready else "not ready",
                battery=Battery(16.2, 3.5, 87.0, 120.0),
                home=self.home,
                mission_count=len(self.mission),
                mission_current=self.current,
                time_boot_ms=int((time.monotonic() - self.t0) * 1000),
                local_origin=self.local_origin,
                mission_state=MissionState.NOT_STARTED if self.mission else MissionState.NO_MISSION,
            )

    # -- parameters -------------------------------------------------------------------
    def param_list(self) -> list[ParamInfo]:
        with self._lock:
            return sorted(self.params.values(), key=lambda p: p.index)

    def param_get(self, name_or_index):
        with self._lock:
            if isinstance(name_or_index, int):
                return next((p for p in self.params.values() if p.index == name_or_index), None)
            return self.params.get(name_or_index)

    def param_set(self, name: str, value: float):
        with self._lock:
            p = self.params.get(name)
            if p is None:
                return False, None, f"unknown parameter {name}"
            if p.type == "int32" and value != int(value):
                return False, p, "not an integer"
            if (p.min is not None and value < p.min) or (p.max is not None and value > p.max):
                return False, p, f"{value:g} outside {p.min:g}..{p.max:g}"
            self.params[name] = replace(p, value=float(value))
            return True, self.params[name], ""

    # -- commands ---------------------------------------------------------------------
    def _call(self, *call) -> None:
        self.calls.append(call)

    def arm(self, force: bool = False) -> CommandResult:
        with self._lock:
            self._call("arm", force)
            if not self.ready and not force:
                return CommandResult(Result.DENIED, "arming denied: not ready")
            self.armed = True
            return OK

    def disarm(self, force: bool = False) -> CommandResult:
        with self._lock:
            self._call("disarm", force)
            self.armed = False
            return OK

    def set_mode(self, mode: FlightMode) -> CommandResult:
        with self._lock:
            self._call("set_mode", mode)
            if mode is FlightMode.OFFBOARD and time.monotonic() - self.last_setpoint_t > 0.5:
                return CommandResult(Result.DENIED, "offboard: no setpoint stream")
            if mode in (FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.STABILIZED):
                return CommandResult(Result.DENIED, f"{mode.value} needs RC")
            self.mode = mode
            return OK

    def takeoff(self, alt_m=None) -> CommandResult:
        with self._lock:
            self._call("takeoff", alt_m)
            if not self.armed:
                return CommandResult(Result.DENIED, "takeoff: not armed")
            self.mode = FlightMode.TAKEOFF
            return OK

    def land(self) -> CommandResult:
        return self._to(FlightMode.LAND, "land")

    def return_to_launch(self) -> CommandResult:
        return self._to(FlightMode.RTL, "rtl")

    def hold(self) -> CommandResult:
        return self._to(FlightMode.HOLD, "hold")

    def _to(self, mode: FlightMode, name: str) -> CommandResult:
        with self._lock:
            self._call(name)
            self.mode = mode
            return OK

    def mission_start(self, first: int = 0) -> CommandResult:
        with self._lock:
            self._call("mission_start", first)
            if not self.mission:
                return CommandResult(Result.DENIED, "no mission")
            self.mode, self.current = FlightMode.MISSION, first
            return OK

    def reposition(self, lat_deg, lon_deg, alt_amsl_m, speed_mps=None) -> CommandResult:
        with self._lock:
            self._call("reposition", lat_deg, lon_deg, alt_amsl_m, speed_mps)
            self.mode = FlightMode.HOLD
            return OK

    def change_speed(self, speed_mps: float) -> CommandResult:
        with self._lock:
            self._call("change_speed", speed_mps)
            return OK

    # -- missions ---------------------------------------------------------------------
    def mission_upload(self, items: list[MissionItem]) -> CommandResult:
        with self._lock:
            self._call("mission_upload", len(items))
            bad = [it for it in items if it.command not in MISSION_COMMANDS]
            if bad:
                return CommandResult(Result.FAILED, f"item {bad[0].seq}: command {bad[0].command} unsupported")
            self.mission, self.current = list(items), 0
            self.mission_version += 1
            return OK

    def mission_items(self) -> list[MissionItem]:
        with self._lock:
            return list(self.mission)

    def mission_clear(self) -> CommandResult:
        with self._lock:
            self.mission, self.current = [], 0
            self.mission_version += 1
            return OK

    def mission_set_current(self, seq: int, reset: bool = False) -> CommandResult:
        with self._lock:
            seq = self.current if seq == -1 else seq
            if not 0 <= seq < len(self.mission):
                return CommandResult(Result.FAILED, f"no item {seq}")
            self.current = seq
            return OK

    # -- offboard / events ------------------------------------------------------------
    def offboard_setpoint(self, setpoint: OffboardSetpoint) -> None:
        with self._lock:
            self.setpoints.append(setpoint)
            self.last_setpoint_t = time.monotonic()

    def emit(self, event: Event) -> None:
        with self._lock:
            self.events.append(event)

    def drain_events(self) -> list[Event]:
        with self._lock:
            out, self.events = self.events, []
            return out


def execute(fake: FakeAutopilot, command):
    """Apply ``command`` to the double (what ``autopilot.dispatch.execute`` is to a real autopilot)."""
    match command:
        case C.Offboard(setpoint=sp):
            return fake.offboard_setpoint(sp)
        case C.Arm(force=force):
            return fake.arm(force)
        case C.Disarm(force=force):
            return fake.disarm(force)
        case C.SetMode(mode=mode):
            return fake.set_mode(mode)
        case C.Takeoff(alt_m=alt):
            return fake.takeoff(alt)
        case C.Land():
            return fake.land()
        case C.ReturnToLaunch():
            return fake.return_to_launch()
        case C.Hold():
            return fake.hold()
        case C.MissionStart(first=first):
            return fake.mission_start(first)
        case C.Reposition(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt, speed_mps=speed):
            return fake.reposition(lat, lon, alt, speed)
        case C.ChangeSpeed(speed_mps=speed):
            return fake.change_speed(speed)
        case C.MissionUpload(items=items):
            return fake.mission_upload(list(items))
        case C.MissionClear():
            return fake.mission_clear()
        case C.MissionSetCurrent(seq=seq, reset=reset):
            return fake.mission_set_current(seq, reset)
        case C.ParamSet(name=name, value=value):
            return C.ParamSetResult(*fake.param_set(name, value))
        case C.ParamList():
            return tuple(fake.param_list())
        case C.ParamGet(key=key):
            return fake.param_get(key)
        case C.MissionItems():
            return tuple(fake.mission_items())
    return CommandResult(Result.UNSUPPORTED, f"{type(command).__name__} is not scripted in the double")


class FakeShard:
    """A shard host of autopilot doubles (:class:`FakeAutopilot`, or anything with its methods;
    ``None``: a node without an autopilot): what a :class:`~imflysim.mavlink.service.MavlinkService`
    is given in protocol tests.

    Commands are applied at once, on the submitting thread (:func:`execute`). ``latest`` is the
    simulation's latest snapshot (its first ``len(autopilots)`` nodes) with the doubles' status
    table and events — or, without a simulation, a snapshot of no states (``nodes`` given: the
    endpoints answer, but stream no telemetry). It is rebuilt when the simulation moved, a
    command was applied, a double had events, or :data:`REFRESH_S` passed (tests change the
    doubles' state directly too)."""

    REFRESH_S = 0.01

    def __init__(self, simulation, autopilots: list, nodes=None):
        if simulation is None and nodes is None:
            raise ValueError("FakeShard needs a simulation or the nodes")
        if simulation is not None and len(autopilots) > len(simulation.nodes):
            raise ValueError(f"{len(autopilots)} autopilots for {len(simulation.nodes)} nodes")
        self.simulation = simulation
        self.autopilots = list(autopilots)
        self.nodes = tuple(nodes if nodes is not None else simulation.nodes[: len(self.autopilots)])
        self._param_counts = [len(f.param_list()) if f is not None else 0 for f in self.autopilots]
        self._mission_versions = [0] * len(self.autopilots)
        self._lock = threading.RLock()
        self._listeners: list = []
        self._latest = None
        self._base = None
        self._built_at = -1.0
        self._dirty = True

    def submit(self, node_index: int, command, on_reply=None) -> int:
        fake = self.autopilots[node_index]
        result = C.no_autopilot_answer(command) if fake is None else execute(fake, command)
        with self._lock:
            if isinstance(command, (C.MissionUpload, C.MissionClear)):
                self._mission_versions[node_index] += 1
            self._dirty = True
        if on_reply is not None:
            on_reply(result)
        return 0

    def add_listener(self, fn) -> None:
        with self._lock:
            self._listeners.append(fn)

    def remove_listener(self, fn) -> None:
        with self._lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    @property
    def latest(self):
        with self._lock:
            base = self.simulation.latest if self.simulation is not None else None
            now = time.monotonic()
            events = tuple(
                NodeEvent(i, e) for i, f in enumerate(self.autopilots) if f is not None for e in f.drain_events()
            )
            if (
                self._latest is None
                or base is not self._base
                or self._dirty
                or events
                or now - self._built_at >= self.REFRESH_S
            ):
                self._base, self._built_at, self._dirty = base, now, False
                statuses = [f.status() if f is not None else None for f in self.autopilots]
                time_s = base.time_s if base is not None else 0.0
                table = AutopilotTable.from_statuses(statuses, time_s, self._param_counts, self._mission_versions)
                if base is not None:
                    n = len(self.autopilots)
                    whole = {} if n == len(base.states) else {"sensors": (), "estimates": None, "sensor_table": None}
                    self._latest = dataclasses.replace(
                        base,
                        nodes=self.nodes,
                        states=base.states[:n],
                        status=base.status[:n],
                        autopilot=table,
                        events=events,
                        **whole,
                    )
                else:
                    self._latest = Snapshot(
                        0,
                        0.0,
                        (),
                        np.zeros((0, len(STATE_FIELDS))),
                        np.zeros(0, np.int8),
                        {},
                        (0.0, 0.0, 0.0),
                        table,
                        events,
                    )
                for fn in list(self._listeners):
                    fn(self._latest)
            return self._latest
