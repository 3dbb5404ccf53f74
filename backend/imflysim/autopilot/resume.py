"""Resuming an autopilot at a recorded state: a restarted shard's nodes take up their flight.

When a worker that hosted a shard dies, the coordinator keeps the last snapshot its nodes
were in (states, the autopilot status table) and what it routed to them (missions, parameter
sets, the last offboard setpoint: ``sim/restore.py``). The restarted shard is built fresh
from its specs, its JSBSim models put back in the recorded flight states, and each autopilot
resumed here from an :class:`AutopilotResume`, plain data that crosses the shard boundary
with the setup:

- the estimator re-aligned on the restored truth (``NavigationEkf.align_at``: converged at
  once, its biases at zero);
- home, the local origin and the boot time as they were (not where the vehicle is now), their
  altitudes moved with the estimator's datum (:attr:`AutopilotResume.datum_shift_m`);
- the parameters set since the start, the battery's consumed charge, a changed cruise speed;
- the mission (as uploaded) and its current item, the offboard setpoint;
- armed and landed, then the mode engaged where it was: Mission from its current item,
  Offboard on the last setpoint, Takeoff on to its altitude, Return, Land, Hold (at the position now), Manual (passive:
  a vehicle spawned in the air that was never given an automatic mode).

What a snapshot does not carry starts afresh: the phase inside a mode (a Hold brakes again
where it is, a loiter item's time starts again), the controllers' integrators, the failsafe
timers (data-link loss counts from the next GCS heartbeat), the EKF's biases. Descend (the
position-loss failsafe's mode) resumes as Hold: the failsafe enters it again if the estimate
is lost again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imflysim.autopilot.interface import FlightMode, Home, LocalOrigin, MissionItem, MissionState, OffboardSetpoint
from imflysim.autopilot.mission_state import MissionEvent
from imflysim.frames import LocalFrame


@dataclass(frozen=True)
class AutopilotResume:
    """What one autopilot resumes from (plain, picklable data)."""

    mode: FlightMode
    armed: bool
    landed: bool
    home: tuple[float, float, float] | None
    """lat_deg, lon_deg, alt_amsl_m; ``None``: no home yet (the vehicle sets it as at a start)."""
    local_origin: tuple[float, float, float, float] | None
    """lat_deg, lon_deg, alt_m and the simulated time it was set."""
    boot_time_s: float
    consumed_mah: float
    mission: tuple[MissionItem, ...] = ()
    mission_current: int = 0
    mission_state: MissionState = MissionState.NO_MISSION
    params: tuple[tuple[str, float], ...] = ()
    """The parameters set since the start (name, value), in the order they were set."""
    offboard: OffboardSetpoint | None = None
    cruise_speed_mps: float | None = None
    """A changed cruise speed (DO_CHANGE_SPEED); ``None``: the default."""
    takeoff_alt_m: float | None = None
    """The altitude above home of the last take-off asked for (Takeoff mode climbs on to it); ``None``:
    MIS_TAKEOFF_ALT."""
    direct: bool = False
    """Under direct actuator control (the autopilot bypassed)."""
    datum_shift_m: float = 0.0
    """The true altitude less the estimated one at the last snapshot. Home and the local origin are in the
    estimate's altitude datum (the EKF's altitude carries the barometer's error at its alignment); aligned
    on the truth, the estimator's datum moves by this much, and they move with it (heights above home and
    the mission's relative altitudes stay what they were)."""


_MISSION_STATE_EVENTS: dict[MissionState, tuple[MissionEvent, ...]] = {
    MissionState.ACTIVE: (MissionEvent.ITEM_REACHED,),
    MissionState.PAUSED: (MissionEvent.ITEM_REACHED, MissionEvent.SUSPENDED),
    MissionState.COMPLETE: (MissionEvent.FINISHED,),
}
"""What takes a re-uploaded mission (NOT_STARTED) to the recorded state: it had reached an item, been suspended
or finished before the restart."""


@dataclass(frozen=True)
class TruthAlignment:
    """The restored truth of one vehicle that its estimator is aligned on (SI, the group's NED frame)."""

    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    baro_offset_m: float
    """The barometer's reading less the true altitude (0 without a reading)."""
    wind_ne_mps: tuple[float, float]


def align_estimator(group, ks: list[int], truth: list[TruthAlignment], time_s: float) -> None:
    """Align the estimator rows ``ks`` of ``group`` on ``truth`` (an EKF; ground truth needs nothing)."""
    ekf = getattr(group.estimator, "ekf", None)
    if ekf is None or not ks:
        return
    ekf.align_at(
        np.array(ks, dtype=np.intp),
        np.array([t.pos_ned_m for t in truth]),
        np.array([t.vel_ned_mps for t in truth]),
        np.array([t.euler_rad for t in truth]),
        np.array([t.baro_offset_m for t in truth]),
        np.array([t.wind_ne_mps for t in truth]),
        time_s,
    )


def prepare(vehicle, record: AutopilotResume) -> None:
    """Before the estimate is read again: the vehicle counts as started (no new home where it is now), its
    home, local origin, boot time, parameters and battery as recorded, its landed state."""
    g, k = vehicle.group, vehicle.k
    g.started[k] = True
    g.arm_pending[k] = False
    for name, value in record.params:
        vehicle.param_set(name, value)
    vehicle.apply_params_if_changed()
    if record.local_origin is not None:
        lat, lon, alt, t_set = record.local_origin
        frame = LocalFrame(lat, lon, alt + record.datum_shift_m)
        vehicle.local_origin = LocalOrigin(frame, t_set)
        vehicle._local_to_group = frame.change_to(g.frame)
        g.set_local_origin(k, vehicle.local_origin)
    if record.home is not None:
        lat, lon, alt = record.home
        vehicle.home = Home(lat, lon, alt + record.datum_shift_m)
        vehicle.home_ned = vehicle.global_to_ned(lat, lon, alt + record.datum_shift_m)
        g.set_home(k, vehicle.home, vehicle.home_ned)
    vehicle._boot_t = record.boot_time_s
    g.set_boot_time(k, record.boot_time_s)
    g.battery.consumed_mah[k] = record.consumed_mah
    g.landed[k] = record.landed


def resume(vehicle, record: AutopilotResume, home_yaw_rad: float) -> None:
    """With the estimate re-read (``group.est`` at the restored truth): the mission, arming and the mode.
    ``home_yaw_rad``: the heading at home (not in the snapshot: the node's start heading)."""
    g, k = vehicle.group, vehicle.k
    vehicle.home_yaw = home_yaw_rad
    if record.mission:
        vehicle.missions.upload(list(record.mission))
        if 0 <= record.mission_current < len(record.mission):
            vehicle.missions.set_current(record.mission_current)
    if record.cruise_speed_mps is not None and math.isfinite(record.cruise_speed_mps):
        vehicle.change_speed(record.cruise_speed_mps)
    if record.offboard is not None:
        vehicle.offboard_setpoint(record.offboard)
        vehicle.offboard_setpoint(record.offboard)  # a stream: PX4 wants setpoints before it switches
    if record.direct:
        g.set_direct(k)
    if not record.armed:
        vehicle._set_mode(record.mode if record.mode is not FlightMode.DESCEND else FlightMode.HOLD)
        vehicle._disarmed()
        _mission_state(vehicle, record)
        g.mark_dirty(k)
        return
    vehicle.armed = True
    g.set_armed(k, True)
    g.reset_landed_timer(k)
    mode = record.mode
    if mode is FlightMode.MANUAL:
        vehicle._set_mode(FlightMode.MANUAL)
        g.passive[k] = True  # spawned in the air and never given an automatic mode: trimmed free flight
    elif mode is FlightMode.MISSION and record.mission:
        vehicle.missions.start(vehicle.missions.resume_index())
    elif mode is FlightMode.OFFBOARD and record.offboard is not None:
        vehicle.set_mode(FlightMode.OFFBOARD)
    elif mode is FlightMode.RTL and not record.landed:
        vehicle.return_to_launch()
    elif mode is FlightMode.LAND and not record.landed:
        vehicle.land()
    elif mode is FlightMode.TAKEOFF and not record.landed:
        minimum = vehicle.params["MIS_TAKEOFF_ALT"]
        alt = minimum if record.takeoff_alt_m is None else max(record.takeoff_alt_m, minimum)
        vehicle._set_mode(FlightMode.TAKEOFF)
        vehicle._takeoff_alt = alt
        vehicle._enter_takeoff(alt)
    else:
        vehicle._set_mode(FlightMode.HOLD if mode is FlightMode.DESCEND else mode)
        vehicle._on_armed()
    _mission_state(vehicle, record)
    g.mark_dirty(k)


def _mission_state(vehicle, record: AutopilotResume) -> None:
    if not record.mission or vehicle.missions.state is not MissionState.NOT_STARTED:
        return
    for event in _MISSION_STATE_EVENTS.get(record.mission_state, ()):
        vehicle.missions.on(event)
