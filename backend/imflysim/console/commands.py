"""Commands over MAVLink: the console's command names → PX4 COMMAND_LONG / COMMAND_INT.

==============  ====================================================================
command         MAVLink
==============  ====================================================================
arm / disarm    MAV_CMD_COMPONENT_ARM_DISARM (param2 21196 with ``force``)
takeoff         MAV_CMD_NAV_TAKEOFF, param7 = altitude AMSL (``alt_amsl_m``, or
                ``alt_rel_m`` + the node's home altitude; NaN: MIS_TAKEOFF_ALT)
mission_start   MAV_CMD_MISSION_START (param1 = first item)
hold            MAV_CMD_DO_SET_MODE AUTO.LOITER
continue        MAV_CMD_DO_SET_MODE AUTO.MISSION (resume the mission where it was)
rtl             MAV_CMD_NAV_RETURN_TO_LAUNCH
land            MAV_CMD_NAV_LAND
set_mode        MAV_CMD_DO_SET_MODE with PX4's custom main/sub mode (``mode``)
goto            MAV_CMD_DO_REPOSITION as COMMAND_INT, frame GLOBAL (AMSL)
==============  ====================================================================

Each command is sent until a COMMAND_ACK for it arrives (``timeout_s`` of silence
between tries, ``confirmation`` counting the resends, as MAVLink asks); IN_PROGRESS
keeps waiting. A refusal carries the node's reason when it sends one (STATUSTEXT).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.interface import FlightMode
from imflysim.console.link import NodeLink
from imflysim.mavlink import px4
from imflysim.schema.console import NodeCommandResult

FORCE_MAGIC = 21196
NAN = float("nan")
_RESULTS = {
    mav.MAV_RESULT_ACCEPTED: "accepted",
    mav.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily_rejected",
    mav.MAV_RESULT_DENIED: "denied",
    mav.MAV_RESULT_UNSUPPORTED: "unsupported",
    mav.MAV_RESULT_FAILED: "failed",
    mav.MAV_RESULT_IN_PROGRESS: "in_progress",
}
REASON_WAIT_S = 0.05
"""How long to wait after a refusal for the STATUSTEXT that gives the reason."""


class CommandArgsError(ValueError):
    """The arguments of a command are wrong (the message says which and why)."""


@dataclass(frozen=True)
class Plan:
    """What to send: a COMMAND_LONG (``frame`` None) or a COMMAND_INT."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None = None


def _num(args: dict, key: str, default: float | None = None, *, lo: float | None = None, hi: float | None = None):
    if key not in args or args[key] is None:
        return default
    v = args[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CommandArgsError(f"{key} must be a number, not {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise CommandArgsError(f"{key} {v} outside {lo}..{hi}")
    return float(v)


def _only(args: dict, allowed: set[str], command: str) -> None:
    extra = sorted(set(args) - allowed)
    if extra:
        raise CommandArgsError(f"{command} takes {sorted(allowed) or 'no arguments'}, not {extra}")


def _mode(mode: FlightMode) -> Plan:
    main, sub = px4.MODE_TO_PX4[mode]
    return Plan(
        mav.MAV_CMD_DO_SET_MODE, (float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub), 0, 0, 0, 0)
    )


def plan(command: str, args: dict[str, Any]) -> Plan:
    """Check ``args`` and say what to send; home altitude is filled in per node later (``alt_rel_m``)."""
    args = dict(args or {})
    if command in ("arm", "disarm"):
        _only(args, {"force"}, command)
        force = args.get("force", False)
        if not isinstance(force, bool):
            raise CommandArgsError("force must be true or false")
        return Plan(
            mav.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0 if command == "arm" else 0.0, float(FORCE_MAGIC) if force else 0.0, 0, 0, 0, 0, 0),
        )
    if command == "takeoff":
        _only(args, {"alt_amsl_m", "alt_rel_m"}, command)
        if "alt_amsl_m" in args and "alt_rel_m" in args:
            raise CommandArgsError("give alt_amsl_m or alt_rel_m, not both")
        alt = _num(args, "alt_amsl_m", NAN, lo=-500, hi=20000)
        _num(args, "alt_rel_m", None, lo=0, hi=10000)
        return Plan(mav.MAV_CMD_NAV_TAKEOFF, (NAN, 0, 0, NAN, NAN, NAN, alt))
    if command == "mission_start":
        _only(args, {"first"}, command)
        first = _num(args, "first", 0.0, lo=0, hi=65535)
        return Plan(mav.MAV_CMD_MISSION_START, (first, 0, 0, 0, 0, 0, 0))
    if command == "hold":
        _only(args, set(), command)
        return _mode(FlightMode.HOLD)
    if command == "continue":
        _only(args, set(), command)
        return _mode(FlightMode.MISSION)
    if command == "rtl":
        _only(args, set(), command)
        return Plan(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, (0, 0, 0, 0, 0, 0, 0))
    if command == "land":
        _only(args, set(), command)
        return Plan(mav.MAV_CMD_NAV_LAND, (0, 0, 0, NAN, NAN, NAN, NAN))
    if command == "set_mode":
        _only(args, {"mode"}, command)
        try:
            mode = FlightMode(args.get("mode"))
        except ValueError:
            raise CommandArgsError(
                f"mode must be one of {[m.value for m in FlightMode]}, not {args.get('mode')!r}"
            ) from None
        return _mode(mode)
    if command == "goto":
        _only(args, {"lat_deg", "lon_deg", "alt_amsl_m", "speed_mps"}, command)
        lat = _num(args, "lat_deg", None, lo=-90, hi=90)
        lon = _num(args, "lon_deg", None, lo=-180, hi=180)
        if lat is None or lon is None:
            raise CommandArgsError("goto needs lat_deg and lon_deg")
        alt = _num(args, "alt_amsl_m", NAN, lo=-500, hi=20000)
        speed = _num(args, "speed_mps", -1.0, lo=0, hi=300)
        return Plan(
            mav.MAV_CMD_DO_REPOSITION,
            (speed, float(mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), 0, NAN, lat, lon, alt),
            frame=mav.MAV_FRAME_GLOBAL,
        )
    raise CommandArgsError(f"unknown command {command!r}")


def _message(link: NodeLink, p: Plan, confirmation: int):
    a = p.params
    if p.frame is None:
        return mav.MAVLink_command_long_message(link.target_system, link.component_id, p.command, confirmation, *a)
    return mav.MAVLink_command_int_message(
        link.target_system,
        link.component_id,
        p.frame,
        p.command,
        0,
        0,
        a[0],
        a[1],
        a[2],
        a[3],
        int(round(a[4] * 1e7)),
        int(round(a[5] * 1e7)),
        a[6],
    )


def for_node(link: NodeLink, p: Plan, args: dict[str, Any]) -> Plan:
    """Fill in what depends on the node (takeoff above its home)."""
    if p.command == mav.MAV_CMD_NAV_TAKEOFF and args.get("alt_rel_m") is not None:
        home = link.telemetry.home_alt_amsl_m
        if home is None:
            raise CommandArgsError("the node has not reported its home position yet (give alt_amsl_m)")
        params = list(p.params)
        params[6] = home + float(args["alt_rel_m"])
        return Plan(p.command, tuple(params), p.frame)  # type: ignore[arg-type]
    return p


async def send(link: NodeLink, p: Plan, *, timeout_s: float = 0.5, retries: int = 3) -> NodeCommandResult:
    t0 = time.monotonic()

    def result(status: str, message: str = "") -> NodeCommandResult:
        return NodeCommandResult(
            node_id=link.node_id,
            status=status,
            ok=status == "accepted",
            message=message,
            elapsed_s=round(time.monotonic() - t0, 4),
        )

    async with link.lock("command"):
        with link.listen("COMMAND_ACK", "STATUSTEXT") as queue:
            for attempt in range(retries + 1):
                link.send(_message(link, p, min(attempt, 255)))
                while True:
                    msg = await queue.next(timeout_s)
                    if msg is None:
                        break
                    if msg.get_type() != "COMMAND_ACK" or msg.command != p.command:
                        continue
                    status = _RESULTS.get(msg.result, "failed")
                    if status == "in_progress":
                        continue
                    if status == "accepted":
                        return result(status)
                    return result(status, await _reason(queue))
    return result("no_answer", f"no COMMAND_ACK from {link.address_text}")


async def _reason(queue) -> str:
    deadline = time.monotonic() + REASON_WAIT_S
    while (left := deadline - time.monotonic()) > 0:
        msg = await queue.next(left)
        if msg is None:
            break
        if msg.get_type() == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode("utf-8", "replace")
            return text.split("\x00", 1)[0]
    return ""
