"""Multicopter: PX4's position → velocity → acceleration → attitude/thrust cascade, and its modes.

:class:`MulticopterGroup` runs the outer loops for every multicopter of a shard as
numpy arrays (PX4 ``PositionControl``): a P position loop whose velocity setpoint is
limited by the cruise speed (MPC_XY_CRUISE in missions, MPC_XY_VEL_MAX always),
MPC_Z_VEL_MAX_UP/DN (and MPC_TKO_SPEED, MPC_LAND_SPEED); a PID velocity loop giving an
acceleration; the acceleration → thrust vector with MPC_THR_HOVER, tilt-limited to
MPC_TILTMAX_AIR, → roll/pitch setpoints, collective thrust and a yaw-rate setpoint.
The attitude and rate loops and the quad-X mixer run inside JSBSim
(``aircraft/imfly_quad/Systems/imfly_quad_autopilot.xml``).

:class:`MulticopterAutopilot` is the mode logic: Hold, Takeoff, Mission, Return, Land
(with land detection and auto-disarm) and Offboard.
"""

from __future__ import annotations

import math

import numpy as np

from imflysim.autopilot import mission as M
from imflysim.autopilot.group import Group
from imflysim.autopilot.group_kernel import land_detector
from imflysim.autopilot.interface import FlightMode, MissionItem, OffboardSetpoint
from imflysim.autopilot.multicopter_kernel import (
    ATT,
    DESCEND,
    IDLE,
    LAND,
    PARAM_COLUMNS,
    POS,
    RATES,
    SPOOLDOWN,
    TAKEOFF,
    VEL,
    position_control,
)
from imflysim.autopilot.phases import ItemPhase, Phase
from imflysim.autopilot.vehicle import Autopilot

_GAIN_PROPERTIES = (  # (JSBSim property, parameter, scale)
    ("ap/mc/roll-p", "MC_ROLL_P", 1.0),
    ("ap/mc/pitch-p", "MC_PITCH_P", 1.0),
    ("ap/mc/rollrate-p", "MC_ROLLRATE_P", 1.0),
    ("ap/mc/rollrate-i", "MC_ROLLRATE_I", 1.0),
    ("ap/mc/rollrate-d", "MC_ROLLRATE_D", 1.0),
    ("ap/mc/pitchrate-p", "MC_PITCHRATE_P", 1.0),
    ("ap/mc/pitchrate-i", "MC_PITCHRATE_I", 1.0),
    ("ap/mc/pitchrate-d", "MC_PITCHRATE_D", 1.0),
    ("ap/mc/yawrate-p", "MC_YAWRATE_P", 1.0),
    ("ap/mc/yawrate-i", "MC_YAWRATE_I", 1.0),
    ("ap/mc/rollrate-max-radps", "MC_ROLLRATE_MAX", math.pi / 180),
    ("ap/mc/pitchrate-max-radps", "MC_PITCHRATE_MAX", math.pi / 180),
)


_SETPOINT_PROPERTIES = (
    "ap/roll-sp-rad",
    "ap/pitch-sp-rad",
    "ap/yawrate-sp-radps",
    "ap/thrust-sp-norm",
    "ap/mc/i-trigger",
)
"""The inner loops' setpoint properties, in the order of ``MulticopterGroup._setpoints``' rows."""


class MulticopterGroup(Group):
    multicopter = True

    def __init__(self, members, ref, period_s: float = 1 / 30):
        n = len(members)
        self.ctl = np.zeros(n, dtype=np.int8)
        self.pos_sp = np.zeros((n, 3))
        self.vel_cmd = np.zeros((n, 3))
        self.vel_ff = np.zeros((n, 3))
        self.yaw_sp = np.zeros(n)
        self.yaw_auto = np.zeros(n, dtype=bool)
        self.yawrate_cmd = np.full(n, math.nan)
        self.speed_xy = np.full(n, 5.0)
        self.att_cmd = np.zeros((n, 3))
        self.rates_cmd = np.zeros((n, 3))
        self.thrust_cmd = np.zeros(n)
        self.vel_int = np.zeros((n, 3))
        self.prev_vel = np.zeros((n, 3))
        self.param_table = np.zeros((n, len(PARAM_COLUMNS)))
        """The outer loops' parameters, one row per vehicle (columns: ``PARAM_COLUMNS``), as the kernel reads them."""
        self.p = {name: self.param_table[:, j] for j, name in enumerate(PARAM_COLUMNS)}
        """Each parameter's column of :attr:`param_table` (a view: writing a vehicle's entry writes the table)."""
        self._rate_mode_on = False
        """Some vehicle's inner loops were set to fly body rates (``ap/rate-mode``) at the last step."""
        self.last_thrust = np.zeros(n)
        self._setpoints = np.zeros((5, n))
        """The kernel's outputs: roll, pitch, yaw-rate, thrust setpoints and the rate loops' integrator trigger."""
        super().__init__(members, ref, period_s)
        self._setpoint_setters = [f for prop in _SETPOINT_PROPERTIES for f in self.setters(prop)]
        """The setters of :attr:`_setpoints`' rows, row by row (each vehicle's in a row): written in one loop."""

    # -- the command surface: what the mode logic asks the outer loops to fly (vehicle k)
    def fly_to(self, k: int, target: np.ndarray, yaw_auto: bool) -> None:
        """Position control to ``target``; yaw towards the target (``yaw_auto``) or held."""
        self.ctl[k] = POS
        self.pos_sp[k] = target
        self.vel_ff[k] = 0.0
        self.yaw_auto[k] = yaw_auto
        self.yawrate_cmd[k] = math.nan

    def hold_yaw(self, k: int, yaw_rad: float) -> None:
        self.yaw_sp[k] = yaw_rad

    def take_off_to(self, k: int, target: np.ndarray, yaw_rad: float) -> None:
        """Climb at MPC_TKO_SPEED to ``target``, heading held."""
        self.ctl[k] = TAKEOFF
        self.pos_sp[k] = target
        self.vel_ff[k] = 0.0
        self.yaw_auto[k] = False
        self.yaw_sp[k] = yaw_rad
        self.yawrate_cmd[k] = math.nan

    def land_at(self, k: int, target: np.ndarray, yaw_rad: float) -> None:
        """Descend over ``target`` at the landing speeds, heading held."""
        self.ctl[k] = LAND
        self.pos_sp[k] = target
        self.yaw_auto[k] = False
        self.yaw_sp[k] = yaw_rad
        self.yawrate_cmd[k] = math.nan

    def descend(self, k: int, yaw_rad: float) -> None:
        """The position-loss failsafe (PX4's FlightTaskDescend): level, heading held, down at MPC_LAND_SPEED."""
        self.ctl[k] = DESCEND
        self.yaw_auto[k] = False
        self.yaw_sp[k] = yaw_rad
        self.yawrate_cmd[k] = math.nan

    def spool_down(self, k: int, position: np.ndarray) -> None:
        """Armed on the ground: motors at idle."""
        self.ctl[k] = SPOOLDOWN
        self.pos_sp[k] = position

    def idle(self, k: int) -> None:
        """Disarmed: nothing flown."""
        self.ctl[k] = IDLE

    def set_cruise(self, k: int, speed_mps: float) -> None:
        self.speed_xy[k] = speed_mps

    def offboard_yaw(self, k: int, yaw_rad: float | None, yaw_rate_radps: float | None) -> None:
        self.yawrate_cmd[k] = math.nan if yaw_rate_radps is None else yaw_rate_radps
        if yaw_rad is not None:
            self.yaw_sp[k] = yaw_rad
        self.yaw_auto[k] = False

    def fly_rates(self, k: int, rates_radps, thrust: float, yaw_rad: float) -> None:
        self.ctl[k] = RATES
        self.rates_cmd[k] = rates_radps
        self.thrust_cmd[k] = thrust
        self.att_cmd[k, 2] = yaw_rad

    def fly_attitude(self, k: int, roll_pitch_yaw_rad, thrust: float) -> None:
        self.ctl[k] = ATT
        self.att_cmd[k] = roll_pitch_yaw_rad
        self.thrust_cmd[k] = thrust

    def fly_offboard_position(self, k: int, position: np.ndarray, velocity_ff_mps, speed_mps: float) -> None:
        self.ctl[k] = POS
        self.pos_sp[k] = position
        self.vel_ff[k] = velocity_ff_mps if velocity_ff_mps is not None else 0.0
        self.speed_xy[k] = speed_mps

    def fly_velocity(self, k: int, velocity_mps, position: np.ndarray) -> None:
        self.ctl[k] = VEL
        self.vel_cmd[k] = velocity_mps
        self.pos_sp[k] = position

    def detect_landed(self, est, dt):
        # (group_kernel.land_detector: without a horizontal position the horizontal velocity is no evidence either
        # way, as PX4's land detector skips that check when v_xy is not valid: Descend must end on the ground)
        land_detector(dt, self.param_table, self.ctl, est.vel, est.on_ground, est.pos_valid, self.landed_t, self.landed)

    def control(self, est, dt):
        ctl = self.ctl
        roll, pitch, yawrate, collective, trig = self._setpoints
        rates = position_control(
            dt, self.param_table, ctl, self.armed, self.landed, self.home_z, est.pos, est.vel, est.euler, self.pos_sp,
            self.vel_ff, self.vel_cmd, self.speed_xy, self.yaw_auto, self.yawrate_cmd, self.att_cmd, self.thrust_cmd,
            self.yaw_sp, self.vel_int, self.prev_vel, roll, pitch, yawrate, collective, trig,
        )  # fmt: skip
        self.last_thrust = collective.copy()
        if not (rates or self._rate_mode_on):  # the usual case: the five setpoint rows in one pass, in their order
            for f, v in zip(self._setpoint_setters, self._setpoints.ravel().tolist()):
                f(v)
            return
        self.write("ap/roll-sp-rad", roll)
        self.write("ap/pitch-sp-rad", pitch)
        self.write("ap/yawrate-sp-radps", yawrate)
        self.write("ap/thrust-sp-norm", collective)
        # someone flies body rates now, or did last step (its inner loops go back)
        rm = ctl == RATES
        self.write("ap/rate-mode", rm.astype(float))
        self._rate_mode_on = rates
        self.write("ap/rollrate-sp-radps", self.rates_cmd[:, 0], rm)
        self.write("ap/pitchrate-sp-radps", self.rates_cmd[:, 1], rm)
        yr = np.where(rm, self.rates_cmd[:, 2], yawrate)
        self.write("ap/yawrate-sp-radps", yr, rm)
        self.write("ap/mc/i-trigger", trig)

    def write_static(self, k):
        v = self.vehicles[k]
        enable = 0.0 if (self.direct[k] or self.passive[k] or not self.alive[k] or not self.started[k]) else 1.0
        self.write_one("ap/enable", k, enable)
        self.write_one("ap/armed", k, 1.0 if self.armed[k] else 0.0)
        for prop, name, scale in _GAIN_PROPERTIES:
            self.write_one(prop, k, v.params[name] * scale)


class MulticopterAutopilot(Autopilot):
    vehicle_type = "multicopter"

    def __init__(self, group, k, node_id, model):
        self._repo_speed: float | None = None
        """The speed a DO_REPOSITION asked for (None: the cruise speed)."""
        self._rtl_z = 0.0
        """Return's altitude (NED z in the group's frame)."""
        super().__init__(group, k, node_id, model)

    # -- parameters
    def apply_params(self):
        super().apply_params()
        g, k = self.group, self.k
        for name in PARAM_COLUMNS:
            g.p[name][k] = self.params[name]
        g.of_loss[k] = self.params["COM_OF_LOSS_T"]
        self._apply_cruise()

    def _cruise_speed_default(self) -> float:
        return self.params["MPC_XY_CRUISE"]

    def _apply_cruise(self) -> None:
        if self.mode in (FlightMode.MISSION, FlightMode.RTL) or self.phase is Phase.REPOSITION:
            speed = self.cruise_override or self._cruise_speed_default()
        else:
            speed = self.params["MPC_XY_VEL_MAX"]
        if self.phase is Phase.REPOSITION and self._repo_speed:
            speed = self._repo_speed
        self.group.set_cruise(self.k, speed)

    # -- primitives
    def _fly_to(self, target: np.ndarray, yaw_auto: bool = True) -> None:
        self.group.fly_to(self.k, target, yaw_auto)
        self._apply_cruise()

    def _fly_to_holding_yaw(self, target: np.ndarray) -> None:
        """Fly to ``target`` keeping the current heading."""
        self._fly_to(target, yaw_auto=False)
        self.group.hold_yaw(self.k, self.yaw())

    def _enter_hold(self) -> None:
        g, k = self.group, self.k
        self.phase = Phase.HOLD
        if not self.armed:
            return
        if self.landed and g.ctl[k] != TAKEOFF:
            self._idle_on_ground()
            return
        # stop where the vehicle can brake to (PX4 brakes, then holds)
        v = self.vel()
        acc = max(self.params["MPC_ACC_HOR"], 0.5)
        stop = self.pos() + np.array([v[0], v[1], 0.0]) * (np.hypot(v[0], v[1]) / (2 * acc))
        self._fly_to_holding_yaw(stop)

    def _idle_on_ground(self) -> None:
        self.group.spool_down(self.k, self.pos())
        self._arm_auto_disarm()

    def _arm_auto_disarm(self) -> None:
        delay = self.params["COM_DISARM_LAND"]
        if delay >= 0:
            self.group.watch_time(self.k, self.t + delay)
            self.phase = Phase.LANDED

    def _disarmed(self) -> None:
        self.group.idle(self.k)

    def _enter_takeoff(self, alt_rel_m: float, then_mission: bool = False) -> None:
        g, k = self.group, self.k
        target = self.pos().copy()
        target[2] = self.home_ned[2] - alt_rel_m
        g.take_off_to(k, target, self.yaw())
        g.clear_watches(k)
        g.watch_reach(k, target, 1e9, self.params["NAV_MC_ALT_RAD"])
        self.phase = Phase.CLIMB
        self._takeoff_then_mission = then_mission
        self._say(f"takeoff to {alt_rel_m:.1f} m")

    def _enter_land(self) -> None:
        self._land_at(self.pos().copy())

    def _land_at(self, target: np.ndarray) -> None:
        g, k = self.group, self.k
        g.land_at(k, target, self.yaw())
        g.clear_watches(k)
        g.w_landed[k] = True
        self.phase = Phase.LAND

    def _enter_rtl(self) -> None:
        g, k = self.group, self.k
        p = self.params
        ret_z = min(self.pos()[2], self.home_ned[2] - p["RTL_RETURN_ALT"])
        self._rtl_z = ret_z
        g.clear_watches(k)
        dist = math.hypot(*(self.pos()[:2] - self.home_ned[:2]))
        if dist < p["NAV_ACC_RAD"]:
            self._rtl_descend()
            return
        if self.pos()[2] > ret_z + p["NAV_MC_ALT_RAD"]:  # below the return altitude: climb first
            target = self.pos().copy()
            target[2] = ret_z
            self._fly_to_holding_yaw(target)
            g.watch_reach(k, target, 1e9, p["NAV_MC_ALT_RAD"])
            self.phase = Phase.CLIMB
        else:
            self._rtl_return()
        self._say("returning to launch")

    def _rtl_return(self) -> None:
        target = np.array([self.home_ned[0], self.home_ned[1], self._rtl_z])
        self._fly_to(target)
        self.group.watch_reach(self.k, target, self.params["NAV_ACC_RAD"], 1e9)
        self.phase = Phase.RETURN

    def _rtl_descend(self) -> None:
        g, k = self.group, self.k
        p = self.params
        z = self.home_ned[2] - p["RTL_DESCEND_ALT"]
        target = np.array([self.home_ned[0], self.home_ned[1], max(z, self.pos()[2])])
        self._fly_to_holding_yaw(target)
        g.clear_watches(k)
        g.watch_reach(k, target, 1e9, p["NAV_MC_ALT_RAD"])
        self.phase = Phase.DESCEND

    def _reposition(self, target: np.ndarray, speed: float | None) -> None:
        self.phase = Phase.REPOSITION
        self._repo_speed = speed
        self._fly_to(target)

    # -- position loss (the estimator's horizontal position is invalid: GPS lost past EKF2_NOAID_TOUT)
    def _enter_descend(self) -> None:
        self.group.descend(self.k, self.yaw())
        self.phase = Phase.LAND

    # -- wake: what fired?
    def on_wake(self) -> None:
        g, k, t = self.group, self.k, self.t
        if self.phase is Phase.LANDED and t >= g.w_time[k]:
            g.stop_timer(k)
            if self.armed and self.landed:
                self._do_disarm("landed: auto-disarm")
            return
        if self.mode is FlightMode.DESCEND:  # nothing to reach; the touchdown ends the failsafe (on_position_regained)
            return
        if g.w_landed[k] and self.landed:
            g.clear_watches(k)
            self._say("landing detected")
            self._idle_on_ground()
            self.missions.landed_on_land_item()
            return
        if self.phase is Phase.CLIMB and (self.mode is FlightMode.TAKEOFF or self._takeoff_then_mission):
            if g.w_reach[k] and self._reached(k):
                g.clear_watches(k)
                if self.mode is FlightMode.MISSION:
                    self._takeoff_then_mission = False
                    it = self.missions.current_item()
                    if it is not None and it.command == M.NAV_TAKEOFF:
                        self.missions.item_reached()
                    else:
                        self.missions.run_item(self.missions.current)
                else:
                    self._say("takeoff complete")
                    self._set_mode(FlightMode.HOLD)
                    self._enter_hold()
                return
        if self.mode is FlightMode.RTL:
            self._rtl_wake()
            return
        if self.mode is FlightMode.MISSION:
            self._mission_wake()
            return
        if self.phase is Phase.REPOSITION and g.w_reach[k] and self._reached(k):
            g.clear_watches(k)

    def _reached(self, k) -> bool:
        g = self.group
        d = g.est.pos[k] - g.tgt[k]
        return math.hypot(d[0], d[1]) <= g.acc_xy[k] and abs(d[2]) <= g.acc_z[k]

    def _rtl_wake(self) -> None:
        g, k, t = self.group, self.k, self.t
        if self.phase is Phase.CLIMB and self._reached(k):
            self._rtl_return()
        elif self.phase is Phase.RETURN and self._reached(k):
            self._rtl_descend()
        elif self.phase is Phase.DESCEND and self._reached(k):
            g.clear_watches(k)
            delay = self.params["RTL_LAND_DELAY"]
            if delay < 0:
                self.phase = Phase.LOITER
                return
            self.phase = Phase.WAIT
            g.watch_time(k, t + delay)
            if delay == 0:
                self._rtl_land()
        elif self.phase is Phase.WAIT and t >= g.w_time[k]:
            self._rtl_land()

    def _rtl_land(self) -> None:
        self._land_at(np.array([self.home_ned[0], self.home_ned[1], self.pos()[2]]))

    # -- missions
    def _activate_nav_item(self, it: MissionItem) -> None:
        g, k = self.group, self.k
        p = self.params
        target = self.item_ned(it)
        if it.command == M.NAV_TAKEOFF:
            if self.landed:
                self._enter_takeoff(self.home_ned[2] - target[2], then_mission=True)
                return
            target[:2] = self.pos()[:2]  # in the air: climb where we are
            self._fly_to_holding_yaw(target)
            g.watch_reach(k, target, 1e9, p["NAV_MC_ALT_RAD"])
            self.item_phase = ItemPhase.GO
            return
        if it.command == M.NAV_LAND:
            if it.lat_deg == 0 and it.lon_deg == 0:
                self._land_at(self.pos().copy())
                self.item_phase = ItemPhase.LAND
                return
            target[2] = self.pos()[2]  # fly there at the current altitude, then land
            self._fly_to(target)
            g.watch_reach(k, target, p["NAV_ACC_RAD"], 1e9)
            self.item_phase = ItemPhase.APPROACH
            return
        self._fly_to(target)
        acc = it.param2 if it.command == M.NAV_WAYPOINT and it.param2 > 0 else p["NAV_ACC_RAD"]
        g.watch_reach(k, target, acc, p["NAV_MC_ALT_RAD"])
        self.item_phase = ItemPhase.GO

    def _mission_wake(self) -> None:
        g, k, t = self.group, self.k, self.t
        it = self.missions.current_item()
        if self.missions.done or it is None:
            return
        if self.item_phase is ItemPhase.DELAY and t >= g.w_time[k]:
            g.stop_timer(k)
            self.missions.item_reached()
            return
        if self.item_phase is ItemPhase.GO and g.w_reach[k] and self._reached(k):
            g.w_reach[k] = False
            g.pos_sp[k] = g.tgt[k]
            hold = 0.0
            if it.command in (M.NAV_WAYPOINT, M.NAV_LOITER_TIME):
                hold = it.param1
            elif it.command == M.NAV_LOITER_TURNS:
                hold = 0.0  # multicopters do not orbit a loiter-turns item (PX4 holds, then goes on)
            if it.command == M.NAV_LOITER_UNLIM:
                self.item_phase = ItemPhase.LOITER
                self.missions.report_reached(self.missions.current)
                return
            if hold > 0:
                self.item_phase = ItemPhase.HOLD
                g.watch_time(k, t + hold)
                return
            self.missions.item_reached()
            return
        if self.item_phase is ItemPhase.HOLD and t >= g.w_time[k]:
            g.stop_timer(k)
            self.missions.item_reached()
            return
        if self.item_phase is ItemPhase.APPROACH and g.w_reach[k] and self._reached(k):
            self._land_at(g.tgt[k].copy())
            self.item_phase = ItemPhase.LAND

    # -- offboard
    def _check_offboard(self, sp: OffboardSetpoint | None) -> str:
        if sp is None:
            return "no offboard setpoint"
        if sp.guidance is not None:
            return "a multicopter takes no fixed-wing guidance (send a position, velocity or attitude)"
        if (
            sp.position_ned_m is None
            and sp.velocity_ned_mps is None
            and sp.global_position is None
            and sp.attitude_wxyz is None
            and sp.body_rates_radps is None
        ):
            return "offboard setpoint has no position, velocity, attitude or rates"
        return ""

    def _apply_offboard(self, sp: OffboardSetpoint) -> str:
        g, k = self.group, self.k
        self.phase = Phase.OFFBOARD
        g.offboard_yaw(k, sp.yaw_rad, sp.yaw_rate_radps)
        if sp.body_rates_radps is not None and sp.thrust is not None:
            g.fly_rates(k, sp.body_rates_radps, sp.thrust, self.yaw())
            return ""
        if sp.attitude_wxyz is not None:
            w, x, y, z = sp.attitude_wxyz
            roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
            pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            g.fly_attitude(k, (roll, pitch, yaw), self.params["MPC_THR_HOVER"] if sp.thrust is None else sp.thrust)
            return ""
        pos = None
        if sp.position_ned_m is not None:
            pos = self.local_to_group(sp.position_ned_m)
        elif sp.global_position is not None:
            pos = self.global_to_ned(*sp.global_position)
        if pos is not None:
            g.fly_offboard_position(k, pos, sp.velocity_ned_mps, self.params["MPC_XY_VEL_MAX"])
            return ""
        if sp.velocity_ned_mps is not None:
            g.fly_velocity(k, sp.velocity_ned_mps, self.pos())
            return ""
        return "empty setpoint"


MulticopterGroup.vehicle_class = MulticopterAutopilot
