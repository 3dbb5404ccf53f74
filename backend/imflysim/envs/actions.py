"""Actions: a normalised vector per agent (−1..1 each) → one Offboard setpoint of the configured kind.

The scaling is the environment's (``EnvConfig`` limits); what the autopilot does with the setpoint
is its Offboard mode's (docs/autopilot.md, "Offboard"). A position action is an offset from the
node's estimated position, sent in the node's local frame (its ``local_origin``), as a MAVLink
SET_POSITION_TARGET_LOCAL_NED would be.
"""

from __future__ import annotations

import math

import gymnasium
import numpy as np

from imflysim.autopilot.interface import OffboardSetpoint
from imflysim.envs.config import ACTION_WIDTH, ActionKind, EnvConfig
from imflysim.frames import euler_to_quat


def action_space(kind: ActionKind) -> gymnasium.spaces.Box:
    """The Box of one agent's action: −1..1 per component."""
    return gymnasium.spaces.Box(-1.0, 1.0, (ACTION_WIDTH[kind],), np.float32)


def checked_action(action, kind: ActionKind, who: str) -> np.ndarray:
    """``action`` as a float64 vector clipped to −1..1; a wrong shape or a non-finite value raises ``ValueError``."""
    try:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{who}: an action is {ACTION_WIDTH[kind]} numbers ({kind.value}), not {action!r}") from None
    if a.shape != (ACTION_WIDTH[kind],):
        raise ValueError(f"{who}: an action is {ACTION_WIDTH[kind]} numbers ({kind.value}), not shape {a.shape}")
    values = a.tolist()
    if not all(map(math.isfinite, values)):
        raise ValueError(f"{who}: the action {values} has a non-finite value")
    # np.clip's values (finite here: max and min of floats give np.maximum's and np.minimum's, ±0 included) on a few
    # Python floats, at a third of two numpy calls' cost (docs/benchmarks.md §17)
    return np.array([min(max(v, -1.0), 1.0) for v in values])


def to_setpoint(a: np.ndarray, config: EnvConfig, est_local_ned_m: np.ndarray | None = None) -> OffboardSetpoint:
    """One agent's checked action → its setpoint (``est_local_ned_m``: the estimate in the node's local frame,
    needed by position actions)."""
    match config.action:
        case ActionKind.VELOCITY:
            h, v = config.max_speed_mps, config.max_vertical_mps
            return OffboardSetpoint(velocity_ned_mps=(float(a[0]) * h, float(a[1]) * h, float(a[2]) * v))
        case ActionKind.POSITION:
            if est_local_ned_m is None:
                raise ValueError("a position action needs the node's estimated local position")
            r = config.max_offset_m
            n, e, d = (float(est_local_ned_m[k] + a[k] * r) for k in range(3))
            return OffboardSetpoint(position_ned_m=(n, e, d))
        case ActionKind.ATTITUDE_THRUST:
            tilt = config.max_tilt_rad
            w, x, y, z = euler_to_quat(float(a[0]) * tilt, float(a[1]) * tilt, float(a[2]) * math.pi)
            return OffboardSetpoint(
                attitude_wxyz=(float(w), float(x), float(y), float(z)), thrust=0.5 * (float(a[3]) + 1)
            )
    raise ValueError(f"unknown action kind {config.action!r}")
