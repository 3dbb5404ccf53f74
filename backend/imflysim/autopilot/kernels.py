"""The autopilot's compiled kernels, compiled ahead: ``python -m imflysim.autopilot.kernels`` (``make setup`` runs it).

The EKF (:mod:`~imflysim.autopilot.ekf_kernel`) and its estimate (:mod:`~imflysim.autopilot.estimate_kernel`), the
group's checks and watches (:mod:`~imflysim.autopilot.group_kernel`), the snapshot's autopilot columns
(:mod:`~imflysim.autopilot.table_kernel`), the multicopter outer loops
(:mod:`~imflysim.autopilot.multicopter_kernel`) and the battery (:mod:`~imflysim.autopilot.battery_kernel`) are
numba functions with ``cache=True``: the first process
that calls one compiles it (tens of seconds of CPU, docs/benchmarks.md §9) and writes it to numba's disk
cache, every later process (a worker, a test run) loads it in well under a second. :func:`compile_all`
calls each once on a small input of the types the simulation passes, so that cost is paid at setup,
not by the first simulation or test. Prints the seconds each took (a cache hit is the short one).
"""

from __future__ import annotations

import time

import numpy as np

from imflysim.autopilot import estimate_kernel, group_kernel, multicopter_kernel, table_kernel
from imflysim.autopilot.battery import BatteryBank
from imflysim.autopilot.ekf import AidingInputs, ImuDelta, NavigationEkf
from imflysim.autopilot.estimator import EkfEstimator, TruthEstimator
from imflysim.frames import LocalFrame
from imflysim.physics.fdm import STATE_FIELDS


def _ekf_once() -> None:
    n = 2
    ekf = NavigationEkf(LocalFrame(0.0, 0.0, 0.0), n, np.zeros(n), 1 / 30)
    z, yes, no, nan = np.zeros((n, 3)), np.ones(n, dtype=bool), np.zeros(n, dtype=bool), np.full(n, np.nan)
    ekf.step(
        1 / 30,
        1 / 30,
        ImuDelta(z, z, z, yes),
        AidingInputs(no, nan, z, z, nan, no, no, nan, np.ones(n), no, z, np.zeros(n), no, nan),
        yes,
    )
    ekf.align_at(np.array([0]), z[:1], z[:1], z[:1], np.zeros(1), np.zeros((1, 2)), 1 / 15)  # a restarted shard's


def _estimate_once() -> None:
    n = 2
    frame = LocalFrame(0.0, 0.0, 0.0)
    estimate_kernel.fixes_ned(
        np.zeros((n, 3)), np.ones(n, dtype=bool), np.array(frame.ecef_origin_m), np.array(frame.ecef_to_ned_rows)
    )
    EkfEstimator(LocalFrame(0.0, 0.0, 0.0), np.zeros(n), 1 / 30, np.zeros(n, dtype=bool)).estimate(
        np.zeros((n, len(STATE_FIELDS))), 1 / 30
    )
    TruthEstimator(frame).estimate(np.zeros((n, len(STATE_FIELDS))), 1 / 30)


def _group_once() -> None:
    n = 2
    f1, f2, f3, b = np.zeros(n), np.zeros((n, 2)), np.zeros((n, 3)), np.zeros(n, dtype=bool)
    group_kernel.quiet(b, b, b, b, b, b, b, b, b, b, b, b)
    group_kernel.land_detector(
        1 / 30, np.ones((n, len(multicopter_kernel.PARAM_COLUMNS))), np.zeros(n, dtype=np.int8), f3, b, b, f1, b.copy()
    )
    group_kernel.watch_step(
        1 / 30, f3, f1, f1, b, b, b, b, b, f1, b, f3, f1, f1, f1, f1, f1, f1, b, b, f1, f2, b, f1, f1, b, f1, f1, f1,
        b.copy(), f1.copy(), f1.copy(), f1.copy(), b.copy(),
    )  # fmt: skip


def _tables_once() -> None:
    n = 2
    f1, b = np.zeros(n), np.zeros(n, dtype=bool)
    table_kernel.status_moving(b, b, f1, f1, f1, f1, f1)


def _multicopter_once() -> None:
    n = 2
    f1, f3, b = np.zeros(n), np.zeros((n, 3)), np.zeros(n, dtype=bool)
    params = np.ones((n, len(multicopter_kernel.PARAM_COLUMNS)))
    out = np.zeros((5, n))
    multicopter_kernel.position_control(
        1 / 30, params, np.zeros(n, dtype=np.int8), b, b, f1, f3, f3, f3, f3, f3, f3, f1, b, f1, f3, f1,
        f1.copy(), f3.copy(), f3.copy(), *out,
    )  # fmt: skip


def _battery_once() -> None:
    BatteryBank(2, True).update(np.zeros((2, 4)), np.zeros(2, dtype=bool), 1 / 30)


def compile_all() -> dict[str, float]:
    """Compile (or load from the cache) every kernel; seconds each took."""
    took = {}
    for name, call in (
        ("ekf", _ekf_once),
        ("estimate", _estimate_once),
        ("group", _group_once),
        ("tables", _tables_once),
        ("multicopter", _multicopter_once),
        ("battery", _battery_once),
    ):
        t0 = time.perf_counter()
        call()
        took[name] = time.perf_counter() - t0
    return took


if __name__ == "__main__":
    for kernel, seconds in compile_all().items():
        print(f"{kernel} kernel ready in {seconds:.2f} s")
