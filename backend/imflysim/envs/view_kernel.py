"""What the agents see and earn at a snapshot, as compiled kernels (numba): the arithmetic of ``Flight.look``.

- :func:`project` — the true positions of some nodes and the estimated positions of the agents in the scenario
  frame: :meth:`imflysim.frames.LocalFrame.ned` of the snapshot's rows (``estimate_kernel.ned_at``, the
  autopilot's projection of its GPS fixes), into one (m + k, 3) array.
- :func:`score_and_observe` — each agent's distance to its reference, its reward (``envs/tasks.py``) and its
  observation row (``envs/observations.py``: the estimate, the reference relative to it, the sensor columns, NaN to
  0 and everything into ±``limit``), float32.

``Flight.look`` of one agent was ≈ 60 numpy calls (fancy indexing, concatenations, the projection's ufuncs, the
stack, the norm, the observation's assembly, its clip and mask), numpy's fixed cost per call on one or two points
(docs/benchmarks.md §17, "The environment's own part"). These are the same operations in the same order, with
``math``'s functions where numpy's ufuncs were (the same libm: tests/test_env_view_kernel.py compares the bytes with
the numpy code). Cached on disk and holding the GIL, as the autopilot's kernels are.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from imflysim.autopilot.estimate_kernel import ned_at

_T = numba.types
_F1, _F2 = _T.Array(_T.float64, 1, "A", readonly=True), _T.Array(_T.float64, 2, "A", readonly=True)
_B1, _I1 = _T.Array(_T.bool_, 1, "A", readonly=True), _T.Array(_T.intp, 1, "A", readonly=True)
"""One signature per kernel, of read-only arrays of any layout: it takes the snapshot's (read-only) columns and the
environment's own (writable) arrays alike, so no call compiles a new specialisation in the middle of a run."""


@numba.njit(cache=True)
def _project(
    states, truth_rows, lat_col, lon_col, alt_col, est_lat_deg, est_lon_deg, est_alt_m, agent_rows, ecef0, rot
):
    """:func:`project`'s arithmetic (also :func:`look_waypoints`')."""
    m = truth_rows.shape[0]
    k = agent_rows.shape[0] if est_lat_deg.shape[0] else 0
    out = np.empty((m + k, 3))
    for j in range(m):
        r = truth_rows[j]
        ned_at(states[r, lat_col], states[r, lon_col], states[r, alt_col], ecef0, rot, out[j])
    for j in range(k):
        r = agent_rows[j]
        ned_at(est_lat_deg[r], est_lon_deg[r], est_alt_m[r], ecef0, rot, out[m + j])
    return out


@numba.njit(cache=True)
def _score_and_observe(
    agents_ned_m, ref_ned_m, ref_vel_ned_mps, signs, crashed, crash_penalty, dt_s, has_estimate, est_ned_m,
    est_vel_ned_mps, est_euler_rad, agent_rows, sensor_rows, limit,
):  # fmt: skip
    """:func:`score_and_observe`'s arithmetic (also :func:`look_waypoints`')."""
    k = agents_ned_m.shape[0]
    width = 14 + sensor_rows.shape[1]
    distance, reward = np.empty(k), np.empty(k)
    obs = np.empty((k, width), np.float32)
    row = np.empty(width)
    for j in range(k):
        d0 = ref_ned_m[j, 0] - agents_ned_m[j, 0]
        d1 = ref_ned_m[j, 1] - agents_ned_m[j, 1]
        d2 = ref_ned_m[j, 2] - agents_ned_m[j, 2]
        distance[j] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)  # np.linalg.norm's sum of squares, in its order
        reward[j] = signs[j] * distance[j] * dt_s - (crash_penalty if crashed[j] else 0.0)
        if has_estimate:
            r = agent_rows[j]
            row[0], row[1], row[2] = est_vel_ned_mps[r, 0], est_vel_ned_mps[r, 1], est_vel_ned_mps[r, 2]
            row[3], row[4] = est_euler_rad[r, 0], est_euler_rad[r, 1]
            row[5], row[6] = math.sin(est_euler_rad[r, 2]), math.cos(est_euler_rad[r, 2])
            row[7] = -est_ned_m[j, 2]
        else:
            row[0:8] = 0.0
        for c in range(3):
            row[8 + c] = ref_ned_m[j, c] - est_ned_m[j, c]
            row[11 + c] = ref_vel_ned_mps[j, c]
        for c in range(sensor_rows.shape[1]):
            row[14 + c] = sensor_rows[j, c]
        for c in range(width):  # NaN → 0, everything into ±limit (infinities to the limits), then float32
            v = row[c]
            if v != v:
                v = 0.0
            elif v < -limit:
                v = -limit
            elif v > limit:
                v = limit
            obs[j, c] = v
    return distance, reward, obs


@numba.njit(_T.float64[:, :](_F2, _I1, _T.intp, _T.intp, _T.intp, _F1, _F1, _F1, _I1, _F1, _F2), cache=True)
def project(
    states: np.ndarray,
    truth_rows: np.ndarray,
    lat_col: int,
    lon_col: int,
    alt_col: int,
    est_lat_deg: np.ndarray,
    est_lon_deg: np.ndarray,
    est_alt_m: np.ndarray,
    agent_rows: np.ndarray,
    ecef0: np.ndarray,
    rot: np.ndarray,
) -> np.ndarray:
    """(m + k, 3): the true positions of ``truth_rows`` (their ``states`` rows), then the estimated positions of
    ``agent_rows`` (the estimate table's columns; none when those are empty), in the frame of origin ``ecef0`` and
    ECEF → NED rotation ``rot``."""
    return _project(states, truth_rows, lat_col, lon_col, alt_col, est_lat_deg, est_lon_deg, est_alt_m, agent_rows,
                    ecef0, rot)  # fmt: skip


@numba.njit(
    _T.Tuple((_T.float64[:], _T.float64[:], _T.float32[:, :]))(
        _F2, _F2, _F2, _F1, _B1, _T.float64, _T.float64, _T.boolean, _F2, _F2, _F2, _I1, _F2, _T.float64
    ),
    cache=True,
)
def score_and_observe(
    agents_ned_m: np.ndarray,
    ref_ned_m: np.ndarray,
    ref_vel_ned_mps: np.ndarray,
    signs: np.ndarray,
    crashed: np.ndarray,
    crash_penalty: float,
    dt_s: float,
    has_estimate: bool,
    est_ned_m: np.ndarray,
    est_vel_ned_mps: np.ndarray,
    est_euler_rad: np.ndarray,
    agent_rows: np.ndarray,
    sensor_rows: np.ndarray,
    limit: float,
):
    """(distance (k,), reward (k,), observations (k, 14 + sensor columns) float32) of the agents: ``agents_ned_m``
    their true positions, ``est_ned_m`` their estimated ones (NaN without an estimate), the estimate table's
    velocity and Euler columns indexed by ``agent_rows``, ``sensor_rows`` the sensor columns to append (k, s)."""
    return _score_and_observe(
        agents_ned_m, ref_ned_m, ref_vel_ned_mps, signs, crashed, crash_penalty, dt_s, has_estimate, est_ned_m,
        est_vel_ned_mps, est_euler_rad, agent_rows, sensor_rows, limit,
    )  # fmt: skip


@numba.njit(
    _T.Tuple((_T.float64[:], _T.float64[:], _T.float32[:, :], _T.boolean[:], _T.float64[:, :]))(
        _F2, _I1, _T.intp, _T.intp, _T.intp, _F1, _F1, _F1, _F1, _F2, _F2, _F2, _F1,
        _T.Array(_T.int8, 1, "A", readonly=True), _T.int64, _T.float64, _T.float64, _F2, _F2, _F2, _T.float64,
    ),
    cache=True,
)  # fmt: skip
def look_waypoints(
    states: np.ndarray,
    agent_rows: np.ndarray,
    lat_col: int,
    lon_col: int,
    alt_col: int,
    est_lat_deg: np.ndarray,
    est_lon_deg: np.ndarray,
    est_alt_m: np.ndarray,
    ecef0: np.ndarray,
    rot: np.ndarray,
    targets_ned_m: np.ndarray,
    still: np.ndarray,
    signs: np.ndarray,
    status: np.ndarray,
    active: int,
    crash_penalty: float,
    dt_s: float,
    est_vel_ned_mps: np.ndarray,
    est_euler_rad: np.ndarray,
    sensor_rows: np.ndarray,
    limit: float,
):
    """``Flight.look`` when every reference is a waypoint (no other node's position needed): :func:`project` of the
    agents' truth and estimates, each agent crashed (``status`` not ``active``), then :func:`score_and_observe` with
    ``targets_ned_m`` and the waypoints' velocity ``still`` (zeros), in one call: (distance, reward, observations,
    crashed, the agents' true positions). No estimate: ``est_lat_deg`` empty (the observation's estimate columns 0)."""
    ned = _project(states, agent_rows, lat_col, lon_col, alt_col, est_lat_deg, est_lon_deg, est_alt_m, agent_rows,
                   ecef0, rot)  # fmt: skip
    k = agent_rows.shape[0]
    crashed = np.empty(k, dtype=np.bool_)
    for j in range(k):
        crashed[j] = status[agent_rows[j]] != active
    has_estimate = est_lat_deg.shape[0] > 0
    truth = ned[:k]
    est = ned[k:] if has_estimate else np.full((k, 3), np.nan)
    distance, reward, obs = _score_and_observe(
        truth, targets_ned_m, still, signs, crashed, crash_penalty, dt_s, has_estimate, est, est_vel_ned_mps,
        est_euler_rad, agent_rows, sensor_rows, limit,
    )  # fmt: skip
    return distance, reward, obs, crashed, truth
