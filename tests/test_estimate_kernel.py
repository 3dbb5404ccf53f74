"""The EKF estimate's compiled assembly (autopilot/estimate_kernel.py) against the numpy formulas it replaced, bit
for bit: the geodetic conversion against ``frames.ecef_to_geodetic`` and the whole estimate against the numpy code
of ``EkfEstimator.estimate`` before the kernel (commit 9cc672d)."""

from __future__ import annotations

import numpy as np
import pytest

from imflysim.autopilot.estimate_kernel import ELLIPSOID_CONSTANTS, ecef_to_geodetic_at, fixes_ned
from imflysim.autopilot.estimator import EkfEstimator, SensorInputs
from imflysim.frames import LocalFrame, ecef_to_geodetic
from imflysim.physics.fdm import FIELD_INDEX, STATE_FIELDS

_F = FIELD_INDEX


def test_the_geodetic_conversion_gives_ecef_to_geodetics_bits():
    rng = np.random.default_rng(3)
    frame = LocalFrame(32.568, 116.785, 25.0)
    ned = rng.normal(0.0, 1.0, (4000, 3)) * rng.choice([1.0, 100.0, 1e4, 1e6], (4000, 1))
    # the frame's ECEF points, and the special places: the axis, the poles, the centre, inside the Earth, far out
    a, b = ELLIPSOID_CONSTANTS[0], ELLIPSOID_CONSTANTS[1]
    points = [
        (0.0, 0.0, 0.0), (0.0, 0.0, b), (0.0, 0.0, -b), (1e-9, 0.0, b + 5.0), (a, 0.0, 0.0), (0.0, -a, 0.0),
        (1000.0, 2000.0, 3000.0), (4e7, -3e7, 2e7), (a * 0.5, a * 0.5, 1e-9), (np.nan, 0.0, 0.0),
    ]  # fmt: skip
    (r0, r1, r2), (s0, s1, s2), (t0, t1, t2) = frame._rows
    x0, y0, z0 = frame._ecef
    for north, east, down in ned:
        points.append((x0 + r0 * north + s0 * east + t0 * down, y0 + r1 * north + s1 * east + t1 * down,
                       z0 + r2 * north + s2 * east + t2 * down))  # fmt: skip
    pts = np.array(points)
    lat, lon, alt = ecef_to_geodetic(pts[:, 0], pts[:, 1], pts[:, 2])
    got = np.array([ecef_to_geodetic_at(px, py, pz, *ELLIPSOID_CONSTANTS) for px, py, pz in pts])
    assert got[:, 0].tobytes() == np.asarray(lat).tobytes()
    assert got[:, 1].tobytes() == np.asarray(lon).tobytes()
    assert got[:, 2].tobytes() == np.asarray(alt).tobytes()


def test_the_fixes_projection_gives_local_frame_neds_bits():
    """``fixes_ned`` against ``LocalFrame.ned`` (its numpy ufuncs and compiled sums): every row when a fix is fresh,
    the fixes as they are when none is (the filter reads fresh rows only)."""
    rng = np.random.default_rng(8)
    frame = LocalFrame(32.568, 116.785, 25.0)
    ecef0, rot = np.array(frame._ecef), np.array(frame._rows)
    for n in (1, 3, 200):
        lla = np.stack(
            [32.568 + rng.normal(0.0, 0.05, n), 116.785 + rng.normal(0.0, 0.05, n), rng.uniform(-50.0, 3000.0, n)],
            axis=1,
        )
        lla[rng.random(n) < 0.1] = np.nan  # no fix
        want = np.stack(frame.ned(lla[:, 0], lla[:, 1], lla[:, 2]), axis=1)
        fresh = rng.random(n) < 0.5
        fresh[0] = True
        assert fixes_ned(lla, fresh, ecef0, rot).tobytes() == want.tobytes()
        assert fixes_ned(lla, np.zeros(n, dtype=bool), ecef0, rot).tobytes() == lla.tobytes()


def _numpy_estimate(est: EkfEstimator, states: np.ndarray, time_s: float, inputs: SensorInputs | None):
    """The numpy assembly of ``EkfEstimator.estimate`` after the filter's step (commit 9cc672d): the new values
    of (lat, lon, alt, pos, vel, euler, rates, airspeed, agl, valid, pos_valid, initialised), the airspeed memory
    and the terrain datum. ``est``'s own memory is not touched."""
    ekf, n = est.ekf, len(states)
    airspeed_mps, datum = est.airspeed_mps.copy(), est.terrain_datum_m.copy()
    on_ground = states[:, _F["on_ground"]] > 0.5
    alt_amsl_m, agl_m = states[:, _F["alt_amsl_m"]], states[:, _F["alt_agl_m"]]
    if inputs is not None:
        fresh_air = inputs.airspeed_fresh & np.isfinite(inputs.indicated_airspeed_mps)
        airspeed_mps = np.where(fresh_air, inputs.indicated_airspeed_mps, airspeed_mps)
        has_air = np.isfinite(inputs.indicated_airspeed_mps)
    else:
        has_air = np.zeros(n, dtype=bool)
    aligned_now = ekf.aligned & (ekf.aligned_s == time_s) & on_ground
    if aligned_now.any():
        datum = np.where(aligned_now, ekf.altitude_amsl_m() - alt_amsl_m, datum)
    pos = ekf.p.copy()
    lat, lon, alt = (np.asarray(c, dtype=float).reshape(n) for c in est.frame.geodetic(pos[:, 0], pos[:, 1], pos[:, 2]))
    ground = alt_amsl_m - agl_m + datum
    airspeed = np.where(has_air, airspeed_mps, np.hypot(ekf.v[:, 0], ekf.v[:, 1]))
    # the position deviations (Fleet._whole_estimate_table's numpy formulas at commit 9cc672d)
    d = np.diagonal(ekf.cov, axis1=1, axis2=2)
    h_std = np.where(est.use_truth, 0.0, np.sqrt(d[:, 0] + d[:, 1]))
    v_std = np.where(est.use_truth, 0.0, np.sqrt(d[:, 2]))
    values = (lat, lon, alt, pos, ekf.v.copy(), ekf.euler.copy(), ekf.rates.copy(), airspeed, alt - ground,
              ekf.converged.copy(), ekf.pos_valid.copy(), ekf.aligned.copy(), h_std, v_std)  # fmt: skip
    return values, airspeed_mps, datum


def _inputs(rng, n: int) -> SensorInputs:
    z3, z1, no = np.zeros((n, 3)), np.zeros(n), np.zeros(n, dtype=bool)
    ias = rng.uniform(0.0, 30.0, n)
    ias[rng.random(n) < 0.3] = np.nan  # no airspeed sensor on those rows
    return SensorInputs(
        z3, z3, z3, no, 1 / 30, no, z1, np.full((n, 3), np.nan), z3, z1, no, no, z1, np.ones(n), no, z3, z1,
        rng.random(n) < 0.5, ias,
    )  # fmt: skip


@pytest.mark.parametrize("n", [1, 3, 40])
def test_the_estimate_gives_the_numpy_assemblys_bits(n):
    rng = np.random.default_rng(n)
    frame = LocalFrame(32.568, 116.785, 25.0)
    est = EkfEstimator(frame, np.zeros(n), 1 / 30, np.zeros(n, dtype=bool), wind=True)
    ekf = est.ekf
    names = ("lat", "lon", "alt", "pos", "vel", "euler", "rates", "airspeed", "agl", "valid", "pos_valid", "aligned",
             "pos_h_std_m", "pos_v_std_m")  # fmt: skip
    for step in range(60):
        time_s = (step + 1) / 30
        states = np.zeros((n, len(STATE_FIELDS)))
        states[:, _F["alt_amsl_m"]] = rng.uniform(20.0, 200.0, n)
        states[:, _F["alt_agl_m"]] = rng.uniform(0.0, 150.0, n)
        states[:, _F["on_ground"]] = rng.random(n) < 0.4
        # the filter's state as the kernel left it: positions near and far, some rows aligned this very step
        ekf.p[:] = rng.normal(0.0, 1.0, (n, 3)) * rng.choice([1.0, 300.0, 3e4], (n, 1))
        ekf.v[:] = rng.normal(0.0, 8.0, (n, 3))
        ekf.euler[:] = rng.uniform(-3.0, 3.0, (n, 3))
        ekf.rates[:] = rng.normal(0.0, 0.5, (n, 3))
        ekf.aligned[:] = rng.random(n) < 0.8
        ekf.aligned_s[:] = np.where(rng.random(n) < 0.3, time_s, 0.5)
        ekf.converged[:] = rng.random(n) < 0.5
        ekf.pos_valid[:] = rng.random(n) < 0.5
        ekf.cov[:] = rng.uniform(0.0, 30.0, ekf.cov.shape)
        ekf.cov[rng.random(n) < 0.1, 2, 2] = np.inf
        est.use_truth[:] = rng.random(n) < 0.3  # (their deviations are 0; the override needs some_truth, not set here)
        inputs = None if step % 7 == 3 else _inputs(rng, n)
        want, want_air, want_datum = _numpy_estimate(est, states, time_s, inputs)
        # what estimate() runs after the filter's step (the step itself is ekf_kernel's, tested on its own)
        ekf.step_sensors = lambda *args, **kwargs: None  # type: ignore[method-assign]
        ekf.refresh = lambda *args, **kwargs: None  # type: ignore[method-assign]
        got = est.estimate(states, time_s, inputs)
        values = (got.lat_deg, got.lon_deg, got.alt_amsl_m, got.pos, got.vel, got.euler, got.rates, got.airspeed,
                  got.agl, got.valid, got.pos_valid, got.initialised, got.pos_h_std_m, got.pos_v_std_m)  # fmt: skip
        for name, w, g in zip(names, want, values):
            assert g.dtype == w.dtype and g.shape == w.shape, name
            assert g.tobytes() == w.tobytes(), (name, step)
        assert est.airspeed_mps.tobytes() == want_air.tobytes()
        assert est.terrain_datum_m.tobytes() == want_datum.tobytes()
        assert got.pos is not ekf.p and got.valid is not ekf.converged  # copies: the filter's next step moves on
        assert all(v.flags.c_contiguous and v.flags.writeable for v in values)  # as the group's kernels take them


@pytest.mark.parametrize("n", [1, 3, 60])
def test_ground_truths_estimate_gives_the_numpy_codes_bits(n):
    """``TruthEstimator.estimate`` (one kernel: ``truth_estimate``) against its numpy code at commit b0bb73a: the state
    rows' columns, ``LocalFrame.ned`` of the position, ``isfinite`` for validity; rows near and far, NaN and
    infinite positions, values as they come (new C-contiguous arrays, not views of the rows)."""
    from imflysim.autopilot.estimator import TruthEstimator

    rng = np.random.default_rng(40 + n)
    frame = LocalFrame(32.568, 116.785, 25.0)
    truth = TruthEstimator(frame)
    for trial in range(30):
        states = rng.normal(0.0, 3.0, (n, len(STATE_FIELDS)))
        states[:, _F["lat_deg"]] = 32.568 + rng.normal(0.0, 0.01, n) * rng.choice([1.0, 100.0], n)
        states[:, _F["lon_deg"]] = 116.785 + rng.normal(0.0, 0.01, n) * rng.choice([1.0, 100.0], n)
        states[:, _F["alt_amsl_m"]] = rng.uniform(-100.0, 5000.0, n)
        states[:, _F["on_ground"]] = rng.random(n) < 0.5
        bad = rng.random(n) < 0.15
        states[bad, _F["alt_amsl_m"]] = rng.choice([np.nan, np.inf, -np.inf], int(bad.sum()))
        lat, lon, alt = states[:, _F["lat_deg"]], states[:, _F["lon_deg"]], states[:, _F["alt_amsl_m"]]
        with np.errstate(invalid="ignore"):
            pos = np.stack(frame.ned(lat, lon, alt), axis=1)
        want = {
            "lat_deg": lat, "lon_deg": lon, "alt_amsl_m": alt, "pos": pos,
            "vel": states[:, _F["vel_n_mps"] : _F["vel_d_mps"] + 1],
            "euler": states[:, _F["roll_rad"] : _F["yaw_rad"] + 1],
            "rates": states[:, _F["p_radps"] : _F["r_radps"] + 1], "airspeed": states[:, _F["airspeed_mps"]],
            "agl": states[:, _F["alt_agl_m"]], "on_ground": states[:, _F["on_ground"]] > 0.5,
            "controls": states[:, _F["ctrl0"] : _F["ctrl3"] + 1], "valid": np.isfinite(pos).all(axis=1),
            "pos_valid": np.ones(n, dtype=bool), "initialised": np.ones(n, dtype=bool),
            "pos_h_std_m": np.zeros(n), "pos_v_std_m": np.zeros(n),
        }  # fmt: skip
        got = truth.estimate(states, 1.0)
        for name, w in want.items():
            g = getattr(got, name)
            assert g.dtype == w.dtype and g.shape == w.shape and g.tobytes() == w.tobytes(), (name, trial)
            if name != "controls":
                assert g.flags.c_contiguous and g.flags.writeable and not np.shares_memory(g, states), name
