"""Command microservice: COMMAND_LONG / COMMAND_INT → autopilot → COMMAND_ACK; SET_MODE.

Every command addressed to us is answered with exactly one COMMAND_ACK whose result
is the autopilot's verdict (:data:`RESULTS`); a command we do not implement is
answered MAV_RESULT_UNSUPPORTED. A handler either answers at once (a refusal, a
message-interval request) or returns an :class:`Ask`: the autopilot command to send
through the shard boundary, whose result becomes the ACK when it comes back (at the
shard's next snapshot boundary; the client's retry covers a late one, and a retried
command is simply applied again, as PX4 applies a repeated one). ``param2 == 21196``
on arm/disarm forces it (PX4's magic number). Altitudes: NAV_TAKEOFF's param7 and
DO_REPOSITION's altitude are AMSL (PX4), converted to the autopilot's terms (takeoff
altitude above home).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot import commands as C
from imflysim.autopilot.interface import CommandResult, FlightMode, Result
from imflysim.mavlink import px4, telemetry
from imflysim.mavlink.statustext import statustext

FORCE_MAGIC = 21196
RESULTS = {
    Result.ACCEPTED: mav.MAV_RESULT_ACCEPTED,
    Result.TEMPORARILY_REJECTED: mav.MAV_RESULT_TEMPORARILY_REJECTED,
    Result.DENIED: mav.MAV_RESULT_DENIED,
    Result.UNSUPPORTED: mav.MAV_RESULT_UNSUPPORTED,
    Result.FAILED: mav.MAV_RESULT_FAILED,
}
ACCEPTED = CommandResult(Result.ACCEPTED)
UNSUPPORTED = CommandResult(Result.UNSUPPORTED)
REQUESTABLE_EXTRA = {"AUTOPILOT_VERSION"}
GLOBAL_RELATIVE = {mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


@dataclass(frozen=True)
class Ask:
    """Ask the autopilot: ``command`` goes through the shard boundary and its result is the ACK;
    ``then(ep, link)`` runs just before the ACK is sent (e.g. MISSION_CURRENT)."""

    command: object
    then: Callable | None = None


class Args:
    """A command's parameters, COMMAND_LONG or COMMAND_INT alike (degrees for x/y)."""

    __slots__ = ("command", "p", "frame", "is_int")

    def __init__(self, msg):
        self.command = int(msg.command)
        self.is_int = msg.get_type() == "COMMAND_INT"
        if self.is_int:
            self.p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
            self.frame = int(msg.frame)
        else:
            self.p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self.frame = mav.MAV_FRAME_GLOBAL

    def __getitem__(self, k: int) -> float:
        """Parameter k (1-based, like the MAVLink spec)."""
        return float(self.p[k - 1])


def _finite(v: float) -> bool:
    return v is not None and math.isfinite(v)


def arm_disarm(ep, link, a: Args) -> Ask:
    force = _finite(a[2]) and int(round(a[2])) == FORCE_MAGIC  # MAVSDK sends NaN for "unset"
    return Ask(C.Arm(force) if a[1] > 0.5 else C.Disarm(force))


def takeoff(ep, link, a: Args) -> Ask:
    alt = a[7]
    if not _finite(alt):
        return Ask(C.Takeoff(None))
    home = ep.status().home
    return Ask(C.Takeoff(alt - (home.alt_amsl_m if home else ep.origin_alt_m)))


def set_mode(ep, link, a: Args) -> CommandResult | Ask:
    if not all(_finite(a[k]) for k in (1, 2)) or not int(a[1]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return CommandResult(Result.UNSUPPORTED, "only PX4 custom modes are supported")
    mode = px4.mode_from_px4(int(a[2]), int(a[3]) if _finite(a[3]) else 0)
    if mode is None:
        return CommandResult(Result.UNSUPPORTED, f"mode {int(a[2])}/{int(a[3])} is not flown here")
    return Ask(C.SetMode(mode))


def reposition(ep, link, a: Args) -> CommandResult | Ask:
    lat, lon, alt = a[5], a[6], a[7]
    if not (_finite(lat) and _finite(lon)) or (lat == 0 and lon == 0):
        return CommandResult(Result.DENIED, "reposition needs a latitude and longitude")
    if _finite(alt) and a.is_int and a.frame in GLOBAL_RELATIVE:
        home = ep.status().home
        alt += home.alt_amsl_m if home else ep.origin_alt_m
    speed = a[1] if _finite(a[1]) and a[1] > 0 else None
    return Ask(C.Reposition(lat, lon, alt if _finite(alt) else None, speed))


def change_speed(ep, link, a: Args) -> CommandResult | Ask:
    speed = a[2]
    if not _finite(speed) or speed < 0:
        return ACCEPTED  # -1: no change (MAVLink spec)
    return Ask(C.ChangeSpeed(speed))


def mission_start(ep, link, a: Args) -> Ask:
    first = int(a[1]) if _finite(a[1]) and a[1] >= 0 else 0
    return Ask(C.MissionStart(first))


def _send_mission_current(ep, link) -> None:
    ep.send_now(link, "MISSION_CURRENT")


def set_mission_current(ep, link, a: Args) -> CommandResult | Ask:
    """param1 the item (-1: keep the current one), param2 1 resets the mission (MAVLink MAV_BOOL)."""
    if not _finite(a[1]) or a[1] < -1:
        return CommandResult(Result.DENIED, "no mission item given")
    reset = a[2] if _finite(a[2]) else 0.0  # NaN: unset
    if reset not in (0.0, 1.0):
        return CommandResult(Result.DENIED, f"reset flag (param2) {reset:g} is not 0 or 1")
    return Ask(C.MissionSetCurrent(int(a[1]), reset=reset == 1.0), then=_send_mission_current)


def pause_continue(ep, link, a: Args) -> Ask:
    return Ask(C.SetMode(FlightMode.MISSION) if a[1] > 0.5 else C.Hold())


def set_message_interval(ep, link, a: Args) -> CommandResult:
    name = telemetry.NAMES_BY_ID.get(int(a[1])) if _finite(a[1]) and _finite(a[2]) else None
    if name is None:
        return CommandResult(Result.UNSUPPORTED, f"message {int(a[1])} cannot be streamed")
    ep.service.set_interval(link, name, a[2])
    return ACCEPTED


def get_message_interval(ep, link, a: Args) -> CommandResult:
    msg_id = int(a[1]) if _finite(a[1]) else 0
    name = telemetry.NAMES_BY_ID.get(msg_id)
    interval = link.intervals_s.get(name) if name else None
    us = int(interval * 1e6) if interval else (-1 if name else 0)
    link.send(mav.MAVLink_message_interval_message(msg_id, us))
    return ACCEPTED


def request_message(ep, link, a: Args) -> CommandResult:
    msg_id = int(a[1]) if _finite(a[1]) else -1
    name = telemetry.NAMES_BY_ID.get(msg_id) or getattr(mav.mavlink_map.get(msg_id), "msgname", None)
    if name not in telemetry.BUILDERS and name not in REQUESTABLE_EXTRA:
        return CommandResult(Result.UNSUPPORTED, f"message {msg_id} cannot be requested")
    ep.pending_after_ack.append(name)
    return ACCEPTED


def request_capabilities(ep, link, a: Args) -> CommandResult:
    if a[1] > 0.5:
        ep.pending_after_ack.append("AUTOPILOT_VERSION")
    return ACCEPTED


COMMANDS = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    mav.MAV_CMD_NAV_TAKEOFF: takeoff,
    mav.MAV_CMD_NAV_LAND: lambda ep, link, a: Ask(C.Land()),
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda ep, link, a: Ask(C.ReturnToLaunch()),
    mav.MAV_CMD_NAV_LOITER_UNLIM: lambda ep, link, a: Ask(C.Hold()),
    mav.MAV_CMD_DO_SET_MODE: set_mode,
    mav.MAV_CMD_MISSION_START: mission_start,
    mav.MAV_CMD_DO_SET_MISSION_CURRENT: set_mission_current,
    mav.MAV_CMD_DO_PAUSE_CONTINUE: pause_continue,
    mav.MAV_CMD_DO_REPOSITION: reposition,
    mav.MAV_CMD_DO_CHANGE_SPEED: change_speed,
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    mav.MAV_CMD_REQUEST_MESSAGE: request_message,
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: request_capabilities,
}


def on_command(ep, link, msg) -> None:
    a = Args(msg)
    peer = (msg.get_srcSystem(), msg.get_srcComponent())
    fn = COMMANDS.get(a.command)
    try:
        res = fn(ep, link, a) if fn is not None else UNSUPPORTED
    except Exception as exc:  # a bad argument must never kill the I/O thread
        res = CommandResult(Result.FAILED, f"{type(exc).__name__}: {exc}")
    if isinstance(res, Ask):
        ask = res
        ep.submit(ask.command, lambda result: _acknowledge(ep, link, a.command, peer, result, ask.then))
        return
    _acknowledge(ep, link, a.command, peer, res)


def _acknowledge(
    ep,
    link,
    command: int,
    peer: tuple[int, int],
    res: CommandResult,
    then: Callable | None = None,
    refusal_severity: int | None = None,
) -> None:
    """COMMAND_ACK with the verdict (after ``then``), a STATUSTEXT with the reason of a refusal, then
    whatever the command asked to be sent after its ACK."""
    if then is not None:
        then(ep, link)
    link.send(mav.MAVLink_command_ack_message(command, RESULTS.get(res.result, mav.MAV_RESULT_FAILED), 0, 0, *peer))
    if not res.ok and res.reason:
        severity = (
            refusal_severity
            if refusal_severity is not None
            else (mav.MAV_SEVERITY_WARNING if res.result is not Result.FAILED else mav.MAV_SEVERITY_ERROR)
        )
        link.send(*statustext(res.reason, severity))
    ep.flush_after_ack(link)


def on_set_mode(ep, link, msg) -> None:
    """The SET_MODE message (older GCSs, pymavlink's ``set_mode``): like DO_SET_MODE."""
    mode = px4.mode_from_custom(msg.custom_mode) if msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else None
    peer = (msg.get_srcSystem(), msg.get_srcComponent())
    if mode is None:
        _acknowledge(ep, link, mav.MAV_CMD_DO_SET_MODE, peer, UNSUPPORTED, refusal_severity=mav.MAV_SEVERITY_WARNING)
        return
    ep.submit(
        C.SetMode(mode),
        lambda result: _acknowledge(
            ep, link, mav.MAV_CMD_DO_SET_MODE, peer, result, refusal_severity=mav.MAV_SEVERITY_WARNING
        ),
    )


HANDLERS = {"COMMAND_LONG": on_command, "COMMAND_INT": on_command, "SET_MODE": on_set_mode}
