"""The mission executor: one vehicle's stored mission, its current item and how it runs.

:class:`MissionExecutor` holds the mission as uploaded (what a download gives back) and
as flown (NaN parameters replaced by their defaults), the current item, why PX4's
feasibility checks will not fly it (decided at upload), the DO_JUMP counters and the
mission state machine (:class:`~imflysim.autopilot.mission_state.MissionProgress`,
whose changes are reported at once as MISSION_CURRENT). It steps through the items:
DO items run at once (DO_CHANGE_SPEED, DO_JUMP, the ignored payload commands), a
NAV_RETURN_TO_LAUNCH hands over to Return (the mission is then finished), NAV_DELAY
waits in place, and every navigation item goes to the airframe
(``Autopilot._activate_nav_item``), which reports it reached through :meth:`item_reached`.

The executor flies nothing itself: it calls its vehicle's behaviours (hold, take-off,
Return) and mode switches, and writes the mission's status (count, current item,
state) through the group's command surface (``Group.set_mission_status``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from imflysim import frames
from imflysim.autopilot import mission as M
from imflysim.autopilot.interface import CommandResult, FlightMode, MissionItem, MissionState, Result
from imflysim.autopilot.mission_state import MissionEvent, MissionProgress
from imflysim.autopilot.phases import ItemPhase

if TYPE_CHECKING:
    from imflysim.autopilot.vehicle import Autopilot

ACCEPTED = CommandResult(Result.ACCEPTED)


def _denied(reason: str) -> CommandResult:
    return CommandResult(Result.DENIED, reason)


class MissionExecutor:
    """One vehicle's mission (see module docstring)."""

    def __init__(self, vehicle: Autopilot):
        self.vehicle = vehicle
        self.items: list[MissionItem] = []
        """The mission as flown (NaN parameters replaced by their defaults)."""
        self.as_uploaded: list[MissionItem] = []
        """The items as they came (NaN params kept, as PX4 keeps them): what a download gives back."""
        self.current = 0
        """The current item's sequence number."""
        self.infeasible = ""
        """Why PX4's feasibility checks will not fly the stored mission ("": they will); decided at upload."""
        self.progress = MissionProgress()
        """Where the mission stands (MISSION_CURRENT's mission_state); changed only through :meth:`on`."""
        self._jump_left: dict[int, int] = {}

    # ------------------------------------------------------------------ state
    @property
    def done(self) -> bool:
        return self.progress.state is MissionState.COMPLETE

    @property
    def state(self) -> MissionState:
        return self.progress.state

    def current_item(self) -> MissionItem | None:
        return self.items[self.current] if self.current < len(self.items) else None

    def on(self, event: MissionEvent) -> bool:
        """Move the mission state machine; a change is reported at once (MISSION_CURRENT). True if it changed."""
        if self.progress.on(event):
            self._publish()
            self.vehicle._event("mission_current", self.current)
            return True
        return False

    def _publish(self) -> None:
        v = self.vehicle
        v.group.set_mission_status(
            v.k,
            count=len(self.items),
            current=self.current,
            state=self.progress.state,
            infeasible=bool(self.infeasible),
        )

    def _set_current(self, seq: int) -> None:
        """Make ``seq`` the current item (reported: MISSION_CURRENT)."""
        self.current = seq
        self._publish()
        self.vehicle._event("mission_current", seq)

    def report_reached(self, seq: int) -> None:
        """Mission item ``seq`` is done: MISSION_ITEM_REACHED, and the mission is under way."""
        self.vehicle._event("mission_item_reached", seq)
        self.on(MissionEvent.ITEM_REACHED)

    def landed_on_land_item(self) -> None:
        """Touchdown while the mission's current item is a land item: that item and the mission are done."""
        it = self.current_item()
        if self.vehicle.mode is FlightMode.MISSION and it is not None and it.command == M.NAV_LAND:
            self.report_reached(self.current)
            self.on(MissionEvent.FINISHED)

    def resume_index(self) -> int:
        """Where Mission mode picks the mission up: the current item, or the start of a mission that
        was completed (PX4 restarts a finished mission once the vehicle has been on the ground)."""
        if self.progress.state is MissionState.COMPLETE or self.current >= len(self.items):
            return 0
        return self.current

    # ------------------------------------------------------------------ execution
    def start(self, first: int) -> None:
        """Run the mission from item ``first`` (armed): take off first when on the ground."""
        v = self.vehicle
        self.current = first
        self._publish()
        self._jump_left = {}
        v._set_mode(FlightMode.MISSION)
        self.on(MissionEvent.STARTED)
        if v.landed:
            it = self.items[first] if first < len(self.items) else None
            alt = it.alt_m if it is not None and it.command == M.NAV_TAKEOFF else None
            if alt is None:
                nav = next((i for i in self.items[first:] if i.command in M.NAV_COMMANDS), None)
                alt = max(
                    v.params["MIS_TAKEOFF_ALT"],
                    (nav.alt_m if nav is not None and nav.frame in M.FRAME_RELATIVE else 0.0),
                )
            v._enter_takeoff(alt, then_mission=True)
            if it is not None and it.command == M.NAV_TAKEOFF:
                v._event("mission_current", first)
            return
        self.run_item(first)

    def run_item(self, seq: int) -> None:
        """Make ``seq`` current and execute it (DO items run at once and advance)."""
        v = self.vehicle
        g, k = v.group, v.k
        for _ in range(len(self.items) + 8):  # bounded: DO_JUMP chains cannot loop forever here
            if seq >= len(self.items):
                self.finished()
                return
            it = self.items[seq]
            self._set_current(seq)
            v.item_phase = ItemPhase.NONE
            g.clear_watches(k)
            if it.command == M.DO_CHANGE_SPEED:
                v.cruise_override = it.param2 if it.param2 > 0 else None
                v._apply_cruise()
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
                self.report_reached(seq)
                self.on(MissionEvent.FINISHED)
                v._set_mode(FlightMode.RTL)
                v._enter_rtl()
                return
            if it.command == M.NAV_DELAY:
                v._enter_hold_here()
                g.watch_time(k, v.t + it.param1)
                v.item_phase = ItemPhase.DELAY
                return
            v._activate_nav_item(it)
            return
        v._say("mission: DO_JUMP loop without a navigation item; holding", 4)
        self.finished()

    def item_reached(self) -> None:
        """The current navigation item is done: report it and go on to the next."""
        v = self.vehicle
        seq = self.current
        self.report_reached(seq)
        if not self.items[seq].autocontinue:
            v._enter_hold_here()
            v._say(f"mission paused at item {seq} (autocontinue off)")
            return
        self.run_item(seq + 1)

    def finished(self) -> None:
        v = self.vehicle
        self.on(MissionEvent.FINISHED)
        v._say("mission finished")
        v.group.clear_watches(v.k)
        if v.armed and not v.landed:
            v._enter_hold_here()

    # ------------------------------------------------------------------ commands
    def upload(self, items: list[MissionItem]) -> CommandResult:
        """Replace the mission if its items are valid (refused: nothing changes). The item flagged
        ``current`` (QGroundControl and MAVSDK flag the first) becomes current, else item 0.

        A mission PX4's feasibility checks reject is stored, as PX4 stores it, but not flown:
        the result's ``warning`` says why, and starting it is refused with that reason."""
        v = self.vehicle
        uploaded = list(items)
        items = [M.nan_params_to_defaults(it) for it in items]
        reason = M.validate_mission(items)
        if reason:
            return _denied(reason)
        feasibility = self._feasibility()
        infeasible = M.check_feasibility(items, feasibility) if items and feasibility is not None else ""
        flying_mission = v.mode is FlightMode.MISSION and v.armed and not v.landed
        current = next((it.seq for it in items if it.current), 0)
        self.items = items
        self.as_uploaded = uploaded
        self.infeasible = infeasible
        self.current = current
        self._publish()
        v.group.bump_mission_version(v.k)
        self._jump_left = {}
        if not self.on(MissionEvent.UPLOADED if items else MissionEvent.CLEARED):
            v._event("mission_current", current)
        if flying_mission and items and not infeasible:
            self.run_item(current)
        elif flying_mission:
            v.group.clear_watches(v.k)
            v._enter_hold_here()
            if infeasible:
                v._say("No valid mission available, loitering", 2)  # PX4's words
        return CommandResult(Result.ACCEPTED, warning=infeasible)

    def _feasibility(self) -> M.Feasibility | None:
        """What the feasibility checks need to know about this vehicle now (None before it has a home)."""
        v = self.vehicle
        if v.home is None:
            return None
        g, k, p = v.group, v.k, v.params
        home_ne = v.home_ned[:2].copy()

        def offset_from_home_m(it: MissionItem) -> tuple[float, float]:
            ned = v.item_ned(it)
            return float(ned[0] - home_ne[0]), float(ned[1] - home_ne[1])

        home = v.home

        def distance_from_home_m(it: MissionItem) -> float:
            if it.lat_deg == 0.0 and it.lon_deg == 0.0:  # "here"
                return float(np.hypot(*offset_from_home_m(it)))
            return frames.surface_distance_m(home.lat_deg, home.lon_deg, it.lat_deg, it.lon_deg)

        fixed_wing = v.vehicle_type == "fixed_wing"
        return M.Feasibility(
            fixed_wing=fixed_wing,
            landed=v.landed,
            home_alt_amsl_m=home.alt_amsl_m,
            ground_alt_amsl_m=float(g.est.alt_amsl_m[k] - g.est.agl[k]),
            first_wp_max_m=p["MIS_DIST_1WP"],
            acceptance_radius_m=p["NAV_ACC_RAD"],
            land_angle_deg=p["FW_LND_ANG"] if fixed_wing else 0.0,
            takeoff_land_req=int(p["MIS_TKO_LAND_REQ"]),
            offset_from_home_m=offset_from_home_m,
            distance_from_home_m=distance_from_home_m,
        )

    def clear(self) -> CommandResult:
        v = self.vehicle
        self.items = []
        self.as_uploaded = []
        self.infeasible = ""
        self.current = 0
        self._publish()
        v.group.bump_mission_version(v.k)
        if not self.on(MissionEvent.CLEARED):
            v._event("mission_current", 0)
        if v.mode is FlightMode.MISSION and v.armed and not v.landed:
            v.group.clear_watches(v.k)
            v._set_mode(FlightMode.HOLD)
            v._enter_hold()
        return ACCEPTED

    def set_current(self, seq: int, reset: bool = False) -> CommandResult:
        """Make item ``seq`` current (-1: keep it); ``reset`` also restores DO_JUMP counts and lets a
        completed mission run again (DO_SET_MISSION_CURRENT param2)."""
        v = self.vehicle
        if seq == -1:
            seq = self.current  # MAVLink: -1 keeps the current item (to reset only)
        if not 0 <= seq < len(self.items):
            # MAVLink: FAILED when out of range, including when there is no mission
            last = f" (0..{len(self.items) - 1})" if self.items else " (no mission)"
            return CommandResult(Result.FAILED, f"mission item {seq} does not exist{last}")
        if reset:
            self._jump_left = {}
            self.on(MissionEvent.RESET)
        if v.mode is FlightMode.MISSION and v.armed and not v.landed and not self.infeasible:
            self.on(MissionEvent.STARTED)  # the mission runs on from seq (a finished one again)
            self.run_item(seq)
        else:
            self._set_current(seq)
        return ACCEPTED

    def start_command(self, first: int) -> CommandResult:
        """MISSION_START (or a switch to Mission): fly from ``first``; disarmed, make it current."""
        v = self.vehicle
        if v.crashed:
            return _denied("vehicle crashed")
        if not self.items:
            return _denied("no mission")
        if self.infeasible:
            return _denied(f"No valid mission available: {self.infeasible}")  # PX4's words
        if not 0 <= first < len(self.items):
            return _denied(f"mission item {first} does not exist (0..{len(self.items) - 1})")
        v.group.clear_watches(v.k)
        if not v.armed:
            v._set_mode(FlightMode.MISSION)
            self._set_current(first)
            return ACCEPTED
        self.start(first)
        return ACCEPTED

    def mode_command(self) -> CommandResult:
        """A switch to Mission (no start item given): resume the mission where it stands."""
        v = self.vehicle
        if self.progress.state is MissionState.COMPLETE and v.armed and v.in_air and not v.crashed:
            # nothing left to fly: PX4 stays in Mission and holds ("Mission finished, loitering")
            v.group.clear_watches(v.k)
            v._set_mode(FlightMode.MISSION)
            v._enter_hold_here()
            return ACCEPTED
        return self.start_command(self.resume_index())
