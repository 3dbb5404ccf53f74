"""A group: the autopilots of one airframe class in one shard, flown as arrays.

Once per outer step (the shard's sample period) the group

1. estimates every vehicle's state (one :class:`~imflysim.autopilot.estimator.Estimator` call on
   the group's sensor inputs); a vehicle starts (home, local origin) once its estimator has
   aligned, arms when asked to arm once the estimate has converged (``arm_when_ready``), and
   gets the position-loss failsafe while its horizontal position is invalid;
2. updates the batteries and the land detector, vectorised;
3. evaluates every vehicle's *watches* at once — target reached (horizontal and
   vertical acceptance), timer, altitude above/below a level, airspeed above a level,
   landed, touchdown, loiter turns, offboard setpoint timeout, battery threshold — and
   wakes only the vehicles whose watch fired (their mode logic is plain Python);
4. runs the airframe's outer-loop control law over all vehicles (subclass);
5. writes the inner-loop setpoints into each vehicle's JSBSim properties.

Per-vehicle Python per step is the property writes and nothing else, so the outer
loops cost little next to JSBSim (see docs/autopilot.md for the measured numbers).
"""

from __future__ import annotations

import math

import numpy as np

from imflysim.autopilot.arming import PARAMS as ARM_PARAMS
from imflysim.autopilot.battery import BatteryBank, default_power_max_w
from imflysim.autopilot.estimator import EkfEstimator, Estimate, EstimatorKind, SensorInputs, TruthEstimator
from imflysim.autopilot.group_kernel import quiet, watch_step
from imflysim.autopilot.interface import MODE_CODES, Event, FlightMode, Home, LocalOrigin, MissionState
from imflysim.autopilot.mission_state import MISSION_STATE_CODES
from imflysim.autopilot.phases import ITEM_PHASE_CODES, PHASE_CODES, ItemPhase, Phase
from imflysim.autopilot.status import VEHICLE_TYPES
from imflysim.frames import LocalFrame
from imflysim.physics.fdm import FIELD_INDEX as _F


class Member:
    """What the group needs to know about one vehicle (plain data from the shard)."""

    def __init__(
        self,
        row: int,
        node_id: str,
        model,
        fdm,
        airborne: bool,
        estimator: EstimatorKind = EstimatorKind.TRUTH,
        gps_delay_s: float = 0.0,
    ):
        self.row, self.node_id, self.model, self.fdm, self.airborne = row, node_id, model, fdm, airborne
        self.estimator = EstimatorKind(estimator)
        """``ekf`` needs the node's sensors (the shard only says so when it has them)."""
        self.gps_delay_s = gps_delay_s


class Group:
    vehicle_class: type = object
    multicopter = False

    def __init__(self, members: list[Member], ref: tuple[float, float, float], period_s: float = 1 / 30):
        n = len(members)
        self.n = n
        self.members = members
        self.rows = np.array([m.row for m in members], dtype=np.intp)
        self._row_runs = _runs(self.rows.tolist())
        self.ref = ref
        self.frame = LocalFrame(*ref)
        """The group's local frame: every position the controllers see (``est.pos``, targets)."""
        use_truth = [m.estimator is EstimatorKind.TRUTH for m in members]
        if all(use_truth):
            self.estimator = TruthEstimator(self.frame)
        else:
            self.estimator = EkfEstimator(
                self.frame, [m.gps_delay_s for m in members], period_s, use_truth, wind=not self.multicopter
            )
        self.t = 0.0
        self.started = np.zeros(n, dtype=bool)
        """Vehicles whose estimate has aligned: home and local origin are set (``Autopilot.start``)."""
        self.arm_pending = np.zeros(n, dtype=bool)
        """Asked to arm as soon as the preflight checks pass (scenario autostart)."""
        self.terrain = None
        """The terrain map (``physics.terrain.Heightmap`` in this group's frame), ``None``: flat (set by the fleet)."""
        self.nav_lost = np.zeros(n, dtype=bool)
        """In the position-loss failsafe (horizontal position invalid while flying)."""
        self.est: Estimate | None = None
        self.armed = np.zeros(n, dtype=bool)
        self.landed = np.array([not m.airborne for m in members], dtype=bool)
        self.landed_t = np.zeros(n)
        self.mode_code = np.zeros(n, dtype=np.int8)
        self.mission_cur = np.zeros(n, dtype=np.int32)
        self.dirty = np.ones(n, dtype=bool)
        """Vehicles whose static outputs (enable, armed, gains) are to be written to JSBSim at the next step."""
        self.any_dirty = True
        """Whether some row of :attr:`dirty` is set (set with it, cleared with it: no ``dirty.any()`` a step)."""
        self.alive = np.ones(n, dtype=bool)
        self.direct = np.zeros(n, dtype=bool)
        self.passive = np.zeros(n, dtype=bool)
        """Armed in Manual with the trim held (airborne start): inner loops pass through."""
        # watches
        self.w_reach = np.zeros(n, dtype=bool)
        self.tgt = np.zeros((n, 3))
        self.acc_xy = np.full(n, 10.0)
        self.acc_z = np.full(n, 1.0)
        self.w_time = np.full(n, math.inf)
        self.w_alt_above = np.full(n, math.nan)  # height above home, m
        self.w_agl_below = np.full(n, math.nan)
        self.w_speed_above = np.full(n, math.nan)
        self.w_landed = np.zeros(n, dtype=bool)
        self.w_ground = np.zeros(n, dtype=bool)
        self.w_turns = np.full(n, math.nan)  # radians of loiter to fly
        self.turn_acc = np.zeros(n)
        self.turn_center = np.zeros((n, 2))
        self._turn_prev = np.zeros(n)
        self.w_of = np.zeros(n, dtype=bool)
        self.of_last_t = np.full(n, -math.inf)
        self.of_loss = np.full(n, 1.0)
        self.dl_heard = np.zeros(n, dtype=bool)
        """A ground station's HEARTBEAT has reached the vehicle (the data-link-loss failsafe is armed)."""
        self.any_gcs_heard = False
        """``dl_heard.any()``: some vehicle of the group has heard a ground station."""
        self.dl_last_t = np.full(n, -math.inf)
        self.dl_loss = np.full(n, 10.0)
        """COM_DL_LOSS_T per vehicle."""
        self.dl_lost = np.zeros(n, dtype=bool)
        """The data link is lost (no GCS heartbeat for COM_DL_LOSS_T) and not yet regained."""
        self.dl_check_t = np.full(n, math.inf)
        """When the vehicle's data-link-loss failsafe looks again (its delay ends, or its mode changed while lost)."""
        self.w_battery = np.zeros(n, dtype=bool)
        self.battery = BatteryBank(
            n,
            self.multicopter,
            np.array([m.model.electric_power_max_w or default_power_max_w(self.multicopter) for m in members]),
        )
        self.bat_override = np.full(n, math.nan)
        self.bat_next = np.full(n, -math.inf)
        self.bat_eff = np.ones(n)
        self.home_z = np.zeros(n)
        # the status the snapshot carries (``status.AutopilotTable``), written through the command surface below
        self.phase_code = np.zeros(n, dtype=np.int8)
        self.item_phase_code = np.zeros(n, dtype=np.int8)
        self.home_set = np.zeros(n, dtype=bool)
        self.home_geo = np.full((n, 3), math.nan)
        """Home: lat_deg, lon_deg, alt_amsl_m (NaN: none yet)."""
        self.origin_geo = np.full((n, 4), math.nan)
        """The node's local frame: lat_deg, lon_deg, alt_m and the simulated time it was set (NaN: none yet)."""
        self.boot_t = np.zeros(n)
        self.battery_level = np.zeros(n, dtype=np.int8)
        self.mission_count = np.zeros(n, dtype=np.int32)
        self.mission_state = np.zeros(n, dtype=np.int8)
        self.mission_infeasible = np.zeros(n, dtype=bool)
        self.mission_version = np.zeros(n, dtype=np.int32)
        """Bumped on every upload and clear: a reader of the mission items knows to read them again."""
        self.arm_params = {name: np.zeros(n) for name in ARM_PARAMS}
        self.status_version = 0
        """Bumped by every write to a status column that does not change each step (all of them go
        through the command surface below): the fleet copies those columns only when it moved."""
        self._infeasible: set[int] = set()
        self.events: list[tuple[int, Event]] = []
        """(vehicle, event) since the fleet last drained them (each snapshot)."""
        self.vehicles = [self.vehicle_class(self, k, m.node_id, m.model.name) for k, m in enumerate(members)]
        self._param_count = np.array([len(v.params.defs) for v in self.vehicles], dtype=np.int32)
        self._vehicle_type = np.full(n, VEHICLE_TYPES.index(self.vehicles[0].vehicle_type) if n else 0, dtype=np.int8)
        self._setters: dict[str, list] = {}
        self._wake = np.zeros(n, dtype=bool)
        self.no_estimate = np.zeros(n, dtype=bool)
        """The ``estimate_valid`` column before the first estimate (never written)."""
        """The vehicles whose watch fired this step (written by :meth:`_watches`)."""

    # -- JSBSim property access (sim thread only)
    def setters(self, prop: str) -> list:
        """One bound setter per vehicle for ``prop`` (an ``ap/...`` inner-loop property)."""
        s = self._setters.get(prop)
        if s is None:
            s = []
            for m in self.members:
                pm = m.fdm.fdm.get_property_manager()
                s.append(pm.get_node(prop, True).set_double_value)
            self._setters[prop] = s
        return s

    def write(self, prop: str, values: np.ndarray, mask: np.ndarray | None = None) -> None:
        setters = self.setters(prop)
        if mask is None:
            for f, v in zip(setters, values.tolist()):
                f(v)
        else:
            vals = values.tolist()
            for k in np.nonzero(mask)[0].tolist():
                setters[k](vals[k])

    def write_one(self, prop: str, k: int, value: float) -> None:
        self.setters(prop)[k](float(value))

    # -- the command surface: what a vehicle's mode logic changes besides its airframe's setpoints
    def set_mode(self, k: int, mode: FlightMode) -> None:
        code = MODE_CODES[mode]
        if self.mode_code[k] != code:  # (the version moves only with a change: the fleet copies on a move)
            self.mode_code[k] = code
            self.status_version += 1

    def set_phases(self, k: int, phase: Phase, item_phase: ItemPhase) -> None:
        code, item_code = PHASE_CODES[phase], ITEM_PHASE_CODES[item_phase]
        if self.phase_code[k] != code or self.item_phase_code[k] != item_code:  # (an Offboard setpoint a period
            self.phase_code[k] = code  # sets the phase it is in: no copy of the steady columns for it)
            self.item_phase_code[k] = item_code
            self.status_version += 1

    def set_armed(self, k: int, armed: bool) -> None:
        self.armed[k] = armed
        self.dirty[k] = self.any_dirty = True
        self.status_version += 1

    def set_passive(self, k: int, passive: bool) -> None:
        """Manual with the start trim held (inner loops pass through) or not."""
        self.passive[k] = passive
        self.dirty[k] = self.any_dirty = True

    def set_home(self, k: int, home: Home, home_ned: np.ndarray) -> None:
        self.home_set[k] = True
        self.home_geo[k] = (home.lat_deg, home.lon_deg, home.alt_amsl_m)
        self.home_z[k] = home_ned[2]
        self.status_version += 1

    def set_local_origin(self, k: int, origin: LocalOrigin) -> None:
        f = origin.frame
        self.origin_geo[k] = (f.lat_deg, f.lon_deg, f.alt_m, origin.time_s)
        self.status_version += 1

    def set_boot_time(self, k: int, time_s: float) -> None:
        self.boot_t[k] = time_s
        self.status_version += 1

    def set_arm_param(self, k: int, name: str, value: float) -> None:
        self.arm_params[name][k] = value
        self.status_version += 1

    def set_mission_status(self, k: int, count: int, current: int, state: MissionState, infeasible: bool) -> None:
        self.mission_count[k] = count
        self.mission_cur[k] = current
        self.mission_state[k] = MISSION_STATE_CODES[state]
        self.mission_infeasible[k] = infeasible
        if infeasible:
            self._infeasible.add(k)
        else:
            self._infeasible.discard(k)
        self.status_version += 1

    def bump_mission_version(self, k: int) -> None:
        self.mission_version[k] += 1
        self.status_version += 1

    def watch_battery(self, k: int, next_threshold: float, level: int) -> None:
        """Wake vehicle ``k`` when its remaining charge falls to ``next_threshold`` (it is at ``level`` now)."""
        self.bat_next[k] = next_threshold
        self.w_battery[k] = True
        self.battery_level[k] = level
        self.status_version += 1

    def battery_remaining(self) -> np.ndarray:
        """Every vehicle's remaining charge (0..1), a fault injection's pinned value where there is one."""
        return np.where(np.isnan(self.bat_override), self.battery.remaining, self.bat_override)

    # -- watches
    def clear_watches(self, k: int) -> None:
        self.w_reach[k] = False
        self.w_time[k] = math.inf
        self.w_alt_above[k] = math.nan
        self.w_agl_below[k] = math.nan
        self.w_speed_above[k] = math.nan
        self.w_landed[k] = False
        self.w_ground[k] = False
        self.w_turns[k] = math.nan
        self.w_of[k] = False

    def watch_time(self, k: int, wake_t_s: float) -> None:
        """Wake vehicle ``k`` at simulated time ``wake_t_s`` (one timer per vehicle: this replaces it)."""
        self.w_time[k] = wake_t_s

    def stop_timer(self, k: int) -> None:
        self.w_time[k] = math.inf

    def watch_offboard(self, k: int) -> None:
        """Wake vehicle ``k`` when its offboard setpoints stop for longer than COM_OF_LOSS_T."""
        self.w_of[k] = True

    def offboard_heard(self, k: int, t_s: float) -> None:
        """Vehicle ``k`` received an offboard setpoint at ``t_s`` (the loss watch counts from here)."""
        self.of_last_t[k] = t_s

    def gcs_heard(self, k: int, t_s: float) -> None:
        """Vehicle ``k`` heard a ground station's HEARTBEAT at ``t_s`` (the data-link loss counts from here)."""
        self.dl_heard[k] = True
        self.any_gcs_heard = True
        self.dl_last_t[k] = t_s

    def reset_landed_timer(self, k: int) -> None:
        """Restart the landed detector's count for vehicle ``k`` (it has just armed)."""
        self.landed_t[k] = 0.0

    def mark_dirty(self, k: int) -> None:
        """Vehicle ``k``'s static outputs changed: rewrite them to JSBSim in the next outer step."""
        self.dirty[k] = self.any_dirty = True

    def watch_reach(self, k: int, target: np.ndarray, acc_xy: float, acc_z: float) -> None:
        self.w_reach[k] = True
        self.tgt[k] = target
        self.acc_xy[k] = acc_xy
        self.acc_z[k] = acc_z

    def watch_turns(self, k: int, center: np.ndarray, radians: float) -> None:
        self.w_turns[k] = radians
        self.turn_acc[k] = 0.0
        self.turn_center[k] = center[:2]
        p = self.est.pos[k]
        self._turn_prev[k] = math.atan2(p[1] - center[1], p[0] - center[0])

    def ground_alt_amsl_m(self, k: int, lat_deg: float, lon_deg: float) -> float:
        """The terrain's altitude at a point as vehicle ``k``'s estimate reckons it (its terrain map on the
        estimate's datum); without a map, the ground under the vehicle."""
        est = self.est
        under = float(est.alt_amsl_m[k] - est.agl[k])
        if self.terrain is None:
            return under
        n, e, _ = self.frame.ned(lat_deg, lon_deg, self.frame.alt_m)
        datum = getattr(self.estimator, "terrain_datum_m", None)
        return float(self.terrain.elevation_m(n, e)) + (0.0 if datum is None else float(datum[k]))

    def gather(self, table: np.ndarray) -> np.ndarray:
        """``table[self.rows]`` (a copy), made of slices.

        Fancy indexing of a 2-D array lets go of the GIL for a moment (numpy's MapIter),
        and one such short release per snapshot on the simulation thread starves threads
        that wait for the GIL (see ``battery.lipo_curve``); slices and their
        concatenation keep it.
        """
        runs = self._row_runs
        if len(runs) == 1:
            return table[runs[0][0] : runs[0][1]].copy()
        return np.concatenate([table[a:b] for a, b in runs])

    # -- the outer step
    def step(
        self, states: np.ndarray, t: float, dt: float, alive: np.ndarray, inputs: SensorInputs | None = None
    ) -> None:
        self.t = t
        if inputs is not None and self._row_runs != [(0, len(inputs.imu_valid))]:
            inputs = inputs.take(self.rows)  # (a group of every shard row in order reads the shard's as they are)
        est = self.estimator.estimate(states, t, inputs)
        self.est = est
        vehicles = self.vehicles
        if t == 0.0:  # before any estimate: where each vehicle stands, for the feasibility checks of a planner
            for k, v in enumerate(vehicles):
                if v.planned_home is None:
                    row = states[k]
                    v.planned_home = Home(
                        float(row[_F["lat_deg"]]),
                        float(row[_F["lon_deg"]]),
                        float(row[_F["alt_amsl_m"]] - row[_F["alt_agl_m"]]),
                    )
        if not quiet(self.started, est.initialised, self.arm_pending, est.valid, self.armed, self.landed,
                     self.passive, self.direct, est.pos_valid, self.nav_lost, self.alive, alive):  # fmt: skip
            self._start_arm_fail_over(est, alive)
        self.alive = alive
        self.battery.update(est.controls, self.armed, dt)
        self.detect_landed(est, dt)
        if self._watches(est):
            for k in np.nonzero(self._wake)[0].tolist():
                if self.alive[k]:
                    vehicles[k].wake()
        if self.any_gcs_heard:  # PX4 commander's dataLinkCheck: no GCS heartbeat for COM_DL_LOSS_T
            dl_lost = self.dl_heard & ~self.dl_lost & (self.t - self.dl_last_t > self.dl_loss) & self.alive
            for k in np.nonzero(dl_lost)[0].tolist():
                self.dl_lost[k] = True
                vehicles[k].on_datalink_lost()
            due = self.dl_check_t <= self.t
            if due.any():
                for k in np.nonzero(due)[0].tolist():
                    vehicles[k].datalink_check()
        for v in vehicles:
            if v._applied_version != v.params.version:
                v.apply_params_if_changed()
        self.control(est, dt)
        if self.any_dirty:
            for k in np.nonzero(self.dirty)[0].tolist():
                self.write_static(k)
            self.dirty[:] = False
            self.any_dirty = False

    def _start_arm_fail_over(self, est: Estimate, alive: np.ndarray) -> None:
        """The vehicles whose estimate aligned start, those asked to arm arm once it has converged, those that
        lost (or regained) their horizontal position enter (or leave) the failsafe, and those that crashed stop
        (``group_kernel.quiet`` says when none of it can happen)."""
        vehicles = self.vehicles
        begin = ~self.started & est.initialised
        if begin.any():
            self.started |= begin
            for k in np.nonzero(begin)[0].tolist():
                vehicles[k].apply_params_if_changed()
                vehicles[k].start(self.members[k].airborne)
        if self.arm_pending.any():
            for k in np.nonzero(self.arm_pending & self.started & est.valid)[0].tolist():
                self.arm_pending[k] = False
                vehicles[k].arm_now_ready()
        lost = self.started & self.armed & ~self.landed & ~self.passive & ~self.direct & ~est.pos_valid
        if (lost != self.nav_lost).any():
            for k in np.nonzero(lost & ~self.nav_lost)[0].tolist():
                vehicles[k].on_position_lost()
            for k in np.nonzero(~lost & self.nav_lost)[0].tolist():
                vehicles[k].on_position_regained()
            self.nav_lost = lost
        died = self.alive & ~alive
        if died.any():
            for k in np.nonzero(died)[0]:
                vehicles[k].on_crash()
                self.dirty[k] = self.any_dirty = True

    def _watches(self, est: Estimate) -> bool:
        """A disarmed vehicle is landed, then every vehicle's watches (``group_kernel.watch_step``): the vehicles to
        wake in :attr:`_wake`; whether there is any."""
        return watch_step(
            self.t, est.pos, est.agl, est.airspeed, est.on_ground, self.armed, self.alive,
            self.direct, self.nav_lost, self.home_z, self.w_reach, self.tgt, self.acc_xy, self.acc_z, self.w_time,
            self.w_alt_above, self.w_agl_below, self.w_speed_above, self.w_landed, self.w_ground, self.w_turns,
            self.turn_center, self.w_of, self.of_last_t, self.of_loss, self.w_battery, self.bat_next,
            self.battery.remaining, self.bat_override, self.landed, self._turn_prev, self.turn_acc, self.bat_eff,
            self._wake,
        )  # fmt: skip

    # -- subclass hooks
    def detect_landed(self, est: Estimate, dt: float) -> None:
        raise NotImplementedError

    def control(self, est: Estimate, dt: float) -> None:
        raise NotImplementedError

    def write_static(self, k: int) -> None:
        """Write vehicle ``k``'s enable/armed flags and gains (after a change)."""
        raise NotImplementedError

    def set_direct(self, k: int) -> None:
        """Direct actuator control from now on: the inner loops pass commands through."""
        self.direct[k] = True
        self.status_version += 1
        self.vehicles[k].direct = True
        self.write_one("ap/enable", k, 0.0)

    # -- what the snapshot carries
    def status_columns(self) -> dict[str, np.ndarray]:
        """The group's rows of every :class:`~imflysim.autopilot.status.AutopilotTable` column (not copies)."""
        return {**self.status_steady(), **self.status_moving()}

    def status_moving(self) -> dict[str, np.ndarray]:
        """The columns that change every outer step (land detector, crashes, estimate, battery)."""
        b = self.battery
        est = self.est
        return {
            "landed": self.landed,
            "alive": self.alive,
            "estimate_valid": est.valid if est is not None else self.no_estimate,
            "battery": np.stack([b.voltage_v, b.current_a, self.battery_remaining(), b.consumed_mah], axis=1),
        }

    def status_steady(self) -> dict[str, np.ndarray]:
        """The columns written only through the command surface (their changes bump :attr:`status_version`)."""
        return {
            "mode": self.mode_code,
            "vehicle_type": self._vehicle_type,
            "armed": self.armed,
            "direct": self.direct,
            "phase": self.phase_code,
            "item_phase": self.item_phase_code,
            "arm_without_gps": self.arm_params["COM_ARM_WO_GPS"],
            "battery_low": self.arm_params["BAT_LOW_THR"],
            "battery_level": self.battery_level,
            "home": self.home_geo,
            "local_origin": self.origin_geo,
            "mission_count": self.mission_count,
            "mission_current": self.mission_cur,
            "mission_state": self.mission_state,
            "mission_infeasible": self.mission_infeasible,
            "mission_version": self.mission_version,
            "boot_time_s": self.boot_t,
            "param_count": self._param_count,
        }

    def infeasible_reasons(self) -> dict[int, str]:
        """Vehicle → why its stored mission will not be flown (only vehicles with such a mission)."""
        return {k: self.vehicles[k].missions.infeasible for k in sorted(self._infeasible)}


def _runs(rows: list[int]) -> list[tuple[int, int]]:
    """Sorted-or-not row indices as (start, stop) runs of consecutive rows, in order."""
    runs: list[list[int]] = []
    for r in rows:
        if runs and r == runs[-1][1]:
            runs[-1][1] = r + 1
        else:
            runs.append([r, r + 1])
    return [(a, b) for a, b in runs]
