"""One node's autopilot: the PX4 mode machine common to all airframes, and its command surface.

The logic is event driven: a vehicle changes what its group's vectorised controller
flies (through the group's command surface: ``Group`` and its airframe subclasses'
setpoint methods) when a command arrives or when the group wakes it (a target
reached, a timer expired, touchdown, setpoint loss, a battery threshold; see
``group.py``). Between events no per-vehicle Python runs.

:class:`Autopilot` is the mode machine: the flight mode (PX4's navigation state), the
:class:`~imflysim.autopilot.phases.Phase` inside it and the
:class:`~imflysim.autopilot.phases.ItemPhase` of the current mission item, every
transition between modes (:meth:`Autopilot._set_mode` is the one place the mode
changes), arming and disarming, and the commands. It delegates to its parts:

- ``mission_executor.py`` — the stored mission, its current item and state machine;
- ``arming.py`` — the preflight checks (the same vectorised checks fill the status table);
- ``failsafe.py`` — the battery levels, the offboard-loss timeout and the data-link-loss failsafe;
- ``params.py`` — the PX4 parameters.

Threading: none. Nothing outside the shard holds an autopilot: its commands arrive as
data (``commands.py``) that the shard applies at a snapshot boundary through
``dispatch.execute``, on the thread that steps the shard, and its status and events
leave in the snapshot (``status.py``). The command methods only touch Python state and
the group's arrays; the JSBSim properties are written in the next outer step, so a
command takes effect at a fixed frame — deterministically.

The subclasses (``multicopter.py``, ``fixedwing.py``) implement the airframe's flight
behaviours: hold, takeoff, land, return phases, mission items and offboard setpoints.
"""

from __future__ import annotations

import math

import numpy as np

from imflysim.autopilot import arming
from imflysim.autopilot import mission as M
from imflysim.autopilot.failsafe import (
    LEVEL_NAMES,
    POSITION_LOSS_MODE,
    POSITION_LOSS_TEXT,
    BatteryFailsafe,
    BatteryLevel,
    DatalinkFailsafe,
    DatalinkPhase,
    DllAction,
    battery_action,
    dll_action,
    dll_ignored,
    offboard_lost,
)
from imflysim.autopilot.interface import (
    CommandResult,
    Event,
    FlightMode,
    Home,
    LocalOrigin,
    MissionItem,
    OffboardSetpoint,
    ParamInfo,
    Result,
)
from imflysim.autopilot.mission_executor import MissionExecutor
from imflysim.autopilot.mission_state import MissionEvent
from imflysim.autopilot.params import ParamStore
from imflysim.autopilot.phases import ItemPhase, Phase
from imflysim.frames import FrameChange, LocalFrame

OFFBOARD_MIN_SETPOINTS = 2
"""PX4 needs the setpoint stream before the switch: at least this many setpoints, the
latest younger than COM_OF_LOSS_T (simulated time)."""

ACCEPTED = CommandResult(Result.ACCEPTED)
TAKEOFF_ALT_MAX_M = 10000.0
"""A takeoff altitude above home beyond this is refused (a unit or frame mistake, not a flight)."""
MANUAL_INPUT_MODES = {
    FlightMode.MANUAL: "Manual",
    FlightMode.STABILIZED: "Stabilized",
    FlightMode.ALTCTL: "Altitude",
    FlightMode.POSCTL: "Position",
}
"""Modes flown with sticks, by PX4's display name: refused, the simulation has no RC or MANUAL_CONTROL input."""
CRUISE_PARAMS = ("MPC_XY_CRUISE", "FW_AIRSPD_TRIM")
"""Parameters whose change re-applies the cruise speed at once."""


def _denied(reason: str) -> CommandResult:
    return CommandResult(Result.DENIED, reason)


def _temp(reason: str) -> CommandResult:
    return CommandResult(Result.TEMPORARILY_REJECTED, reason)


class Autopilot:
    """Base class: the mode machine, arming, commands, offboard and events (see module docstring)."""

    vehicle_type = ""

    def __init__(self, group, k: int, node_id: str, model: str):
        self.group, self.k, self.node_id, self.model = group, k, node_id, model
        self.params = ParamStore(self.vehicle_type, model)
        self._applied_version = -1
        self.mode = FlightMode.HOLD
        self._phase = Phase.NONE
        self._item_phase = ItemPhase.NONE
        self.armed = False
        self.crashed = False
        self.direct = False
        """Direct actuator control (``Simulation.set_actuators``): the autopilot is bypassed."""
        self.home: Home | None = None
        self.planned_home: Home | None = None
        """Where the vehicle stands before its estimator has aligned (a planner's home, as QGroundControl's
        planned home): the feasibility checks use it until :attr:`home` is set."""
        self.home_ned = np.zeros(3)
        """Home in the group's frame."""
        self.home_yaw = 0.0
        """Heading at home (a fixed wing's Return lands along it)."""
        self.local_origin: LocalOrigin | None = None
        """The node's local frame (PX4's EKF origin): set once, where the vehicle starts."""
        self._local_to_group: FrameChange | None = None
        self.missions = MissionExecutor(self)
        self.cruise_override: float | None = None
        self.of_setpoint: OffboardSetpoint | None = None
        self.of_count = 0
        self.of_last_t = -math.inf
        self.battery = BatteryFailsafe()
        self.dll = DatalinkFailsafe()
        """The data-link-loss failsafe (NAV_DLL_ACT after COM_FAIL_ACT_T, COM_DLL_EXCEPT's modes excepted)."""
        self._takeoff_alt: float | None = None
        self._takeoff_then_mission = False
        """The take-off in progress is a mission's (Mission mode goes on with the mission after it)."""
        self._boot_t = 0.0
        self.intended_mode = FlightMode.HOLD
        """The mode the position-loss failsafe took over from (PX4's user-intended mode): taken up again when the
        position estimate returns in the air, reported again once the vehicle has landed and disarmed."""
        self._set_mode(FlightMode.HOLD)

    # ------------------------------------------------------------------ the mode machine's state
    @property
    def phase(self) -> Phase:
        """Where the mode machine is inside the current mode."""
        return self._phase

    @phase.setter
    def phase(self, phase: Phase) -> None:
        self._phase = phase
        self.group.set_phases(self.k, phase, self._item_phase)

    @property
    def item_phase(self) -> ItemPhase:
        """Where the current mission item stands (Mission mode)."""
        return self._item_phase

    @item_phase.setter
    def item_phase(self, phase: ItemPhase) -> None:
        self._item_phase = phase
        self.group.set_phases(self.k, self._phase, phase)

    def _set_mode(self, mode: FlightMode) -> None:
        """The one place the flight mode changes (no checks: the commands check first)."""
        if self.mode is FlightMode.MISSION and mode is not FlightMode.MISSION:
            self.missions.on(MissionEvent.SUSPENDED)
        self.mode = mode
        self.group.set_mode(self.k, mode)
        if self.dll.phase is DatalinkPhase.IDLE and self.group.dl_lost[self.k]:
            self.group.dl_check_t[self.k] = self.t  # the link is lost: the new mode may not be excepted
        if mode is not FlightMode.MANUAL and self.group.passive[self.k]:
            self.group.set_passive(self.k, False)  # an automatic mode engages the controllers

    # ------------------------------------------------------------------ helpers
    @property
    def t(self) -> float:
        return self.group.t

    def _event(self, kind: str, seq: int = -1, severity: int = 6, text: str = "") -> None:
        """Report ``kind`` (it leaves the shard with the next snapshot)."""
        self.group.events.append((self.k, Event(kind, seq, severity, text, self.t)))

    def _say(self, text: str, severity: int = 6) -> None:
        self._event("statustext", severity=severity, text=text)

    @property
    def landed(self) -> bool:
        return bool(self.group.landed[self.k])

    @property
    def in_air(self) -> bool:
        return not self.landed

    def pos(self) -> np.ndarray:
        return self.group.est.pos[self.k]

    def vel(self) -> np.ndarray:
        return self.group.est.vel[self.k]

    def yaw(self) -> float:
        return float(self.group.est.euler[self.k, 2])

    def item_ned(self, it: MissionItem) -> np.ndarray:
        """The item's position in the group's frame; lat/lon 0 (land/takeoff "here") → current."""
        est, k = self.group.est, self.k
        here = it.lat_deg == 0.0 and it.lon_deg == 0.0
        lat, lon = (float(est.lat_deg[k]), float(est.lon_deg[k])) if here else (it.lat_deg, it.lon_deg)
        ground = self.group.ground_alt_amsl_m(k, lat, lon)  # the terrain at the item (terrain-frame altitudes)
        home_alt = self.home.alt_amsl_m if self.home else ground
        return self.global_to_ned(lat, lon, M.item_amsl(it, home_alt, ground))

    def global_to_ned(self, lat: float, lon: float, alt_amsl: float | None) -> np.ndarray:
        """A geodetic point in the group's frame (``alt_amsl`` None: the current altitude)."""
        alt = float(self.group.est.alt_amsl_m[self.k]) if alt_amsl is None else alt_amsl
        return np.array([float(c) for c in self.group.frame.ned(lat, lon, alt)])

    def local_to_group(self, position_ned_m) -> np.ndarray:
        """A position in the node's local frame (offboard setpoints) in the group's frame."""
        if self._local_to_group is None:
            raise RuntimeError(f"{self.node_id}: no local frame before the autopilot's first step")
        return np.array(self._local_to_group.apply(*(float(c) for c in position_ned_m)))

    def rel_alt(self) -> float:
        return float(self.home_ned[2] - self.pos()[2])

    # ------------------------------------------------------------------ lifecycle
    def start(self, airborne: bool) -> None:
        """First outer step: set home; an airborne start is armed and holding."""
        g, k = self.group, self.k
        lat, lon = float(g.est.lat_deg[k]), float(g.est.lon_deg[k])
        ground = float(g.est.alt_amsl_m[k] - g.est.agl[k])
        self.home = Home(lat, lon, ground)
        frame = LocalFrame(lat, lon, ground)
        self.local_origin = LocalOrigin(frame, self.t)
        self._local_to_group = frame.change_to(g.frame)
        self.home_ned = self.global_to_ned(lat, lon, ground)
        self.home_yaw = self.yaw()
        g.set_home(k, self.home, self.home_ned)
        g.set_local_origin(k, self.local_origin)
        self._boot_t = self.t
        g.set_boot_time(k, self.t)
        self._update_battery_watch()
        if airborne:
            # Spawned in the air: armed, in Manual with the start trim as the "sticks" (the
            # controllers stay out of the loop: trimmed free flight) until a command or a
            # mission engages an automatic mode. A mode asked for before the estimator aligned
            # (a scenario's autostart mission) is kept, and engaged when the estimate converges.
            self.armed = True
            g.set_armed(k, True)
            if self.mode is FlightMode.HOLD:  # a mode asked for before the estimator aligned is kept
                self._set_mode(FlightMode.MANUAL)
            g.passive[k] = True
            if self.mode is not FlightMode.MANUAL:
                g.arm_pending[k] = True  # and engaged when the estimate converges (arm_now_ready)
        else:
            self._disarmed()
        g.mark_dirty(k)

    def apply_params_if_changed(self) -> None:
        if self._applied_version != self.params.version:
            self._applied_version = self.params.version
            self.apply_params()
            self.group.mark_dirty(self.k)

    def apply_params(self) -> None:  # subclasses copy parameters into the group arrays
        g, k, p = self.group, self.k, self.params
        g.battery.capacity[k] = p["BAT1_CAPACITY"]
        g.battery.cells[k] = p["BAT1_N_CELLS"]
        g.battery.v_charged[k] = p["BAT1_V_CHARGED"]
        g.battery.v_empty[k] = p["BAT1_V_EMPTY"]
        g.battery.r_int[k] = p["BAT1_R_INTERNAL"]
        self.group.dl_loss[self.k] = p["COM_DL_LOSS_T"]
        if self.dll.phase is not DatalinkPhase.DELAY:
            self.dll.configure(p["COM_FAIL_ACT_T"])
        self._sync_arming_params()

    def _sync_arming_params(self) -> None:
        """The parameters the arming checks read, into the group's arrays (at once: a PARAM_SET
        followed by an ARM in the same period sees the new value, as in PX4)."""
        for name in arming.PARAMS:
            self.group.set_arm_param(self.k, name, self.params[name])

    def on_crash(self) -> None:
        if not self.crashed:
            self.crashed = True
            self.armed = False
            self.group.set_armed(self.k, False)
            self.group.clear_watches(self.k)
            self._say("vehicle crashed", 2)

    # ------------------------------------------------------------------ wake
    def wake(self) -> None:
        """The group saw one of this vehicle's watched conditions; find which and act."""
        g, k, t = self.group, self.k, self.t
        if self.mode is FlightMode.OFFBOARD and offboard_lost(t, self.of_last_t, self.params):
            self._say("offboard setpoints lost: switching to Hold", 4)
            g.clear_watches(k)
            self._set_mode(FlightMode.HOLD)
            self._enter_hold()
            return
        self._check_battery()
        self.on_wake()

    def on_wake(self) -> None:  # subclasses: react to reached / timer / landed watches
        pass

    # -- the position-loss failsafe (docs/autopilot.md, "GPS loss")
    def on_position_lost(self) -> None:
        """The horizontal position went invalid in flight. PX4's commander falls back from a mode that needs a
        position (Mission, Hold, Return, Land, Takeoff, Offboard) through Return and Land to the first that can
        run without one: Descend (``failsafe.POSITION_LOSS_MODE``)."""
        self.intended_mode = self.mode
        self.group.clear_watches(self.k)
        self._set_mode(POSITION_LOSS_MODE)
        self._say(POSITION_LOSS_TEXT, 2)
        self._enter_descend()

    def _enter_descend(self) -> None:  # subclasses: what the airframe flies in Descend
        raise NotImplementedError

    def on_position_regained(self) -> None:
        """The group's position-loss condition ended: GPS back in the air, or the vehicle down in Descend."""
        if self.mode is not POSITION_LOSS_MODE or self.crashed or not self.armed:
            return
        if self.landed:  # touched down in Descend: PX4's land detector, then COM_DISARM_LAND
            self.group.clear_watches(self.k)
            self._say("landing detected")
            self._idle_on_ground()
            return
        self._say("Horizontal position estimate regained", 4)
        self._resume_navigation()

    def _resume_navigation(self) -> None:
        """After the position-loss failsafe: take up the intended mode where it stands (the mission at its item)."""
        intended, missions = self.intended_mode, self.missions
        if intended is FlightMode.MISSION and not missions.done and missions.current < len(missions.items):
            missions.start(missions.current)
        elif intended is FlightMode.RTL:
            self._set_mode(FlightMode.RTL)
            self._enter_rtl()
        elif intended is FlightMode.LAND:
            self._set_mode(FlightMode.LAND)
            self._enter_land()
        else:  # Hold, a finished mission, a take-off; Offboard needs its stream again first
            self._set_mode(FlightMode.HOLD)
            self._enter_hold()

    def _refused_without_position(self) -> CommandResult | None:
        """A mode that needs a position is refused while the position-loss failsafe holds (PX4's mode requirements:
        "Switching to … is currently not possible")."""
        if self.mode is POSITION_LOSS_MODE and self.group.nav_lost[self.k]:
            return _temp("Switching is currently not possible: no horizontal position estimate")
        return None

    def _update_battery_watch(self) -> None:
        self.group.watch_battery(self.k, self.battery.next_threshold(self.params), self.battery.level)

    def _check_battery(self) -> None:
        level = self.battery.rise(self.battery_remaining(), self.params)
        if level is None:
            return
        self._update_battery_watch()
        self._say(
            f"battery {LEVEL_NAMES[level]}: {self.battery_remaining() * 100:.0f} % remaining",
            4 if level is BatteryLevel.LOW else 2,
        )
        if not self.armed or self.landed:
            return
        mode = battery_action(level, int(self.params["COM_LOW_BAT_ACT"]), self.mode)
        if mode is FlightMode.LAND:
            self._set_mode(FlightMode.LAND)
            self._enter_land()
        elif mode is FlightMode.RTL:
            self._set_mode(FlightMode.RTL)
            self._enter_rtl()

    def battery_remaining(self) -> float:
        g, k = self.group, self.k
        if not math.isnan(g.bat_override[k]):
            return float(g.bat_override[k])
        return float(g.battery.remaining[k])

    # ------------------------------------------------------------------ airframe behaviours
    def _enter_hold(self) -> None:
        raise NotImplementedError

    def _enter_takeoff(self, alt_rel_m: float, then_mission: bool = False) -> None:
        raise NotImplementedError

    def _enter_land(self) -> None:
        raise NotImplementedError

    def _enter_rtl(self) -> None:
        raise NotImplementedError

    def _disarmed(self) -> None:
        raise NotImplementedError

    def _apply_offboard(self, sp: OffboardSetpoint) -> str:
        raise NotImplementedError

    def _activate_nav_item(self, it: MissionItem) -> None:
        raise NotImplementedError

    def _reposition(self, target: np.ndarray, speed: float | None) -> None:
        raise NotImplementedError

    def _cruise_speed_default(self) -> float:
        raise NotImplementedError

    def _idle_on_ground(self) -> None:
        raise NotImplementedError

    def _enter_hold_here(self) -> None:
        """Hold where the vehicle is without leaving the current mode."""
        self._enter_hold()

    def _apply_cruise(self) -> None:
        pass

    # ================================================================== the command surface
    # -- parameters
    def param_set(self, name: str, value: float) -> tuple[bool, ParamInfo | None, str]:
        ok, info, reason = self.params.set(name, value)
        if ok and name in CRUISE_PARAMS:
            self._apply_cruise()
        if ok and name in arming.PARAMS:
            self._sync_arming_params()
        return ok, info, reason

    # -- arming
    def _ready_to_arm(self) -> tuple[bool, str]:
        check = arming.ArmCheck(int(arming.evaluate(self.group)[self.k]))
        return check is arming.ArmCheck.READY, arming.reason(
            check, self.battery_remaining(), self.mode, self.missions.infeasible
        )

    def arm(self, force: bool = False) -> CommandResult:
        if self.armed:
            return ACCEPTED
        if self.crashed:
            return _denied("vehicle crashed")
        if not force:
            ok, reason = self._ready_to_arm()
            if not ok:
                return _denied(f"Arming denied: {reason}")  # said once, by whoever asked (COMMAND_ACK + STATUSTEXT)
        self.armed = True
        self.group.set_armed(self.k, True)
        self._say("armed" + (" (forced)" if force else ""))
        self.group.reset_landed_timer(self.k)
        self._on_armed()
        return ACCEPTED

    def arm_when_ready(self) -> CommandResult:
        """Arm as soon as the preflight checks pass (the estimate has converged): the scenario's
        autostart, which otherwise would arm before the estimator has aligned."""
        if self.armed:
            return ACCEPTED
        ok, _ = self._ready_to_arm()
        if ok and self.home is not None:
            return self.arm()
        self.group.arm_pending[self.k] = True
        return ACCEPTED

    def arm_now_ready(self) -> None:
        """The group saw the estimate converge for a pending arm (the shard's thread); a vehicle
        spawned in the air is armed already: its requested mode is engaged."""
        if self.armed:
            if self.group.passive[self.k] and self.mode is not FlightMode.MANUAL:
                self.group.set_passive(self.k, False)  # the controllers engage (Offboard sets no mode to do it)
                self._on_armed()
            return
        result = self.arm()
        if not result.ok:
            self._say(result.reason, 4)

    def _on_armed(self) -> None:
        """Start what the mode asks for: takeoff, the mission, or hold (idle on the ground)."""
        if self.mode is FlightMode.TAKEOFF and self.landed:
            self._enter_takeoff(self._takeoff_alt or self.params["MIS_TAKEOFF_ALT"])
        elif self.mode is FlightMode.MISSION and self.missions.items and not self.missions.infeasible:
            self.missions.start(self.missions.resume_index())
        elif self.mode is FlightMode.OFFBOARD and self.of_setpoint is not None:
            self._apply_offboard(self.of_setpoint)
        elif self.landed:
            self._idle_on_ground()
        else:
            self._enter_hold()

    def disarm(self, force: bool = False) -> CommandResult:
        if not self.armed:
            return ACCEPTED
        if self.in_air and not force:
            return _denied("vehicle is in the air (use force to disarm in flight)")
        self._do_disarm("disarmed" + (" (forced)" if force else ""))
        return ACCEPTED

    def _do_disarm(self, text: str) -> None:
        self.dll.reset(self.t)
        self.group.dl_check_t[self.k] = math.inf
        if self.mode is POSITION_LOSS_MODE:  # disarmed, PX4 reports the user-intended mode again
            self._set_mode(self.intended_mode)
        self.armed = False
        self.group.set_armed(self.k, False)
        self.group.clear_watches(self.k)
        self.phase = Phase.NONE
        self.item_phase = ItemPhase.NONE
        self._say(text)
        self._disarmed()

    # -- modes
    def set_mode(self, mode: FlightMode) -> CommandResult:
        result = self._set_mode_checked(FlightMode(mode))
        if result.ok and self.dll.phase is DatalinkPhase.DELAY:
            self.dll.end_delay(self.t)  # the user switched modes during the failsafe's hold: a takeover
            self.group.dl_check_t[self.k] = math.inf
        return result

    def _set_mode_checked(self, mode: FlightMode) -> CommandResult:
        if self.crashed:
            return _denied("vehicle crashed")
        if mode is POSITION_LOSS_MODE:
            return _denied("Descend is the position-loss failsafe's mode, entered by the vehicle only")
        refused = self._refused_without_position()
        if refused is not None:
            return refused
        if mode in MANUAL_INPUT_MODES:
            # PX4 refuses a mode whose requirements fail with TEMPORARILY_REJECTED; these need sticks
            return _temp(f"Switching to {MANUAL_INPUT_MODES[mode]} is currently not possible: no manual control input")
        if mode is FlightMode.HOLD:
            self.group.clear_watches(self.k)
            self._set_mode(FlightMode.HOLD)
            if self.armed and self.in_air:
                self._enter_hold()
            return ACCEPTED
        if mode is FlightMode.TAKEOFF:
            return self._takeoff(None)
        if mode is FlightMode.MISSION:
            return self.missions.mode_command()
        if mode is FlightMode.RTL:
            return self._rtl()
        if mode is FlightMode.LAND:
            return self._land()
        if mode is FlightMode.OFFBOARD:
            if not self._offboard_stream_ok():
                return _denied("no offboard setpoint stream (send setpoints before switching to offboard)")
            reason = self._check_offboard(self.of_setpoint)
            if reason:
                return _denied(reason)
            self.group.clear_watches(self.k)
            self._set_mode(FlightMode.OFFBOARD)
            if self.armed and self.of_setpoint is not None:
                self._apply_offboard(self.of_setpoint)
            self.group.watch_offboard(self.k)
            return ACCEPTED
        return CommandResult(Result.UNSUPPORTED, f"mode {mode.value} is not supported")

    def takeoff(self, alt_m: float | None = None) -> CommandResult:
        return self._takeoff(alt_m)

    def _takeoff(self, alt_m: float | None) -> CommandResult:
        """Take off to ``alt_m`` above home; like PX4, never lower than MIS_TAKEOFF_ALT (said when raised)."""
        if self.crashed:
            return _denied("vehicle crashed")
        if alt_m is not None and not math.isfinite(alt_m):
            alt_m = None  # NaN: "unset" (MAVSDK, QGroundControl)
        if alt_m is not None and alt_m > TAKEOFF_ALT_MAX_M:
            return _denied(f"takeoff altitude {alt_m:.1f} m above home is above the {TAKEOFF_ALT_MAX_M:.0f} m limit")
        if not self.landed:
            if self.mode is FlightMode.TAKEOFF:
                return ACCEPTED
            return _denied("already flying")
        minimum = self.params["MIS_TAKEOFF_ALT"]
        alt = minimum if alt_m is None else max(alt_m, minimum)
        if alt_m is None:
            self._say(f"Using minimum takeoff altitude: {minimum:.2f} m")
        elif alt_m < minimum - 0.1:  # PX4 climbs to the minimum and says so (e.g. an AMSL altitude sent as relative)
            self._say(f"Using minimum takeoff altitude: {minimum:.2f} m", 2)
        self.group.clear_watches(self.k)
        self._set_mode(FlightMode.TAKEOFF)
        self._takeoff_alt = alt
        if self.armed:
            self._enter_takeoff(alt)
        return ACCEPTED

    def land(self) -> CommandResult:
        return self._land()

    def _land(self) -> CommandResult:
        if self.crashed:
            return _denied("vehicle crashed")
        refused = self._refused_without_position()
        if refused is not None:
            return refused
        if not self.armed or self.landed:
            return _denied("vehicle is landed")
        self.group.clear_watches(self.k)
        self._set_mode(FlightMode.LAND)
        self._enter_land()
        return ACCEPTED

    def return_to_launch(self) -> CommandResult:
        return self._rtl()

    def _rtl(self) -> CommandResult:
        if self.crashed:
            return _denied("vehicle crashed")
        refused = self._refused_without_position()
        if refused is not None:
            return refused
        if self.home is None:
            return _denied("no home position")
        if not self.armed or self.landed:
            return _denied("vehicle is landed")
        self.group.clear_watches(self.k)
        self._set_mode(FlightMode.RTL)
        self._enter_rtl()
        return ACCEPTED

    def hold(self) -> CommandResult:
        return self._set_mode_checked(FlightMode.HOLD)

    def mission_start(self, first: int = 0) -> CommandResult:
        refused = self._refused_without_position()
        if refused is not None:
            return refused
        return self.missions.start_command(first)

    def reposition(
        self, lat_deg: float, lon_deg: float, alt_amsl_m: float | None, speed_mps: float | None = None
    ) -> CommandResult:
        if self.crashed:
            return _denied("vehicle crashed")
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and -90 <= lat_deg <= 90 and -180 <= lon_deg <= 180):
            return _denied("invalid position")
        if alt_amsl_m is not None and not math.isfinite(alt_amsl_m):
            alt_amsl_m = None
        if not self.armed or self.landed:
            return _temp("vehicle is landed (take off first)")
        refused = self._refused_without_position()
        if refused is not None:
            return refused
        target = self.global_to_ned(lat_deg, lon_deg, alt_amsl_m)
        self.group.clear_watches(self.k)
        self._set_mode(FlightMode.HOLD)
        self._reposition(target, speed_mps if speed_mps and speed_mps > 0 else None)
        return ACCEPTED

    def change_speed(self, speed_mps: float) -> CommandResult:
        if not (math.isfinite(speed_mps)):
            return _denied("speed is not finite")
        self.cruise_override = speed_mps if speed_mps > 0 else None
        self._apply_cruise()
        return ACCEPTED

    # -- missions
    def mission_upload(self, items: list[MissionItem]) -> CommandResult:
        """Replace the mission (``MissionExecutor.upload``)."""
        return self.missions.upload(items)

    def mission_clear(self) -> CommandResult:
        return self.missions.clear()

    def mission_set_current(self, seq: int, reset: bool = False) -> CommandResult:
        return self.missions.set_current(seq, reset)

    # -- offboard
    def _offboard_stream_ok(self) -> bool:
        return (
            self.of_setpoint is not None
            and self.of_count >= OFFBOARD_MIN_SETPOINTS
            and not offboard_lost(self.t, self.of_last_t, self.params)
        )

    def _check_offboard(self, sp: OffboardSetpoint | None) -> str:
        return "" if sp is not None else "no offboard setpoint"

    def offboard_setpoint(self, setpoint: OffboardSetpoint) -> None:
        if offboard_lost(self.t, self.of_last_t, self.params):
            self.of_count = 0  # the stream had stopped: a new one starts
        self.of_setpoint = setpoint
        self.of_count += 1
        self.of_last_t = self.t
        self.group.offboard_heard(self.k, self.t)
        if self.mode is FlightMode.OFFBOARD and self.armed and not self.crashed:
            self._apply_offboard(setpoint)

    # -- the data link to the ground station
    def gcs_heartbeat(self) -> None:
        """A ground station's HEARTBEAT reached the vehicle: the loss timer restarts; a lost link is regained."""
        g, k = self.group, self.k
        g.gcs_heard(k, self.t)
        if g.dl_lost[k]:
            g.dl_lost[k] = False
            self._say("Data link regained", 6)
            if self.dll.phase is DatalinkPhase.DONE:
                self.dll.reset(self.t)  # a delay still running goes on to its action (PX4 keeps it)
            if self.dll.phase is DatalinkPhase.IDLE:
                g.dl_check_t[k] = math.inf

    def on_datalink_lost(self) -> None:
        """No ground-station HEARTBEAT for COM_DL_LOSS_T: say so, and see whether the failsafe acts."""
        self._say("Connection to ground station lost", 4)
        self.datalink_check()

    def datalink_check(self) -> None:
        """The data-link-loss failsafe (failsafe.py): with the link lost, in the air, armed and in a mode
        COM_DLL_EXCEPT does not except, NAV_DLL_ACT after holding COM_FAIL_ACT_T (terminate and disarm
        at once); a delay that has run out takes its action. The group calls it at ``dl_check_t``."""
        g, k, dll = self.group, self.k, self.dll
        g.dl_check_t[k] = math.inf
        if dll.phase is DatalinkPhase.DELAY:
            if self.t >= dll.action_at_s:
                action = dll.action
                dll.end_delay(self.t)
                self._take_dll_action(action)
                if not g.dl_lost[k]:
                    dll.reset(self.t)  # regained during the delay: the action was the last of it
            else:
                g.dl_check_t[k] = dll.action_at_s
            return
        if dll.phase is not DatalinkPhase.IDLE or not g.dl_lost[k]:
            return
        if not self.armed or self.landed or self.crashed:
            return
        action = dll_action(self.params["NAV_DLL_ACT"])
        if action is DllAction.DISABLED or dll_ignored(self.mode, self.params["COM_DLL_EXCEPT"]):
            return
        delay_s = dll.start(self.t, action, self.params["COM_FAIL_ACT_T"])
        if delay_s <= 0.0:
            self._take_dll_action(action)
            return
        # PX4's framework: Hold for the delay ("Failsafe activated: entering Hold for N seconds"), then the action
        self._say(f"Failsafe activated: entering Hold for {int(delay_s + 0.5)} seconds", 2)
        if self.mode is not FlightMode.HOLD:
            g.clear_watches(k)
            self._set_mode(FlightMode.HOLD)
            self._enter_hold()
        g.dl_check_t[k] = dll.action_at_s

    def _take_dll_action(self, action: DllAction) -> None:
        """NAV_DLL_ACT: 1 Hold, 2 Return, 3 Land, 5 terminate and 6 disarm (the motors stop)."""
        if not self.armed or self.crashed:
            return
        if action is DllAction.HOLD and self.mode is not FlightMode.HOLD:
            self.group.clear_watches(self.k)
            self._set_mode(FlightMode.HOLD)
            self._enter_hold()
        elif action is DllAction.RETURN and self.mode not in (FlightMode.RTL, FlightMode.LAND):
            self._set_mode(FlightMode.RTL)
            self._enter_rtl()
        elif action is DllAction.LAND and self.mode is not FlightMode.LAND:
            self._set_mode(FlightMode.LAND)
            self._enter_land()
        elif action in (DllAction.TERMINATE, DllAction.DISARM):
            self._do_disarm(
                "data link lost: " + ("flight termination" if action is DllAction.TERMINATE else "disarmed")
            )

    # -- simulation-only extras (not part of the MAVLink surface)
    def set_battery(self, remaining_pct: float | None) -> CommandResult:
        """Fault injection: pin the battery's remaining charge (percent), or ``None`` to release."""
        g, k = self.group, self.k
        if remaining_pct is not None and not math.isfinite(remaining_pct):
            return _denied(f"battery charge {remaining_pct!r} % is not a number")
        g.bat_override[k] = math.nan if remaining_pct is None else max(0.0, min(1.0, remaining_pct / 100.0))
        self.battery.recharge(self.battery_remaining(), self.params)
        self._update_battery_watch()
        return ACCEPTED
