"""A node as a headless script drives it: commands through the shard boundary, status from the snapshot.

:class:`NodeClient` holds no object inside a shard: each method sends one command
(``autopilot/commands.py``) with :meth:`Simulation.command` — applied at once at the
current frame, the result returned — and every read comes from the latest snapshot's
status table. It is for code that steps the simulation itself (``Simulation.step`` in
its own loop: scripts, notebooks, tests); with a :class:`~imflysim.sim.runner.SimRunner`
stepping it, use ``SimRunner.command`` instead. Events (MISSION_ITEM_REACHED, STATUSTEXT,
…) are collected from every snapshot from the client's creation on (:meth:`drain_events`).
"""

from __future__ import annotations

from imflysim.autopilot.commands import (
    Arm,
    ArmWhenReady,
    ChangeSpeed,
    Disarm,
    Hold,
    Land,
    MissionClear,
    MissionItems,
    MissionSetCurrent,
    MissionStart,
    MissionUpload,
    Offboard,
    ParamGet,
    ParamList,
    ParamSet,
    ParamSetResult,
    Reposition,
    ReturnToLaunch,
    SetBattery,
    SetMode,
    Takeoff,
)
from imflysim.autopilot.interface import (
    AutopilotStatus,
    CommandResult,
    Event,
    FlightMode,
    Home,
    MissionItem,
    MissionState,
    OffboardSetpoint,
    ParamInfo,
)
from imflysim.autopilot.phases import PHASES, Phase


class NodeClient:
    """Node ``index`` of ``target``, a Simulation or a SimRunner (see module docstring)."""

    def __init__(self, target, index: int):
        simulation = getattr(target, "simulation", target)
        if not 0 <= index < len(simulation.nodes):
            raise IndexError(f"node index {index} outside 0..{len(simulation.nodes) - 1}")
        self.target = target
        self.simulation = simulation
        self.index = index
        self._events: list[Event] = []
        simulation.add_listener(self._on_snapshot)

    def _on_snapshot(self, snapshot) -> None:
        self._events.extend(e.event for e in snapshot.events if e.node_index == self.index)

    def close(self) -> None:
        """Stop collecting events."""
        self.simulation.remove_listener(self._on_snapshot)

    def _do(self, command):
        return self.target.command(self.index, command)

    # -- status (the latest snapshot) --------------------------------------------------
    @property
    def has_autopilot(self) -> bool:
        table = self.target.latest.autopilot
        return table is not None and table.has_autopilot(self.index)

    def status(self) -> AutopilotStatus | None:
        return self.target.latest.autopilot_status(self.index)

    @property
    def mode(self) -> FlightMode:
        return self.status().mode

    @property
    def armed(self) -> bool:
        return self.status().armed

    @property
    def landed(self) -> bool:
        """The land detector's verdict (the autopilot's ``landed``)."""
        return bool(self.target.latest.autopilot.landed[self.index])

    @property
    def phase(self) -> Phase:
        return PHASES[int(self.target.latest.autopilot.phase[self.index])]

    @property
    def home(self) -> Home | None:
        return self.status().home

    @property
    def mission_cur(self) -> int:
        """The current mission item."""
        return int(self.target.latest.autopilot.mission_current[self.index])

    @property
    def mission_done(self) -> bool:
        return self.status().mission_state is MissionState.COMPLETE

    def drain_events(self) -> list[Event]:
        out, self._events = self._events, []
        return out

    # -- commands ----------------------------------------------------------------------
    def arm(self, force: bool = False) -> CommandResult:
        return self._do(Arm(force))

    def arm_when_ready(self) -> CommandResult:
        """Arm once the preflight checks pass (the estimate has converged)."""
        return self._do(ArmWhenReady())

    def disarm(self, force: bool = False) -> CommandResult:
        return self._do(Disarm(force))

    def set_mode(self, mode: FlightMode) -> CommandResult:
        return self._do(SetMode(FlightMode(mode)))

    def takeoff(self, alt_m: float | None = None) -> CommandResult:
        return self._do(Takeoff(alt_m))

    def land(self) -> CommandResult:
        return self._do(Land())

    def return_to_launch(self) -> CommandResult:
        return self._do(ReturnToLaunch())

    def hold(self) -> CommandResult:
        return self._do(Hold())

    def mission_start(self, first: int = 0) -> CommandResult:
        return self._do(MissionStart(first))

    def reposition(
        self, lat_deg: float, lon_deg: float, alt_amsl_m: float | None, speed_mps: float | None = None
    ) -> CommandResult:
        return self._do(Reposition(lat_deg, lon_deg, alt_amsl_m, speed_mps))

    def change_speed(self, speed_mps: float) -> CommandResult:
        return self._do(ChangeSpeed(speed_mps))

    def mission_upload(self, items: list[MissionItem]) -> CommandResult:
        return self._do(MissionUpload(tuple(items)))

    def mission_clear(self) -> CommandResult:
        return self._do(MissionClear())

    def mission_set_current(self, seq: int, reset: bool = False) -> CommandResult:
        return self._do(MissionSetCurrent(seq, reset))

    def offboard_setpoint(self, setpoint: OffboardSetpoint) -> None:
        self._do(Offboard(setpoint))

    def set_battery(self, remaining_pct: float | None) -> CommandResult:
        """Fault injection: pin the battery's remaining charge (percent); ``None`` releases it."""
        return self._do(SetBattery(remaining_pct))

    # -- parameters and mission items (queries) -------------------------------------------
    def param_set(self, name: str, value: float) -> tuple[bool, ParamInfo | None, str]:
        result: ParamSetResult = self._do(ParamSet(name, value))
        return result.accepted, result.info, result.reason

    def param_get(self, name_or_index: str | int) -> ParamInfo | None:
        return self._do(ParamGet(name_or_index))

    def param_list(self) -> list[ParamInfo]:
        return list(self._do(ParamList()))

    def mission_items(self) -> list[MissionItem]:
        """The stored mission, as uploaded."""
        return list(self._do(MissionItems()))
