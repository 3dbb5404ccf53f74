"""The EKF's compiled kernel (autopilot/ekf_kernel.py): its algebra against the dense textbook forms, row
independence (what makes sharding change no estimate), and its on-disk cache (a worker process does not compile).

The filter's behaviour in flight (accuracy, latency, loss, arming, GPS loss) is tests/test_estimator.py's.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from imflysim.autopilot import ekf_kernel
from imflysim.autopilot.ekf import AidingInputs, ImuDelta, NavigationEkf
from imflysim.autopilot.estimator import SensorInputs
from imflysim.frames import LocalFrame

FRAME = LocalFrame(32.5, 116.8, 80.0)


def _spd(rng: np.random.Generator, dim: int) -> np.ndarray:
    a = rng.normal(size=(dim, dim))
    return a @ a.T + dim * np.eye(dim)


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    r = np.empty((3, 3))
    ekf_kernel._rotation(q, r)
    return r


@pytest.mark.parametrize("dim", [15, 17])
def test_the_sparse_covariance_prediction_equals_the_dense_f_p_ft_plus_q(dim):
    rng = np.random.default_rng(7)
    cov, dt = _spd(rng, dim), 1 / 30
    dv_ned, r, q_density = rng.normal(size=3), _rotation(rng), rng.uniform(1e-6, 1e-2, dim)
    f = np.eye(dim)
    f[0:3, 3:6] = dt * np.eye(3)
    f[3:6, 6:9] = -np.array([[0, -dv_ned[2], dv_ned[1]], [dv_ned[2], 0, -dv_ned[0]], [-dv_ned[1], dv_ned[0], 0]])
    f[3:6, 9:12] = f[6:9, 12:15] = -r * dt
    dense = f @ cov @ f.T + np.diag(q_density * dt)
    out = cov.copy()
    ekf_kernel._predict_cov(out, dt, dv_ned, r, q_density)
    np.testing.assert_allclose(out, 0.5 * (dense + dense.T), rtol=1e-12, atol=1e-12)
    assert np.array_equal(out, out.T)


def test_a_scalar_update_equals_the_dense_kalman_update():
    rng = np.random.default_rng(3)
    dim = 17
    cov, dx = _spd(rng, dim), rng.normal(size=dim) * 0.1
    h = np.zeros(dim)
    h[[3, 4, 5, 15, 16]] = rng.normal(size=5)
    y, noise = 0.7, 1.4**2
    k = cov @ h / (h @ cov @ h + noise)
    want_dx = dx + k * (y - h @ dx)
    want_cov = cov - np.outer(k, h @ cov)
    got_cov, got_dx = cov.copy(), dx.copy()
    ekf_kernel._fuse_scalar(got_cov, got_dx, h, y, noise, np.empty(dim))
    np.testing.assert_allclose(got_cov, want_cov, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got_dx, want_dx, rtol=1e-12, atol=1e-12)
    direct = cov.copy(), dx.copy()
    ekf_kernel._fuse_state(direct[0], direct[1], 4, y, noise)
    e4 = np.zeros(dim)
    e4[4] = 1.0
    k4 = cov @ e4 / (cov[4, 4] + noise)
    np.testing.assert_allclose(direct[0], cov - np.outer(k4, e4 @ cov), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(direct[1], dx + k4 * (y - dx[4]), rtol=1e-12, atol=1e-12)


def _inputs(rng: np.random.Generator, n: int, time_s: float):
    """A level vehicle at rest near the origin with a fresh 3D fix, baro and magnetometer (noisy)."""
    dt = 1 / 30
    imu = ImuDelta(
        dtheta_rad=rng.normal(scale=1e-4, size=(n, 3)),
        dvel_mps=np.array([0.0, 0.0, -9.80665 * dt]) + rng.normal(scale=1e-3, size=(n, 3)),
        gyro_radps=rng.normal(scale=1e-3, size=(n, 3)),
        valid=np.ones(n, dtype=bool),
    )
    aid = AidingInputs(
        gps_fresh=np.ones(n, dtype=bool),
        gps_time_s=np.full(n, time_s),
        gps_ned_m=rng.normal(scale=0.5, size=(n, 3)),
        gps_vel_ned_mps=rng.normal(scale=0.1, size=(n, 3)),
        gps_eph_m=np.full(n, 1.5),
        gps_3d=np.ones(n, dtype=bool),
        baro_fresh=np.ones(n, dtype=bool),
        baro_alt_m=80.0 + rng.normal(scale=0.5, size=n),
        air_density_kgpm3=np.full(n, 1.2),
        mag_fresh=np.ones(n, dtype=bool),
        mag_body_gauss=np.array([0.3, 0.05, 0.4]) + rng.normal(scale=0.005, size=(n, 3)),
        declination_rad=np.full(n, -0.08),
        airspeed_fresh=np.ones(n, dtype=bool),
        indicated_airspeed_mps=np.full(n, 12.0) + rng.normal(scale=0.3, size=n),
    )
    return imu, aid


def _take(obj, rows):
    return type(obj)(**{k: v[rows] for k, v in vars(obj).items()})


@pytest.mark.parametrize("wind", [False, True])
def test_a_rows_estimate_does_not_depend_on_the_rows_beside_it(wind):
    """Row 2 of a five-vehicle filter and the same vehicle in a filter of its own agree bit for bit (the
    sharding and worker determinism tests rest on it)."""
    rng = np.random.default_rng(11)
    together = NavigationEkf(FRAME, 5, np.full(5, 0.2), 1 / 30, wind=wind)
    alone = NavigationEkf(FRAME, 1, np.full(1, 0.2), 1 / 30, wind=wind)
    for step in range(1, 90):
        t = step / 30
        imu, aid = _inputs(rng, 5, t - 0.2)
        together.step(t, 1 / 30, imu, aid)
        alone.step(t, 1 / 30, _take(imu, [2]), _take(aid, [2]))
    assert together.aligned.all() and together.converged.all()
    for name in ("p", "v", "q", "ba", "bg", "w", "cov", "euler", "rates"):
        assert np.array_equal(getattr(together, name)[2], getattr(alone, name)[0]), name


@pytest.mark.parametrize("wind", [False, True])
def test_the_estimators_path_steps_the_filter_as_the_input_objects_do(wind):
    """``step_sensors`` (the estimator's call: a group's ``SensorInputs`` as they come, no input objects built per
    step) leaves the filter's state bit for bit where ``step`` with ``ImuDelta`` and ``AidingInputs`` leaves it:
    fixes fresh or not, ground contact given or not (``None``: in the air)."""
    rng = np.random.default_rng(23)
    n = 4
    by_objects = NavigationEkf(FRAME, n, np.full(n, 0.2), 1 / 30, wind=wind)
    by_inputs = NavigationEkf(FRAME, n, np.full(n, 0.2), 1 / 30, wind=wind)
    for step in range(1, 120):
        t = step / 30
        imu, aid = _inputs(rng, n, t - 0.2)
        aid = AidingInputs(**{**vars(aid), "gps_fresh": rng.random(n) < 0.6, "mag_fresh": rng.random(n) < 0.5})
        contact = None if step % 3 == 0 else rng.random(n) < 0.5
        inputs = SensorInputs(
            imu.dtheta_rad, imu.dvel_mps, imu.gyro_radps, imu.valid, 1 / 30, aid.gps_fresh, aid.gps_time_s,
            np.full((n, 3), np.nan), aid.gps_vel_ned_mps, aid.gps_eph_m, aid.gps_3d, aid.baro_fresh, aid.baro_alt_m,
            aid.air_density_kgpm3, aid.mag_fresh, aid.mag_body_gauss, aid.declination_rad, aid.airspeed_fresh,
            aid.indicated_airspeed_mps,
        )  # fmt: skip
        by_objects.step(t, 1 / 30, imu, aid, contact)
        by_inputs.step_sensors(t, inputs, aid.gps_ned_m, contact)
        assert by_objects._head == by_inputs._head
    assert by_objects.aligned.all()
    for name in ("p", "v", "q", "ba", "bg", "w", "cov", "euler", "rates", "converged", "pos_valid", "rest_s",
                 "fake_active", "last_gps_s", "_buf_p", "_buf_v", "_buf_t"):  # fmt: skip
        assert getattr(by_objects, name).tobytes() == getattr(by_inputs, name).tobytes(), name


def test_an_input_not_as_the_kernel_takes_it_is_a_clear_error_that_changes_nothing():
    """``step_sensors`` passes the inputs as they come (no conversion per step, ``EKF_STEP_SIGNATURE``): an input
    of another type, a read-only or a non-contiguous one is a ``TypeError`` naming it, and the filter is as it was;
    ``step`` (the input objects) converts such arrays and steps as with C-contiguous writable ones, bit for bit."""
    rng = np.random.default_rng(31)
    n = 3
    ekf = NavigationEkf(FRAME, n, np.full(n, 0.2), 1 / 30)
    imu, aid = _inputs(rng, n, 0.0)
    good = SensorInputs(
        imu.dtheta_rad, imu.dvel_mps, imu.gyro_radps, imu.valid, 1 / 30, aid.gps_fresh, aid.gps_time_s,
        np.full((n, 3), np.nan), aid.gps_vel_ned_mps, aid.gps_eph_m, aid.gps_3d, aid.baro_fresh, aid.baro_alt_m,
        aid.air_density_kgpm3, aid.mag_fresh, aid.mag_body_gauss, aid.declination_rad, aid.airspeed_fresh,
        aid.indicated_airspeed_mps,
    )  # fmt: skip
    read_only = aid.baro_alt_m.copy()
    read_only.flags.writeable = False
    before = {name: getattr(ekf, name).tobytes() for name in ("p", "v", "q", "cov", "force_lp", "_buf_t")}
    for name, bad in (
        ("gps_eph_m", aid.gps_eph_m.astype(np.float32)),
        ("baro_alt_m", read_only),
        ("mag_body_gauss", np.asfortranarray(np.repeat(aid.mag_body_gauss, 2, axis=1))[:, ::2]),
        ("imu_valid", imu.valid.astype(np.int8)),
    ):
        with pytest.raises(TypeError, match=name):
            ekf.step_sensors(1 / 30, SensorInputs(**{**vars(good), name: bad}), aid.gps_ned_m)
    with pytest.raises(TypeError, match="on_ground"):
        ekf.step_sensors(1 / 30, good, aid.gps_ned_m, np.zeros(n, dtype=np.float64))
    assert {name: getattr(ekf, name).tobytes() for name in before} == before and ekf.time_s == 0.0
    # the input objects' path takes them all (converted) and steps as the arrays the kernel takes would
    odd = NavigationEkf(FRAME, n, np.full(n, 0.2), 1 / 30)
    plain = NavigationEkf(FRAME, n, np.full(n, 0.2), 1 / 30)
    for step in range(1, 40):
        t = step / 30
        imu, aid = _inputs(rng, n, t - 0.2)
        frozen = AidingInputs(**{**vars(aid), "baro_alt_m": aid.baro_alt_m.copy()})
        frozen.baro_alt_m.flags.writeable = False
        strided = ImuDelta(np.repeat(imu.dtheta_rad, 2, axis=1)[:, ::2], imu.dvel_mps, imu.gyro_radps, imu.valid)
        odd.step(t, 1 / 30, strided, frozen)
        plain.step(t, 1 / 30, imu, aid)
    for name in ("p", "v", "q", "cov", "euler", "converged"):
        assert getattr(odd, name).tobytes() == getattr(plain, name).tobytes(), name


def test_the_ground_constraint_leaves_an_aided_row_alone():
    """With GPS fused, the land detector's ground contact changes nothing, bit for bit: PX4 fuses the fake
    position and zero velocity only without horizontal aiding (docs/autopilot.md, "GPS loss on the ground")."""
    rng = np.random.default_rng(5)
    air = NavigationEkf(FRAME, 3, np.full(3, 0.2), 1 / 30)
    ground = NavigationEkf(FRAME, 3, np.full(3, 0.2), 1 / 30)
    for step in range(1, 240):
        t = step / 30
        imu, aid = _inputs(rng, 3, t - 0.2)
        air.step(t, 1 / 30, imu, aid)
        ground.step(t, 1 / 30, imu, aid, on_ground=np.array([False, True, True]))
    assert ground.aligned.all() and (ground.rest_s[1:] > 5.0).all(), "rows 1 and 2 were at rest on the ground"
    for name in ("p", "v", "q", "ba", "bg", "cov"):
        assert np.array_equal(getattr(air, name), getattr(ground, name)), name
    assert not ground.fake_active.any()


_CACHE_PROBE = """
from imflysim.autopilot.ekf_kernel import ekf_status, ekf_step
from imflysim.autopilot.multicopter_kernel import position_control
from imflysim.autopilot.battery_kernel import battery_step
from imflysim.autopilot.estimate_kernel import ekf_estimate, fixes_ned, truth_estimate
from imflysim.autopilot.group_kernel import land_detector, quiet, watch_step
from imflysim.autopilot.table_kernel import status_moving
from imflysim.bench import bench_scenario
from imflysim.sim.simulation import Simulation
sim = Simulation(bench_scenario(2, "imfly_quad", sensors=True))
for _ in range(40):
    sim.step()
for kernel in (ekf_step, ekf_status, position_control, battery_step, ekf_estimate, fixes_ned, land_detector, quiet,
               watch_step, status_moving, truth_estimate):
    print(sum(kernel.stats.cache_hits.values()), sum(kernel.stats.cache_misses.values()))
"""


@pytest.mark.slow
def test_setup_compiles_the_kernels_a_simulation_then_loads_from_the_cache(tmp_path):
    """``python -m imflysim.autopilot.kernels`` (what ``make setup`` and the Docker image run) compiles every
    kernel for the argument types the simulation passes: a simulation started after it (a worker process, a
    test run) loads each kernel from numba's disk cache and compiles none. The cache is whatever
    NUMBA_CACHE_DIR names (it comes before the cache beside the sources: CI, read-only trees)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    subprocess.run([sys.executable, "-m", "imflysim.autopilot.kernels"], env=env, check=True, capture_output=True)
    out = subprocess.run([sys.executable, "-c", _CACHE_PROBE], env=env, capture_output=True, text=True, check=True)
    counts = [tuple(int(x) for x in line.split()) for line in out.stdout.split("\n") if line.strip()]
    assert len(counts) == 11 and all(hits >= 1 and misses == 0 for hits, misses in counts), counts
