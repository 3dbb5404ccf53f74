"""Offboard microservice: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT, SET_ATTITUDE_TARGET.

Each setpoint becomes an :class:`OffboardSetpoint`, sent to the autopilot as an
``Offboard`` command (no answer: a stream); the autopilot applies PX4's rules (a stream of setpoints must exist
before OFFBOARD
is accepted; when it stops the vehicle falls back to hold). ``type_mask`` bits mark
ignored fields: a position or velocity triple is passed when all three components are used;
a partial velocity has its ignored components as 0; a partial position (e.g. PX4's
"velocity + altitude" pattern) is completed from the current position when no
velocity is given, else dropped in favour of the velocity. No NaN reaches the
autopilot. Frames:
LOCAL_NED; LOCAL_OFFSET_NED (position relative to the current one); BODY_NED and
BODY_OFFSET_NED (velocity rotated by the current heading); GLOBAL_INT (AMSL) and
GLOBAL_RELATIVE_ALT_INT (above home). Accelerations are not supported and ignored.
Setpoints in other frames are dropped and counted (``offboard_rejected``).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

from imflysim.autopilot.commands import Offboard
from imflysim.autopilot.interface import OffboardSetpoint

NAN = float("nan")
POS_IGNORE = (1, 2, 4)
VEL_IGNORE = (8, 16, 32)
YAW_IGNORE, YAW_RATE_IGNORE = 1024, 2048
ATT_RATE_IGNORE = (1, 2, 4)
ATT_THRUST_IGNORE, ATT_IGNORE = 64, 128


def _triple(mask: int, bits, values, fill=None) -> tuple[float, float, float] | None:
    """The used components of a triple; ignored ones from ``fill`` (None: NaN)."""
    used = [not (mask & b) for b in bits]
    if not any(used):
        return None
    fill = fill or (NAN, NAN, NAN)
    return tuple(float(v) if u else float(f) for v, u, f in zip(values, used, fill))  # type: ignore[return-value]


def _complete(pos, vel, current):
    """No NaN for the autopilot: see the module docstring."""
    if pos is not None and any(math.isnan(c) for c in pos):
        pos = None if vel is not None else tuple(c if c == c else cur for c, cur in zip(pos, current()))
    return pos


def _yaw(mask: int, msg) -> tuple[float | None, float | None]:
    yaw = None if mask & YAW_IGNORE else float(msg.yaw)
    rate = None if mask & YAW_RATE_IGNORE else float(msg.yaw_rate)
    return yaw, rate


def _rotate(vec, yaw: float):
    if vec is None:
        return None
    c, s = math.cos(yaw), math.sin(yaw)
    x, y, z = vec
    return (c * x - s * y, s * x + c * y, z)


def on_local_ned(ep, link, msg) -> None:
    mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
    pos = _triple(mask, POS_IGNORE, (msg.x, msg.y, msg.z))
    vel = _triple(mask, VEL_IGNORE, (msg.vx, msg.vy, msg.vz), (0.0, 0.0, 0.0))
    if frame == mav.MAV_FRAME_LOCAL_NED:
        pass
    elif frame == mav.MAV_FRAME_LOCAL_OFFSET_NED:
        if pos is not None:
            cur = ep.current_local_ned()
            pos = tuple(c + p for c, p in zip(cur, pos))
    elif frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
        yaw_now = ep.current_yaw()
        vel = _rotate(vel, yaw_now)
        if pos is not None:
            cur = ep.current_local_ned()
            pos = tuple(c + p for c, p in zip(cur, _rotate(pos, yaw_now)))
    else:
        ep.counters["offboard_rejected"] += 1
        return
    pos = _complete(pos, vel, ep.current_local_ned)
    yaw, rate = _yaw(mask, msg)
    ep.submit(Offboard(OffboardSetpoint(position_ned_m=pos, velocity_ned_mps=vel, yaw_rad=yaw, yaw_rate_radps=rate)))
    ep.counters["offboard_setpoints"] += 1


def on_global_int(ep, link, msg) -> None:
    mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
    if frame not in (
        mav.MAV_FRAME_GLOBAL_INT,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mav.MAV_FRAME_GLOBAL,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    ):
        ep.counters["offboard_rejected"] += 1
        return
    glob = _triple(mask, POS_IGNORE, (msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt))
    if glob is not None and frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT):
        home = ep.status().home
        glob = (glob[0], glob[1], glob[2] + (home.alt_amsl_m if home else ep.origin_alt_m))
    vel = _triple(mask, VEL_IGNORE, (msg.vx, msg.vy, msg.vz), (0.0, 0.0, 0.0))
    glob = _complete(glob, vel, ep.current_global)
    yaw, rate = _yaw(mask, msg)
    ep.submit(Offboard(OffboardSetpoint(global_position=glob, velocity_ned_mps=vel, yaw_rad=yaw, yaw_rate_radps=rate)))
    ep.counters["offboard_setpoints"] += 1


def on_attitude_target(ep, link, msg) -> None:
    mask = int(msg.type_mask)
    att: tuple[float, float, float, float] | None = None
    if not mask & ATT_IGNORE:
        w, x, y, z = (float(v) for v in msg.q)
        att = (w, x, y, z)
    rates: tuple[float, float, float] | None = None
    if not all(mask & b for b in ATT_RATE_IGNORE):
        vals = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        p, q, r = (0.0 if mask & b else float(v) for b, v in zip(ATT_RATE_IGNORE, vals))
        rates = (p, q, r)
    thrust = None if mask & ATT_THRUST_IGNORE else float(msg.thrust)
    ep.submit(Offboard(OffboardSetpoint(attitude_wxyz=att, body_rates_radps=rates, thrust=thrust)))
    ep.counters["offboard_setpoints"] += 1


HANDLERS = {
    "SET_POSITION_TARGET_LOCAL_NED": on_local_ned,
    "SET_POSITION_TARGET_GLOBAL_INT": on_global_int,
    "SET_ATTITUDE_TARGET": on_attitude_target,
}
