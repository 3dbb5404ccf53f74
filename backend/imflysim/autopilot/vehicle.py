"""One node's autopilot: the :class:`AutopilotHandle` and the PX4 mode logic common to all airframes.

The logic is event driven: a vehicle changes what its group's vectorised controller
flies (rows of the group's setpoint arrays) when a command arrives (a handle call) or
when the group wakes it (a target reached, a timer expired, touchdown, setpoint loss,
a battery threshold; see ``group.py``). Between events no per-vehicle Python runs.

Threading: every public method takes the fleet's lock (one per shard, held by the
simulation thread once per outer step) and only touches Python state; the JSBSim
properties are written by the simulation thread in the next outer step, so a command
takes effect at the next snapshot boundary — deterministically — and no call ever
waits for the simulation to advance.

The subclasses (``multicopter.py``, ``fixedwing.py``) implement the airframe's flight
behaviours: hold, takeoff, land, return phases, mission items and offboard setpoints.
"""

from __future__ import annotations

import collections
import math
import threading

import numpy as np

from imflysim.autopilot import mission as M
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
from imflysim.autopilot.mission_state import MissionEvent, MissionProgress
from imflysim.autopilot.params import ParamStore
from imflysim import frames
from imflysim.frames import FrameChange, LocalFrame

MODE_CODES = {m: i for i, m in enumerate(FlightMode)}
OFFBOARD_MIN_SETPOINTS = 2
"""PX4 needs the setpoint stream before the switch: at least this many setpoints, the
latest younger than COM_OF_LOSS_T (simulated time)."""
EVENT_QUEUE = 512

ACCEPTED = CommandResult(Result.ACCEPTED)
TAKEOFF_ALT_MAX_M = 10000.0
"""A takeoff altitude above home beyond this is refused (a unit or frame mistake, not a flight)."""
MANUAL_INPUT_MODES = {FlightMode.MANUAL: "Manual", FlightMode.STABILIZED: "Stabilized", FlightMode.ALTCTL: "Altitude",
                      FlightMode.POSCTL: "Position"}
"""Modes flown with sticks, by PX4's display name: refused, the simulation has no RC or MANUAL_CONTROL input."""


def _denied(reason: str) -> CommandResult:
    return CommandResult(Result.DENIED, reason)


def _temp(reason: str) -> CommandResult:
    return CommandResult(Result.TEMPORARILY_REJECTED, reason)


class Autopilot:
    """Base class: status, parameters, arming, modes, missions, offboard and events."""

    vehicle_type = ""

    def __init__(self, group, k: int, node_id: str, model: str, lock: threading.RLock):
        self.group, self.k, self.node_id, self.model = group, k, node_id, model
        self._lock = lock
        self.params = ParamStore(self.vehicle_type, model)
        self._applied_version = -1
        self.mode = FlightMode.HOLD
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
        self.local_origin: LocalOrigin | None = None
        """The node's local frame (PX4's EKF origin): set once, where the vehicle starts."""
        self._local_to_group: FrameChange | None = None
        self.mission: list[MissionItem] = []
        self.mission_as_uploaded: list[MissionItem] = []
        """The items as they came (NaN params kept, as PX4 keeps them): what a download gives back."""
        self.mission_cur = 0
        self.mission_infeasible = ""
        """Why PX4's feasibility checks will not fly the stored mission ("": they will); decided at upload."""
        self.mission_progress = MissionProgress()
        """Where the mission stands (MISSION_CURRENT's mission_state); changed only through :meth:`_progress`."""
        self._jump_left: dict[int, int] = {}
        self.phase = ""
        """Sub-state of the current mode (e.g. RTL "climb", "return", "descend", "land")."""
        self.item_phase = ""
        self.cruise_override: float | None = None
        self.events: collections.deque[Event] = collections.deque(maxlen=EVENT_QUEUE)
        self.of_setpoint: OffboardSetpoint | None = None
        self.of_count = 0
        self.of_last_t = -math.inf
        self.battery_level = 0  # 0 ok, 1 low, 2 critical, 3 emergency
        self._takeoff_alt: float | None = None
        self._set_mode(FlightMode.HOLD)
        self._boot_t = 0.0

    # ------------------------------------------------------------------ helpers
    @property
    def t(self) -> float:
        return self.group.t

    def _event(self, kind: str, seq: int = -1, severity: int = 6, text: str = "") -> None:
        self.events.append(Event(kind, seq, severity, text, self.t))

    def _say(self, text: str, severity: int = 6) -> None:
        self._event("statustext", severity=severity, text=text)

    def _set_mode(self, mode: FlightMode) -> None:
        if self.mode is FlightMode.MISSION and mode is not FlightMode.MISSION:
            self._progress(MissionEvent.SUSPENDED)
        self.mode = mode
        self.group.mode_code[self.k] = MODE_CODES[mode]
        if mode is not FlightMode.MANUAL and self.group.passive[self.k]:
            self.group.passive[self.k] = False  # an automatic mode engages the controllers
            self.group.dirty[self.k] = True

    def _progress(self, event: MissionEvent) -> bool:
        """Move the mission state machine; a change is reported at once (MISSION_CURRENT). True if it changed."""
        if self.mission_progress.on(event):
            self._event("mission_current", self.mission_cur)
            return True
        return False

    def _report_reached(self, seq: int) -> None:
        """Mission item ``seq`` is done: MISSION_ITEM_REACHED, and the mission is under way."""
        self._event("mission_item_reached", seq)
        self._progress(MissionEvent.ITEM_REACHED)

    def _landed_on_land_item(self) -> None:
        """Touchdown while the mission's current item is a land item: that item and the mission are done."""
        if self.mode is FlightMode.MISSION and self.mission_cur < len(self.mission) \
                and self.mission[self.mission_cur].command == M.NAV_LAND:
            self._report_reached(self.mission_cur)
            self._progress(MissionEvent.FINISHED)

    @property
    def mission_done(self) -> bool:
        return self.mission_progress.state is MissionState.COMPLETE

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

    # ------------------------------------------------------------------ lifecycle (sim thread, lock held)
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
        g.home_z[k] = self.home_ned[2]
        self._boot_t = self.t
        self._update_battery_watch()
        if airborne:
            # Spawned in the air: armed, in Manual with the start trim as the "sticks" (the
            # controllers stay out of the loop: trimmed free flight) until a command or a
            # mission engages an automatic mode. A mode asked for before the estimator aligned
            # (a scenario's autostart mission) is kept, and engaged when the estimate converges.
            self.armed = True
            g.armed[k] = True
            if self.mode is FlightMode.HOLD:
                self._set_mode(FlightMode.MANUAL)
            g.passive[k] = True
        else:
            self._disarmed()
        g.dirty[k] = True

    def apply_params_if_changed(self) -> None:
        if self._applied_version != self.params.version:
            self._applied_version = self.params.version
            self.apply_params()
            self.group.dirty[self.k] = True

    def apply_params(self) -> None:  # subclasses copy parameters into the group arrays
        g, k, p = self.group, self.k, self.params
        g.battery.capacity[k] = p["BAT1_CAPACITY"]
        g.battery.cells[k] = p["BAT1_N_CELLS"]
        g.battery.v_charged[k] = p["BAT1_V_CHARGED"]
        g.battery.v_empty[k] = p["BAT1_V_EMPTY"]
        g.battery.r_int[k] = p["BAT1_R_INTERNAL"]

    def on_crash(self) -> None:
        if not self.crashed:
            self.crashed = True
            self.armed = False
            self.group.armed[self.k] = False
            self.group.clear_watches(self.k)
            self._say("vehicle crashed", 2)

    # ------------------------------------------------------------------ wake (sim thread, lock held)
    def wake(self) -> None:
        """The group saw one of this vehicle's watched conditions; find which and act."""
        g, k, t = self.group, self.k, self.t
        if self.mode is FlightMode.OFFBOARD and t - self.of_last_t > self.params["COM_OF_LOSS_T"]:
            self._say("offboard setpoints lost: switching to Hold", 4)
            g.clear_watches(k)
            self._set_mode(FlightMode.HOLD)
            self._enter_hold()
            return
        self._check_battery()
        self.on_wake()

    def on_wake(self) -> None:  # subclasses: react to reached / timer / landed watches
        pass

    def on_position_lost(self) -> None:  # subclasses: the position-loss failsafe
        pass

    def on_position_regained(self) -> None:
        pass

    def _resume_navigation(self) -> None:
        """After the position-loss failsafe: take up the mode where it stands (the mission at its item)."""
        if self.mode is FlightMode.MISSION and not self.mission_done and self.mission_cur < len(self.mission):
            self._run_item(self.mission_cur)
        elif self.mode is FlightMode.RTL:
            self._enter_rtl()
        elif self.mode is FlightMode.LAND:
            self._enter_land()
        else:
            self._enter_hold()

    def _update_battery_watch(self) -> None:
        p, lvl = self.params, self.battery_level
        nxt = {0: p["BAT_LOW_THR"], 1: p["BAT_CRIT_THR"], 2: p["BAT_EMERGEN_THR"]}.get(lvl, -math.inf)
        self.group.bat_next[self.k] = nxt
        self.group.w_battery[self.k] = True

    def _check_battery(self) -> None:
        level = self._battery_level()
        if level <= self.battery_level:
            return
        self.battery_level = level
        self._update_battery_watch()
        names = {1: "low", 2: "critical", 3: "emergency"}
        self._say(f"battery {names[level]}: {self.battery_remaining() * 100:.0f} % remaining", 4 if level == 1 else 2)
        act = int(self.params["COM_LOW_BAT_ACT"])
        if not self.armed or self.landed:
            return
        if act == 2 and level >= 2 and self.mode is not FlightMode.LAND:
            self._set_mode(FlightMode.LAND)
            self._enter_land()
        elif act == 3 and level == 2 and self.mode not in (FlightMode.RTL, FlightMode.LAND):
            self._set_mode(FlightMode.RTL)
            self._enter_rtl()
        elif act == 3 and level >= 3 and self.mode is not FlightMode.LAND:
            self._set_mode(FlightMode.LAND)
            self._enter_land()

    def battery_remaining(self) -> float:
        g, k = self.group, self.k
        if not math.isnan(g.bat_override[k]):
            return float(g.bat_override[k])
        return float(g.battery.remaining[k])

    def _battery_level(self) -> int:
        r, p = self.battery_remaining(), self.params
        if r <= p["BAT_EMERGEN_THR"]:
            return 3
        if r <= p["BAT_CRIT_THR"]:
            return 2
        if r <= p["BAT_LOW_THR"]:
            return 1
        return 0

    # ------------------------------------------------------------------ airframe behaviours
    def _enter_hold(self) -> None: raise NotImplementedError
    def _enter_takeoff(self, alt_rel_m: float, then_mission: bool = False) -> None: raise NotImplementedError
    def _enter_land(self) -> None: raise NotImplementedError
    def _enter_rtl(self) -> None: raise NotImplementedError
    def _disarmed(self) -> None: raise NotImplementedError
    def _apply_offboard(self, sp: OffboardSetpoint) -> str: raise NotImplementedError
    def _activate_nav_item(self, it: MissionItem) -> None: raise NotImplementedError
    def _reposition(self, target: np.ndarray, speed: float | None) -> None: raise NotImplementedError
    def _cruise_speed_default(self) -> float: raise NotImplementedError

    # ------------------------------------------------------------------ mission execution (lock held)
    def _mission_start(self, first: int) -> None:
        self.mission_cur = first
        self._jump_left = {}
        self._set_mode(FlightMode.MISSION)
        self._progress(MissionEvent.STARTED)
        if self.landed:
            it = self.mission[first] if first < len(self.mission) else None
            alt = it.alt_m if it is not None and it.command == M.NAV_TAKEOFF else None
            if alt is None:
                nav = next((i for i in self.mission[first:] if i.command in M.NAV_COMMANDS), None)
                alt = max(self.params["MIS_TAKEOFF_ALT"], (nav.alt_m if nav is not None and nav.frame in M.FRAME_RELATIVE else 0.0))
            self._enter_takeoff(alt, then_mission=True)
            if it is not None and it.command == M.NAV_TAKEOFF:
                self._event("mission_current", first)
            return
        self._run_item(first)

    def _run_item(self, seq: int) -> None:
        """Make ``seq`` current and execute it (DO items run at once and advance)."""
        g, k = self.group, self.k
        for _ in range(len(self.mission) + 8):  # bounded: DO_JUMP chains cannot loop forever here
            if seq >= len(self.mission):
                self._mission_finished()
                return
            it = self.mission[seq]
            self.mission_cur = seq
            g.mission_cur[k] = seq
            self._event("mission_current", seq)
            self.item_phase = ""
            g.clear_watches(k)
            if it.command == M.DO_CHANGE_SPEED:
                self.cruise_override = it.param2 if it.param2 > 0 else None
                self._apply_cruise()
                seq += 1
                continue
            if it.command == M.DO_JUMP:
                left = self._jump_left.get(seq, int(it.param2))
                if left == 0:
                    seq += 1
                    continue
                if left > 0:
                    self._jump_left[seq] = left - 1
                seq = int(it.param1)
                continue
            if it.command in M.IGNORED:
                seq += 1
                continue
            if it.command == M.NAV_RETURN_TO_LAUNCH:
                # the mission ends here: Return takes over (MAVSDK then reads the mission as finished)
                self._report_reached(seq)
                self._progress(MissionEvent.FINISHED)
                self._set_mode(FlightMode.RTL)
                self._enter_rtl()
                return
            if it.command == M.NAV_DELAY:
                self._enter_hold_here()
                g.w_time[k] = self.t + it.param1
                self.item_phase = "delay"
                return
            self._activate_nav_item(it)
            return
        self._say("mission: DO_JUMP loop without a navigation item; holding", 4)
        self._mission_finished()

    def _item_reached(self) -> None:
        """The current navigation item is done: report it and go on to the next."""
        seq = self.mission_cur
        self._report_reached(seq)
        it = self.mission[seq]
        if not it.autocontinue:
            self._enter_hold_here()
            self._say(f"mission paused at item {seq} (autocontinue off)")
            return
        self._run_item(seq + 1)

    def _mission_finished(self) -> None:
        self._progress(MissionEvent.FINISHED)
        self._say("mission finished")
        self.group.clear_watches(self.k)
        if self.armed and not self.landed:
            self._enter_hold_here()

    def _enter_hold_here(self) -> None:
        """Hold where the vehicle is without leaving the current mode."""
        self._enter_hold()

    def _apply_cruise(self) -> None:
        pass

    # ================================================================== AutopilotHandle
    def status(self) -> AutopilotStatus:
        with self._lock:
            g, k = self.group, self.k
            ready, reason = self._ready_to_arm()
            b = g.battery
            if self.crashed:
                sysstat = "emergency"
            elif self.battery_level >= 2:
                sysstat = "critical"
            else:
                sysstat = "active" if self.armed else "standby"
            return AutopilotStatus(
                vehicle_type=self.vehicle_type,
                mode=self.mode,
                armed=self.armed,
                landed=self._landed_state(),
                system_status=sysstat,
                ready_to_arm=ready,
                not_ready_reason=reason,
                battery=Battery(float(b.voltage_v[k]), float(b.current_a[k]), round(self.battery_remaining() * 100, 2),
                                float(b.consumed_mah[k])),
                home=self.home,
                mission_count=len(self.mission),
                mission_current=self.mission_cur,
                time_boot_ms=int(round((self.t - self._boot_t) * 1000)),
                local_origin=self.local_origin,
                mission_state=self.mission_progress.state,
            )

    def _landed_state(self) -> LandedState:
        if self.landed:
            return LandedState.TAKEOFF if self.armed and self.mode is FlightMode.TAKEOFF else LandedState.ON_GROUND
        if self.mode is FlightMode.LAND or self.phase == "land" or self.item_phase == "land":
            return LandedState.LANDING
        if self.mode is FlightMode.TAKEOFF and self.phase == "climb":
            return LandedState.TAKEOFF
        return LandedState.IN_AIR

    # -- parameters
    def param_list(self) -> list[ParamInfo]:
        with self._lock:
            return self.params.list()

    def param_get(self, name_or_index: str | int) -> ParamInfo | None:
        with self._lock:
            return self.params.info(name_or_index)

    def param_set(self, name: str, value: float) -> tuple[bool, ParamInfo | None, str]:
        with self._lock:
            ok, info, reason = self.params.set(name, value)
            if ok and name in ("MPC_XY_CRUISE", "FW_AIRSPD_TRIM"):
                self._apply_cruise()
            return ok, info, reason

    # -- arming
    def _ready_to_arm(self) -> tuple[bool, str]:
        if self.crashed:
            return False, "vehicle crashed"
        if self.direct:
            return False, "under direct actuator control"
        if self.home is None or not bool(self.group.est.valid[self.k]):
            if not self.params["COM_ARM_WO_GPS"]:
                if self.home is None:
                    return False, "no position estimate (home not set)"
                return False, "estimate not converged (EKF: alignment, 3D fix, position, tilt and heading accuracy)"
        if self.battery_remaining() <= self.params["BAT_LOW_THR"]:
            return False, f"battery low ({self.battery_remaining() * 100:.0f} % ≤ BAT_LOW_THR)"
        if self.mode in (FlightMode.RTL, FlightMode.LAND, FlightMode.MANUAL, FlightMode.STABILIZED, FlightMode.ALTCTL):
            return False, f"mode {self.mode.value} is not armable"
        if self.mode is FlightMode.MISSION and not self.mission:
            return False, "no mission"
        if self.mode is FlightMode.MISSION and self.mission_infeasible:
            return False, f"mission not valid: {self.mission_infeasible}"
        if self.in_air:
            return False, "vehicle is in the air (landed-only check)"
        return True, ""

    def arm(self, force: bool = False) -> CommandResult:
        with self._lock:
            if self.armed:
                return ACCEPTED
            if self.crashed:
                return _denied("vehicle crashed")
            if not force:
                ok, reason = self._ready_to_arm()
                if not ok:
                    return _denied(f"Arming denied: {reason}")  # said once, by whoever asked (COMMAND_ACK + STATUSTEXT)
            self.armed = True
            self.group.armed[self.k] = True
            self.group.dirty[self.k] = True
            self._say("armed" + (" (forced)" if force else ""))
            self.group.landed_t[self.k] = 0.0
            self._on_armed()
            return ACCEPTED

    def arm_when_ready(self) -> CommandResult:
        """Arm as soon as the preflight checks pass (the estimate has converged): the scenario's
        autostart, which otherwise would arm before the estimator has aligned."""
        with self._lock:
            if self.armed:
                return ACCEPTED
            ok, _ = self._ready_to_arm()
            if ok and self.home is not None:
                return self.arm()
            self.group.arm_pending[self.k] = True
            return ACCEPTED

    def arm_now_ready(self) -> None:
        """The group saw the estimate converge for a pending arm (sim thread, lock held); a vehicle
        spawned in the air is armed already: its requested mode is engaged."""
        if self.armed:
            if self.group.passive[self.k] and self.mode is not FlightMode.MANUAL:
                self._on_armed()
            return
        result = self.arm()
        if not result.ok:
            self._say(result.reason, 4)

    def _on_armed(self) -> None:
        """Start what the mode asks for: takeoff, the mission, or hold (idle on the ground)."""
        if self.mode is FlightMode.TAKEOFF and self.landed:
            self._enter_takeoff(self._takeoff_alt or self.params["MIS_TAKEOFF_ALT"])
        elif self.mode is FlightMode.MISSION and self.mission and not self.mission_infeasible:
            self._mission_start(self._resume_index())
        elif self.mode is FlightMode.OFFBOARD and self.of_setpoint is not None:
            self._apply_offboard(self.of_setpoint)
        elif self.landed:
            self._idle_on_ground()
        else:
            self._enter_hold()

    def _idle_on_ground(self) -> None:
        raise NotImplementedError

    def disarm(self, force: bool = False) -> CommandResult:
        with self._lock:
            if not self.armed:
                return ACCEPTED
            if self.in_air and not force:
                return _denied("vehicle is in the air (use force to disarm in flight)")
            self._do_disarm("disarmed" + (" (forced)" if force else ""))
            return ACCEPTED

    def _do_disarm(self, text: str) -> None:
        self.armed = False
        self.group.armed[self.k] = False
        self.group.dirty[self.k] = True
        self.group.clear_watches(self.k)
        self.phase = self.item_phase = ""
        self._say(text)
        self._disarmed()

    # -- modes
    def set_mode(self, mode: FlightMode) -> CommandResult:
        with self._lock:
            return self._set_mode_locked(FlightMode(mode))

    def _set_mode_locked(self, mode: FlightMode) -> CommandResult:
        if self.crashed:
            return _denied("vehicle crashed")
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
            return self._takeoff_locked(None)
        if mode is FlightMode.MISSION:
            return self._mission_mode_locked()
        if mode is FlightMode.RTL:
            return self._rtl_locked()
        if mode is FlightMode.LAND:
            return self._land_locked()
        if mode is FlightMode.OFFBOARD:
            if not self._offboard_stream_ok():
                return _denied("no offboard setpoint stream (send setpoints before switching to offboard)")
            reason = self._check_offboard(self.of_setpoint)
            if reason:
                return _denied(reason)
            self.group.clear_watches(self.k)
            self._set_mode(FlightMode.OFFBOARD)
            if self.armed:
                self._apply_offboard(self.of_setpoint)
            self.group.w_of[self.k] = True
            return ACCEPTED
        return CommandResult(Result.UNSUPPORTED, f"mode {mode.value} is not supported")

    def takeoff(self, alt_m: float | None = None) -> CommandResult:
        with self._lock:
            return self._takeoff_locked(alt_m)

    def _takeoff_locked(self, alt_m: float | None) -> CommandResult:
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
        with self._lock:
            return self._land_locked()

    def _land_locked(self) -> CommandResult:
        if self.crashed:
            return _denied("vehicle crashed")
        if not self.armed or self.landed:
            return _denied("vehicle is landed")
        self.group.clear_watches(self.k)
        self._set_mode(FlightMode.LAND)
        self._enter_land()
        return ACCEPTED

    def return_to_launch(self) -> CommandResult:
        with self._lock:
            return self._rtl_locked()

    def _rtl_locked(self) -> CommandResult:
        if self.crashed:
            return _denied("vehicle crashed")
        if self.home is None:
            return _denied("no home position")
        if not self.armed or self.landed:
            return _denied("vehicle is landed")
        self.group.clear_watches(self.k)
        self._set_mode(FlightMode.RTL)
        self._enter_rtl()
        return ACCEPTED

    def hold(self) -> CommandResult:
        with self._lock:
            return self._set_mode_locked(FlightMode.HOLD)

    def mission_start(self, first: int = 0) -> CommandResult:
        with self._lock:
            return self._mission_start_locked(first)

    def _resume_index(self) -> int:
        """Where Mission mode picks the mission up: the current item, or the start of a mission that
        was completed (PX4 restarts a finished mission once the vehicle has been on the ground)."""
        if self.mission_progress.state is MissionState.COMPLETE or self.mission_cur >= len(self.mission):
            return 0
        return self.mission_cur

    def _mission_mode_locked(self) -> CommandResult:
        """A switch to Mission (no start item given): resume the mission where it stands."""
        if self.mission_progress.state is MissionState.COMPLETE and self.armed and self.in_air and not self.crashed:
            # nothing left to fly: PX4 stays in Mission and holds ("Mission finished, loitering")
            self.group.clear_watches(self.k)
            self._set_mode(FlightMode.MISSION)
            self._enter_hold_here()
            return ACCEPTED
        return self._mission_start_locked(self._resume_index())

    def _mission_start_locked(self, first: int) -> CommandResult:
        if self.crashed:
            return _denied("vehicle crashed")
        if not self.mission:
            return _denied("no mission")
        if self.mission_infeasible:
            return _denied(f"No valid mission available: {self.mission_infeasible}")  # PX4's words
        if not 0 <= first < len(self.mission):
            return _denied(f"mission item {first} does not exist (0..{len(self.mission) - 1})")
        self.group.clear_watches(self.k)
        if not self.armed:
            self._set_mode(FlightMode.MISSION)
            self.mission_cur = first
            self.group.mission_cur[self.k] = first
            self._event("mission_current", first)
            return ACCEPTED
        self._mission_start(first)
        return ACCEPTED

    def reposition(self, lat_deg: float, lon_deg: float, alt_amsl_m: float | None,
                   speed_mps: float | None = None) -> CommandResult:
        with self._lock:
            if self.crashed:
                return _denied("vehicle crashed")
            if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and -90 <= lat_deg <= 90 and -180 <= lon_deg <= 180):
                return _denied("invalid position")
            if alt_amsl_m is not None and not math.isfinite(alt_amsl_m):
                alt_amsl_m = None
            if not self.armed or self.landed:
                return _temp("vehicle is landed (take off first)")
            target = self.global_to_ned(lat_deg, lon_deg, alt_amsl_m)
            self.group.clear_watches(self.k)
            self._set_mode(FlightMode.HOLD)
            self._reposition(target, speed_mps if speed_mps and speed_mps > 0 else None)
            return ACCEPTED

    def change_speed(self, speed_mps: float) -> CommandResult:
        with self._lock:
            if not (math.isfinite(speed_mps)):
                return _denied("speed is not finite")
            self.cruise_override = speed_mps if speed_mps > 0 else None
            self._apply_cruise()
            return ACCEPTED

    # -- missions
    def mission_upload(self, items: list[MissionItem]) -> CommandResult:
        """Replace the mission if its items are valid (refused: nothing changes). The item flagged
        ``current`` (QGroundControl and MAVSDK flag the first) becomes current, else item 0.

        A mission PX4's feasibility checks reject is stored, as PX4 stores it, but not flown:
        the result's ``warning`` says why, and starting it is refused with that reason."""
        uploaded = list(items)
        items = [M.nan_params_to_defaults(it) for it in items]
        reason = M.validate_mission(items)
        if reason:
            return _denied(reason)
        with self._lock:
            feasibility = self._feasibility()
            infeasible = M.check_feasibility(items, feasibility) if items and feasibility is not None else ""
            flying_mission = self.mode is FlightMode.MISSION and self.armed and not self.landed
            current = next((it.seq for it in items if it.current), 0)
            self.mission = items
            self.mission_as_uploaded = uploaded
            self.mission_infeasible = infeasible
            self.mission_cur = current
            self.group.mission_cur[self.k] = current
            self._jump_left = {}
            if not self._progress(MissionEvent.UPLOADED if items else MissionEvent.CLEARED):
                self._event("mission_current", current)
            if flying_mission and items and not infeasible:
                self._run_item(current)
            elif flying_mission:
                self.group.clear_watches(self.k)
                self._enter_hold_here()
                if infeasible:
                    self._say("No valid mission available, loitering", 2)  # PX4's words
            return CommandResult(Result.ACCEPTED, warning=infeasible)

    def _feasibility(self) -> M.Feasibility | None:
        """What the feasibility checks need to know about this vehicle now (None before it has a home)."""
        home = self.home or self.planned_home
        if home is None:
            return None
        g, k, p = self.group, self.k, self.params
        home_ne = self.home_ned[:2].copy() if self.home is not None else self.global_to_ned(
            home.lat_deg, home.lon_deg, home.alt_amsl_m)[:2]

        def offset_from_home_m(it: MissionItem) -> tuple[float, float]:
            ned = self.item_ned(it)
            return float(ned[0] - home_ne[0]), float(ned[1] - home_ne[1])

        def distance_from_home_m(it: MissionItem) -> float:
            if it.lat_deg == 0.0 and it.lon_deg == 0.0:  # "here"
                return float(np.hypot(*offset_from_home_m(it)))
            return frames.surface_distance_m(home.lat_deg, home.lon_deg, it.lat_deg, it.lon_deg)

        fixed_wing = self.vehicle_type == "fixed_wing"
        return M.Feasibility(
            fixed_wing=fixed_wing, landed=self.landed, home_alt_amsl_m=home.alt_amsl_m,
            ground_alt_amsl_m=float(g.est.alt_amsl_m[k] - g.est.agl[k]), first_wp_max_m=p["MIS_DIST_1WP"],
            acceptance_radius_m=p["NAV_ACC_RAD"], land_angle_deg=p["FW_LND_ANG"] if fixed_wing else 0.0,
            takeoff_land_req=int(p["MIS_TKO_LAND_REQ"]), offset_from_home_m=offset_from_home_m,
            distance_from_home_m=distance_from_home_m)

    def mission_items(self) -> list[MissionItem]:
        with self._lock:
            return list(self.mission_as_uploaded)

    def mission_clear(self) -> CommandResult:
        with self._lock:
            self.mission = []
            self.mission_as_uploaded = []
            self.mission_infeasible = ""
            self.mission_cur = 0
            self.group.mission_cur[self.k] = 0
            if not self._progress(MissionEvent.CLEARED):
                self._event("mission_current", 0)
            if self.mode is FlightMode.MISSION and self.armed and not self.landed:
                self.group.clear_watches(self.k)
                self._set_mode(FlightMode.HOLD)
                self._enter_hold()
            return ACCEPTED

    def mission_set_current(self, seq: int, reset: bool = False) -> CommandResult:
        with self._lock:
            if seq == -1:
                seq = self.mission_cur  # MAVLink: -1 keeps the current item (to reset only)
            if not 0 <= seq < len(self.mission):
                # MAVLink: FAILED when out of range, including when there is no mission
                last = f" (0..{len(self.mission) - 1})" if self.mission else " (no mission)"
                return CommandResult(Result.FAILED, f"mission item {seq} does not exist{last}")
            if reset:
                self._jump_left = {}
                self._progress(MissionEvent.RESET)
            if self.mode is FlightMode.MISSION and self.armed and not self.landed and not self.mission_infeasible:
                self._progress(MissionEvent.STARTED)  # the mission runs on from seq (a finished one again)
                self._run_item(seq)
            else:
                self.mission_cur = seq
                self.group.mission_cur[self.k] = seq
                self._event("mission_current", seq)
            return ACCEPTED

    # -- offboard
    def _offboard_stream_ok(self) -> bool:
        return (self.of_setpoint is not None and self.of_count >= OFFBOARD_MIN_SETPOINTS
                and self.t - self.of_last_t <= self.params["COM_OF_LOSS_T"])

    def _check_offboard(self, sp: OffboardSetpoint | None) -> str:
        return "" if sp is not None else "no offboard setpoint"

    def offboard_setpoint(self, setpoint: OffboardSetpoint) -> None:
        with self._lock:
            if self.t - self.of_last_t > self.params["COM_OF_LOSS_T"]:
                self.of_count = 0  # the stream had stopped: a new one starts
            self.of_setpoint = setpoint
            self.of_count += 1
            self.of_last_t = self.t
            self.group.of_last_t[self.k] = self.t
            if self.mode is FlightMode.OFFBOARD and self.armed and not self.crashed:
                self._apply_offboard(setpoint)

    # -- events
    def drain_events(self) -> list[Event]:
        if not self.events:  # the usual case, answered without the lock (a length read is atomic)
            return []
        with self._lock:
            out = list(self.events)
            self.events.clear()
            return out

    # -- simulation-only extras (not part of the MAVLink surface)
    def sim_set_battery(self, remaining_pct: float | None) -> None:
        """Fault injection: pin the battery's remaining charge (percent), or ``None`` to release."""
        with self._lock:
            g, k = self.group, self.k
            g.bat_override[k] = math.nan if remaining_pct is None else max(0.0, min(1.0, remaining_pct / 100.0))
            level = self._battery_level()
            if level < self.battery_level:  # recharged: re-arm the lower thresholds
                self.battery_level = level
            self._update_battery_watch()
