"""The group's per-snapshot checks as compiled kernels over its vehicles (numba): what :class:`~imflysim.autopilot.
group.Group` evaluates for every vehicle each outer step to find the few it must wake.

- :func:`quiet` — whether this step starts, arms, fails over or loses no vehicle (nothing for the mode logic
  before the watches: the group then skips those checks' numpy work; when it says no, the group runs them).
- :func:`land_detector` — the multicopter land detector (PX4's ``MulticopterLandDetector``: on the ground, slow
  vertically and horizontally for ``LANDED_TRIGGER_S``).
- :func:`watch_step` — "a disarmed vehicle is landed", then every vehicle's watches (target reached, timer,
  altitude, height above the terrain, airspeed, landed, touchdown, loiter turns, offboard loss, battery
  threshold): the vehicles to wake.

Each was a chain of numpy calls on (n,) arrays (≈ 60 a snapshot together), their cost numpy's per-call overhead on
a one-row group (docs/benchmarks.md §17, "The autopilot's per-snapshot cost"). Written in the numpy code's order
of operations and NaN rules, so they give the same bits (tests/test_group_kernel.py holds them to the numpy code
they replaced). Cached on disk and holding the GIL, as ekf_kernel.py is.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from imflysim.autopilot.multicopter_kernel import IDLE, LNDMC_XY_VEL_MAX, LNDMC_Z_VEL_MAX, TAKEOFF

_T = numba.types
_F1, _F2, _B1, _I8 = _T.float64[::1], _T.float64[:, ::1], _T.boolean[::1], _T.int8[::1]
"""The kernels' array types: the group's own arrays and its estimate's columns, C-contiguous and writable (one
explicit signature each, compiled by ``make setup``: the group passes them without a conversion per step)."""

LANDED_TRIGGER_S = 0.5
"""The multicopter land detector's time on the ground, slow, before it says landed (fixed wings: fixedwing.py's)."""


@numba.njit(_T.boolean(_B1, _B1, _B1, _B1, _B1, _B1, _B1, _B1, _B1, _B1, _B1, _B1), cache=True)
def quiet(
    started: np.ndarray,
    initialised: np.ndarray,
    arm_pending: np.ndarray,
    valid: np.ndarray,
    armed: np.ndarray,
    landed: np.ndarray,
    passive: np.ndarray,
    direct: np.ndarray,
    pos_valid: np.ndarray,
    nav_lost: np.ndarray,
    alive: np.ndarray,
    alive_now: np.ndarray,
) -> bool:
    """True when no vehicle starts (its estimate aligned), none is asked to arm, none loses or regains its position
    and none crashed since the last step: ``Group.step``'s checks before the watches would find nothing."""
    for k in range(started.shape[0]):
        if initialised[k] and not started[k]:
            return False
        if arm_pending[k]:
            return False
        lost = started[k] and armed[k] and not landed[k] and not passive[k] and not direct[k] and not pos_valid[k]
        if lost != nav_lost[k]:
            return False
        if alive[k] and not alive_now[k]:
            return False
    return True


@numba.njit(_T.void(_T.float64, _F2, _I8, _F2, _B1, _B1, _F1, _B1), cache=True)
def land_detector(
    dt: float,
    params: np.ndarray,
    ctl: np.ndarray,
    vel: np.ndarray,
    on_ground: np.ndarray,
    pos_valid: np.ndarray,
    landed_t: np.ndarray,
    landed: np.ndarray,
) -> None:
    """One step of every multicopter's land detector: ``landed_t`` and ``landed`` in place. Without a horizontal
    position the horizontal velocity is no evidence either way (PX4 skips that check when v_xy is not valid)."""
    for k in range(ctl.shape[0]):
        still_xy = math.hypot(vel[k, 0], vel[k, 1]) < params[k, LNDMC_XY_VEL_MAX] or not pos_valid[k]
        candidate = on_ground[k] and abs(vel[k, 2]) < params[k, LNDMC_Z_VEL_MAX] and still_xy
        landed_t[k] = landed_t[k] + dt if candidate else 0.0
        leaving = landed[k] and not on_ground[k]  # taking off: not landed once the legs leave the ground
        now = (landed[k] and not leaving) or (landed_t[k] >= LANDED_TRIGGER_S and ctl[k] != TAKEOFF)
        landed[k] = now and (on_ground[k] or ctl[k] == IDLE)


@numba.njit(
    _T.boolean(
        _T.float64, _F2, _F1, _F1, _B1, _B1, _B1, _B1, _B1, _F1, _B1, _F2, _F1, _F1, _F1, _F1, _F1, _F1, _B1, _B1, _F1,
        _F2, _B1, _F1, _F1, _B1, _F1, _F1, _F1, _B1, _F1, _F1, _F1, _B1,
    ),
    cache=True,
)  # fmt: skip
def watch_step(
    t: float,
    pos: np.ndarray,
    agl: np.ndarray,
    airspeed: np.ndarray,
    on_ground: np.ndarray,
    armed: np.ndarray,
    alive: np.ndarray,
    direct: np.ndarray,
    nav_lost: np.ndarray,
    home_z: np.ndarray,
    w_reach: np.ndarray,
    target: np.ndarray,
    acc_xy: np.ndarray,
    acc_z: np.ndarray,
    w_time: np.ndarray,
    w_alt_above: np.ndarray,
    w_agl_below: np.ndarray,
    w_speed_above: np.ndarray,
    w_landed: np.ndarray,
    w_ground: np.ndarray,
    w_turns: np.ndarray,
    turn_center: np.ndarray,
    w_offboard: np.ndarray,
    offboard_last_t: np.ndarray,
    offboard_loss_s: np.ndarray,
    w_battery: np.ndarray,
    battery_next: np.ndarray,
    battery_remaining: np.ndarray,
    battery_override: np.ndarray,
    # state (updated in place)
    landed: np.ndarray,
    turn_prev: np.ndarray,
    turn_acc: np.ndarray,
    battery_effective: np.ndarray,
    # output
    wake: np.ndarray,
) -> bool:
    """A disarmed vehicle (not under direct control) is landed (PX4's land detectors), then the watches: ``wake``
    is written (whose watch fired, alive, not under direct control; in the position-loss failsafe only its timer)
    and the return is whether any vehicle wakes. The loiter-turn counters move for every vehicle when any
    vehicle counts turns; ``battery_effective`` is the remaining charge, a fault injection's pinned value where
    there is one."""
    n = pos.shape[0]
    counting_turns = False
    for k in range(n):
        if w_turns[k] == w_turns[k]:
            counting_turns = True
            break
    woken = False
    for k in range(n):
        landed[k] = landed[k] or (not armed[k] and not direct[k])
        d0, d1, d2 = pos[k, 0] - target[k, 0], pos[k, 1] - target[k, 1], pos[k, 2] - target[k, 2]
        fired = w_reach[k] and math.hypot(d0, d1) <= acc_xy[k] and abs(d2) <= acc_z[k]
        fired = fired or t >= w_time[k]
        fired = fired or home_z[k] - pos[k, 2] >= w_alt_above[k]
        fired = fired or agl[k] <= w_agl_below[k]
        fired = fired or airspeed[k] >= w_speed_above[k]
        fired = fired or (w_landed[k] and landed[k])
        fired = fired or (w_ground[k] and on_ground[k])
        if counting_turns:
            angle = math.atan2(pos[k, 1] - turn_center[k, 1], pos[k, 0] - turn_center[k, 0])
            turned = (angle - turn_prev[k] + math.pi) % (2 * math.pi) - math.pi
            turn_prev[k] = angle
            turn_acc[k] += abs(turned)
            fired = fired or turn_acc[k] >= w_turns[k]
        fired = fired or (w_offboard[k] and t - offboard_last_t[k] > offboard_loss_s[k])
        remaining = battery_remaining[k] if battery_override[k] != battery_override[k] else battery_override[k]
        battery_effective[k] = remaining
        fired = fired or (w_battery[k] and remaining <= battery_next[k])
        wake[k] = fired and alive[k] and not direct[k] and (not nav_lost[k] or t >= w_time[k])
        woken = woken or wake[k]
    return woken
