"""The multicopter outer loops (PX4 ``PositionControl``) as one compiled kernel over a group's vehicles (numba).

:meth:`~imflysim.autopilot.multicopter.MulticopterGroup.control` calls :func:`position_control` once per
outer step: position → velocity (P, limited by the cruise speed, MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN,
MPC_TKO_SPEED and the landing speed ramp) → acceleration (PID, D on the measured acceleration) → a thrust
vector with MPC_THR_HOVER tilt-limited to MPC_TILTMAX_AIR → roll and pitch about the current heading,
collective thrust and a yaw-rate setpoint; attitude and rate commands (Offboard) and the ground states
bypass the cascade. The mathematics is the module docstring of :mod:`imflysim.autopilot.multicopter`;
this is its only implementation. The group writes the setpoints into JSBSim's inner loops (Python calls).

Why compiled: the numpy cascade was ≈ 120 numpy calls a step on (n,)/(n, 3) arrays, its cost numpy's
per-call overhead (docs/benchmarks.md §9, "The compiled kernels"): the controllers' part of the step fell from
2.1 to 1.2 µs per vehicle-step (bench/core_costs.py, 100 quadrotors, load 15–20), the rest being the five
setpoint writes a vehicle into JSBSim. Cached on disk and holding the GIL, as
ekf_kernel.py is.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from imflysim.autopilot.kernel_scalars import clip

G_MPS2 = 9.80665
IDLE, POS, VEL, TAKEOFF, LAND, ATT, RATES, SPOOLDOWN, DESCEND = range(9)
"""Outer-loop control kinds; DESCEND is the position-loss failsafe (PX4's Descend): level, down at MPC_LAND_SPEED."""
IDLE_THRUST = 0.05
"""Motor idle when armed on the ground (PX4 spins the motors at idle when armed)."""

PARAM_COLUMNS = (
    "MPC_XY_P",
    "MPC_Z_P",
    "MPC_XY_VEL_P_ACC",
    "MPC_XY_VEL_I_ACC",
    "MPC_XY_VEL_D_ACC",
    "MPC_Z_VEL_P_ACC",
    "MPC_Z_VEL_I_ACC",
    "MPC_Z_VEL_D_ACC",
    "MPC_XY_VEL_MAX",
    "MPC_Z_VEL_MAX_UP",
    "MPC_Z_VEL_MAX_DN",
    "MPC_TKO_SPEED",
    "MPC_LAND_SPEED",
    "MPC_LAND_ALT1",
    "MPC_LAND_ALT2",
    "MPC_THR_HOVER",
    "MPC_THR_MIN",
    "MPC_THR_MAX",
    "MPC_TILTMAX_AIR",
    "MPC_ACC_HOR",
    "MPC_YAWRAUTO_MAX",
    "MC_YAW_P",
    "LNDMC_Z_VEL_MAX",
    "LNDMC_XY_VEL_MAX",
    "MC_YAWRATE_MAX",
)
"""The columns of the group's parameter table (one row per vehicle), in this order."""
(
    XY_P,
    Z_P,
    XY_VEL_P,
    XY_VEL_I,
    XY_VEL_D,
    Z_VEL_P,
    Z_VEL_I,
    Z_VEL_D,
    XY_VEL_MAX,
    Z_VEL_MAX_UP,
    Z_VEL_MAX_DN,
    TKO_SPEED,
    LAND_SPEED,
    LAND_ALT1,
    LAND_ALT2,
    THR_HOVER,
    THR_MIN,
    THR_MAX,
    TILTMAX_AIR,
    ACC_HOR,
    YAWRAUTO_MAX,
    YAW_P,
    LNDMC_Z_VEL_MAX,
    LNDMC_XY_VEL_MAX,
    YAWRATE_MAX,
) = range(len(PARAM_COLUMNS))


_T = numba.types
_F1, _F2, _B1 = _T.float64[::1], _T.float64[:, ::1], _T.boolean[::1]


@numba.njit(
    _T.boolean(
        _T.float64, _F2, _T.int8[::1], _B1, _B1, _F1, _F2, _F2, _F2, _F2, _F2, _F2, _F1, _B1, _F1, _F2, _F1, _F1, _F2,
        _F2, _F1, _F1, _F1, _F1, _F1,
    ),
    cache=True,
)  # fmt: skip
def position_control(
    dt: float,
    params: np.ndarray,
    ctl: np.ndarray,
    armed: np.ndarray,
    landed: np.ndarray,
    home_z: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    euler: np.ndarray,
    pos_sp: np.ndarray,
    vel_ff: np.ndarray,
    vel_cmd: np.ndarray,
    speed_xy: np.ndarray,
    yaw_auto: np.ndarray,
    yawrate_cmd: np.ndarray,
    att_cmd: np.ndarray,
    thrust_cmd: np.ndarray,
    # state (updated in place)
    yaw_sp: np.ndarray,
    vel_int: np.ndarray,
    prev_vel: np.ndarray,
    # outputs
    roll_out: np.ndarray,
    pitch_out: np.ndarray,
    yawrate_out: np.ndarray,
    thrust_out: np.ndarray,
    i_trigger_out: np.ndarray,
) -> bool:
    """One outer-loop step of every vehicle; writes the inner loops' setpoints into the ``*_out`` rows and returns
    whether any vehicle flies body rates (``RATES``: the group then writes the rate setpoints too)."""
    vsp = np.empty(3)
    acc = np.empty(3)
    thr = np.empty(3)
    inv_dt = 1.0 / max(dt, 1e-6)
    rates = False
    for k in range(ctl.shape[0]):
        p = params[k]
        c = ctl[k]
        rates = rates or c == RATES
        is_vel = c == VEL
        is_att = c == ATT or c == RATES
        active = c == POS or is_vel or c == TAKEOFF or c == LAND or c == DESCEND
        e0, e1, e2 = pos_sp[k, 0] - pos[k, 0], pos_sp[k, 1] - pos[k, 1], pos_sp[k, 2] - pos[k, 2]
        # -- position → velocity
        if is_vel:
            vsp[0], vsp[1], vsp[2] = vel_cmd[k, 0], vel_cmd[k, 1], vel_cmd[k, 2]
        else:
            vsp[0] = p[XY_P] * e0 + vel_ff[k, 0]
            vsp[1] = p[XY_P] * e1 + vel_ff[k, 1]
            vsp[2] = p[Z_P] * e2 + vel_ff[k, 2]
        lim = min(math.inf if is_vel else speed_xy[k], p[XY_VEL_MAX])
        scale = min(1.0, lim / max(math.hypot(vsp[0], vsp[1]), 1e-9))
        vsp[0] *= scale
        vsp[1] *= scale
        up = p[TKO_SPEED] if c == TAKEOFF else p[Z_VEL_MAX_UP]
        dn = p[Z_VEL_MAX_DN]
        if c == LAND:
            h = home_z[k] - pos[k, 2]
            a1, a2 = p[LAND_ALT1], p[LAND_ALT2]
            frac = clip((h - a2) / max(a1 - a2, 1e-6), 0.0, 1.0)
            vsp[2] = p[LAND_SPEED] + frac * max(dn - p[LAND_SPEED], 0.0)
        elif c == DESCEND:
            vsp[2] = p[LAND_SPEED]
        vsp[2] = clip(vsp[2], -up, dn)
        # -- velocity → acceleration (PID, D on the measured acceleration)
        flying = armed[k] and not landed[k] and active
        integrate = armed[k] and active
        for i in range(3):
            kp = p[Z_VEL_P] if i == 2 else p[XY_VEL_P]
            ki = p[Z_VEL_I] if i == 2 else p[XY_VEL_I]
            kd = p[Z_VEL_D] if i == 2 else p[XY_VEL_D]
            verr = vsp[i] - vel[k, i]
            acc_meas = (vel[k, i] - prev_vel[k, i]) * inv_dt if flying else 0.0
            prev_vel[k, i] = vel[k, i]
            vi = vel_int[k, i] + verr * dt if integrate else 0.0
            if c == DESCEND and i < 2:
                vi = 0.0
            vi = clip(vi, -4.0, 4.0) if i == 2 else clip(vi, -3.0, 3.0)
            vel_int[k, i] = vi
            acc[i] = kp * verr + ki * vi - kd * acc_meas
        if c == DESCEND:  # no horizontal position or velocity to trust: level, the vertical loop only
            acc[0] = acc[1] = 0.0
        # -- acceleration → thrust vector (PX4: thr = acc·hover/g, z − hover), tilt limit
        tan_tilt = math.tan(math.radians(p[TILTMAX_AIR]))
        scale = min(1.0, G_MPS2 * tan_tilt / max(math.hypot(acc[0], acc[1]), 1e-9))
        acc[0] *= scale
        acc[1] *= scale
        hover = p[THR_HOVER]
        for i in range(3):
            thr[i] = acc[i] * (hover / G_MPS2)
        thr[2] = min(thr[2] - hover, -p[THR_MIN])  # always some upward thrust in flight
        # horizontal thrust limited so the tilt stays within MPC_TILTMAX_AIR
        scale = min(1.0, -thr[2] * tan_tilt / max(math.hypot(thr[0], thr[1]), 1e-9))
        thr[0] *= scale
        thr[1] *= scale
        mag = math.sqrt(thr[0] * thr[0] + thr[1] * thr[1] + thr[2] * thr[2])
        collective = clip(mag, p[THR_MIN], p[THR_MAX])
        inv_mag = 1.0 / max(mag, 1e-9)
        bzx, bzy, bzz = -thr[0] * inv_mag, -thr[1] * inv_mag, -thr[2] * inv_mag
        # -- yaw
        yaw = euler[k, 2]
        if yaw_auto[k] and math.hypot(e0, e1) > 2.0:
            yaw_sp[k] = math.atan2(e1, e0)
        target_yaw = att_cmd[k, 2] if is_att else yaw_sp[k]
        # the tilt is taken about the heading the vehicle has, not the one it turns to: the inner loops hold roll
        # and pitch angles and a yaw rate, so a roll/pitch made for the target would point the thrust elsewhere
        # while the yaw catches up (PX4 gives the thrust direction priority over yaw)
        # body x = y_C × body z (y_C: the heading's right-hand axis), body y = z × x
        sy, cy = math.sin(yaw), math.cos(yaw)
        bxx, bxy, bxz = cy * bzz, sy * bzz, -(sy * bzy + cy * bzx)
        nb = max(math.sqrt(bxx * bxx + bxy * bxy + bxz * bxz), 1e-9)
        bxx, bxy, bxz = bxx / nb, bxy / nb, bxz / nb
        roll = math.atan2(bzx * bxy - bzy * bxx, bzz)
        pitch = -math.asin(clip(bxz, -1.0, 1.0))
        if yawrate_cmd[k] != yawrate_cmd[k]:  # NaN: no yaw-rate command, follow the heading
            turn = (target_yaw - yaw + math.pi) % (2 * math.pi) - math.pi
            limit = math.radians(p[YAWRAUTO_MAX])
            yawrate = clip(p[YAW_P] * turn, -limit, limit)
        else:
            limit = math.radians(p[YAWRATE_MAX])
            yawrate = clip(yawrate_cmd[k], -limit, limit)
        # -- modes that bypass the cascade
        if is_att:
            roll, pitch, collective = att_cmd[k, 0], att_cmd[k, 1], thrust_cmd[k]
        ground = c == IDLE or c == SPOOLDOWN or (landed[k] and c != TAKEOFF and not is_att and not is_vel)
        preflight = c == TAKEOFF and landed[k]  # before lift-off: level, no horizontal correction on the ground
        if ground or preflight:
            roll = pitch = yawrate = 0.0
        if ground:
            collective = IDLE_THRUST
        if not armed[k]:
            collective = 0.0
        roll_out[k] = roll
        pitch_out[k] = pitch
        yawrate_out[k] = yawrate
        thrust_out[k] = collective
        # integrators of the rate loops: reset on the ground, run in the air
        i_trigger_out[k] = -1.0 if ground or preflight or not armed[k] else 0.0
    return rates
