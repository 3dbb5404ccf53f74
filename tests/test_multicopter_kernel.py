"""The multicopter outer loops' compiled kernel (autopilot/multicopter_kernel.py) on random states: PX4's limits
hold for every vehicle and control kind, and a row's setpoints do not depend on the rows beside it.

Flights under these loops (missions, offboard, landing, the position-loss failsafe) are the autopilot tests'.
"""

from __future__ import annotations

import math

import numpy as np

from imflysim.autopilot import multicopter_kernel as K
from imflysim.autopilot.params import ParamStore


def _params(n: int) -> np.ndarray:
    p = ParamStore("multicopter", "imfly_quad")
    return np.tile([p[name] for name in K.PARAM_COLUMNS], (n, 1))


def _case(n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "dt": 1 / 30,
        "params": _params(n),
        "ctl": rng.integers(0, 9, n).astype(np.int8),
        "armed": rng.random(n) < 0.8,
        "landed": rng.random(n) < 0.3,
        "home_z": rng.normal(size=n),
        "pos": rng.normal(scale=50.0, size=(n, 3)),
        "vel": rng.normal(scale=5.0, size=(n, 3)),
        "euler": rng.uniform(-math.pi, math.pi, (n, 3)) * [0.2, 0.2, 1.0],
        "pos_sp": rng.normal(scale=50.0, size=(n, 3)),
        "vel_ff": rng.normal(size=(n, 3)),
        "vel_cmd": rng.normal(scale=8.0, size=(n, 3)),
        "speed_xy": rng.uniform(1, 15, n),
        "yaw_auto": rng.random(n) < 0.5,
        "yawrate_cmd": np.where(rng.random(n) < 0.3, rng.normal(scale=3.0, size=n), np.nan),
        "att_cmd": rng.normal(scale=0.3, size=(n, 3)),
        "thrust_cmd": rng.uniform(0, 1, n),
        "yaw_sp": rng.uniform(-math.pi, math.pi, n),
        "vel_int": rng.normal(size=(n, 3)),
        "prev_vel": rng.normal(scale=5.0, size=(n, 3)),
    }


def _run(case: dict) -> np.ndarray:
    n = len(case["ctl"])
    out = np.zeros((5, n))
    K.position_control(*case.values(), *out)
    return out


def test_the_setpoints_keep_px4s_limits_for_every_control_kind():
    n = 400
    case = _case(n, 5)
    roll, pitch, yawrate, thrust, trigger = _run(case)
    p = _params(1)[0]
    ctl, armed, landed = case["ctl"], case["armed"], case["landed"]
    cascade = armed & ~landed & np.isin(ctl, [K.POS, K.VEL, K.TAKEOFF, K.LAND, K.DESCEND])
    assert cascade.sum() > 50
    tilt = np.arccos(np.cos(roll) * np.cos(pitch))
    assert np.all(tilt[cascade] <= math.radians(p[K.TILTMAX_AIR]) + 1e-9)
    assert np.all((thrust[cascade] >= p[K.THR_MIN]) & (thrust[cascade] <= p[K.THR_MAX]))
    following = cascade & np.isnan(case["yawrate_cmd"])
    assert np.all(np.abs(yawrate[following]) <= math.radians(p[K.YAWRAUTO_MAX]) + 1e-12)
    commanded = cascade & ~np.isnan(case["yawrate_cmd"])
    assert np.all(np.abs(yawrate[commanded]) <= math.radians(p[K.YAWRATE_MAX]) + 1e-12)
    ground = armed & np.isin(ctl, [K.IDLE, K.SPOOLDOWN])
    assert np.all(thrust[ground] == K.IDLE_THRUST) and np.all(roll[ground] == 0) and np.all(pitch[ground] == 0)
    assert np.all(thrust[~armed] == 0.0) and np.all(trigger[~armed] == -1.0)
    attitude = armed & ~landed & np.isin(ctl, [K.ATT, K.RATES])
    assert np.array_equal(roll[attitude], case["att_cmd"][attitude, 0])
    assert np.array_equal(thrust[attitude], case["thrust_cmd"][attitude])
    descend = cascade & (ctl == K.DESCEND)
    assert np.all(case["vel_int"][descend, :2] == 0.0)  # level: no horizontal integrator in the failsafe
    assert np.all(np.abs(case["vel_int"][:, :2]) <= 3.0) and np.all(np.abs(case["vel_int"][:, 2]) <= 4.0)
    assert np.array_equal(case["prev_vel"], case["vel"])


def test_a_rows_setpoints_do_not_depend_on_the_rows_beside_it():
    together = _case(50, 9)
    alone = {k: (v if k == "dt" else v[17:18].copy()) for k, v in together.items()}
    a, b = _run(together), _run(alone)
    assert np.array_equal(a[:, 17], b[:, 0])
    for name in ("yaw_sp", "vel_int", "prev_vel"):
        assert np.array_equal(together[name][17], alone[name][0]), name
