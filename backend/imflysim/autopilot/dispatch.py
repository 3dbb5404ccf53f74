"""Applying a command to one autopilot: the one ``match`` over the command types.

:func:`execute` is called by the shard (``Fleet.execute``) at a snapshot boundary, on
the thread that steps the shard, and returns the command's result (the table in
``commands.py``). It is the only caller of the autopilot's command methods.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from imflysim.autopilot.commands import (
    Arm,
    ArmWhenReady,
    AutopilotCommand,
    ChangeSpeed,
    Disarm,
    GcsHeartbeat,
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
from imflysim.autopilot.interface import FlightMode

if TYPE_CHECKING:
    from imflysim.autopilot.vehicle import Autopilot


def execute(ap: Autopilot, command: AutopilotCommand):
    """Apply ``command`` to ``ap`` and return its result. Raises ``TypeError`` for anything else."""
    match command:
        case Offboard(setpoint=sp):
            return ap.offboard_setpoint(sp)
        case Arm(force=force):
            return ap.arm(force)
        case ArmWhenReady():
            return ap.arm_when_ready()
        case Disarm(force=force):
            return ap.disarm(force)
        case SetMode(mode=mode):
            return ap.set_mode(FlightMode(mode))
        case Takeoff(alt_m=alt):
            return ap.takeoff(alt)
        case Land():
            return ap.land()
        case ReturnToLaunch():
            return ap.return_to_launch()
        case Hold():
            return ap.hold()
        case MissionStart(first=first):
            return ap.mission_start(first)
        case Reposition(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt, speed_mps=speed):
            return ap.reposition(lat, lon, alt, speed)
        case ChangeSpeed(speed_mps=speed):
            return ap.change_speed(speed)
        case MissionUpload(items=items):
            return ap.mission_upload(list(items))
        case MissionClear():
            return ap.mission_clear()
        case MissionSetCurrent(seq=seq, reset=reset):
            return ap.mission_set_current(seq, reset)
        case ParamSet(name=name, value=value):
            accepted, info, reason = ap.param_set(name, value)
            return ParamSetResult(accepted, info, reason)
        case SetBattery(remaining_pct=pct):
            return ap.set_battery(pct)
        case GcsHeartbeat():
            return ap.gcs_heartbeat()
        case ParamList():
            return tuple(ap.params.list())
        case ParamGet(key=key):
            return ap.params.info(key)
        case MissionItems():
            return tuple(ap.missions.as_uploaded)
    raise TypeError(f"not an autopilot command: {command!r}")
