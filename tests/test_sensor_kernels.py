"""The sensor models' compiled kernels give, bit for bit, what the numpy formulas they replaced give.

The references below are the models' numpy code before the kernels (issue 18: a seed's trajectory stays what it
was), run on random inputs with NaNs, saturated values, several vehicles and frames, and the draws' views as
the noise streams hand them out; equality is of the bytes (a last-bit or a zero's-sign difference fails).
"""

from __future__ import annotations

import numpy as np
import pytest

from imflysim import frames
from imflysim.physics.fdm import AIR_FIELDS, AIR_SCALE, STATE_FIELDS, imu_si
from imflysim.sensors import kernels
from imflysim.sensors.kernels import finite_rows
from imflysim.sim.sensing import LBF_PER_SLUG_TO_MPS2

MASS = AIR_FIELDS.index("mass_slugs")


def imu_frames(*args):
    """The kernel's outputs as the numpy formula returns them (the kernel writes into arrays given to it)."""
    n = len(args[-1])
    outs = (np.empty((n, 6)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)))
    times, valid = np.empty(n), np.empty(n, dtype=bool)
    kernels.imu_frames(*args, 12.5, *outs, times, valid)
    assert np.all(times == 12.5) and np.array_equal(valid, np.isfinite(outs[3]).all(axis=1))
    return outs


def euler_quat(cos_half, sin_half):
    out = np.empty((len(cos_half), 4))
    kernels.euler_quat(cos_half, sin_half, out)
    return out


def mag_readings(*args):
    n = len(args[0])
    out, times = np.empty((n, 3)), np.empty(n)
    kernels.mag_readings(*args, 3.25, out, times)
    assert np.all(times == 3.25)
    return out


def baro_readings(*args):
    n = len(args[0])
    outs, times = (np.empty(n), np.empty(n), np.empty(n)), np.empty(n)
    kernels.baro_readings(*args, 7.5, *outs, times)
    assert np.all(times == 7.5)
    return outs


def snapshot_truth(air_raw, imu_raw, states):
    n = len(air_raw)
    air, imu, half = np.empty(air_raw.shape), np.empty(imu_raw.shape), np.empty((n, 3))
    roll = STATE_FIELDS.index("roll_rad")
    kernels.snapshot_truth(air_raw, AIR_SCALE, MASS, imu_raw, LBF_PER_SLUG_TO_MPS2, states, roll, air, imu, half)
    return air, imu, half


def air_density(pressure, temperature_c, r_air):
    out = np.empty(len(pressure))
    kernels.air_density(pressure, temperature_c, r_air, out)
    return out


def _same(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes()


def _wild(rng, shape, scale=1.0):
    """Normal values over many magnitudes, some exactly zero, some NaN."""
    x = rng.standard_normal(shape) * scale * 10.0 ** rng.uniform(-4, 1.5, shape)
    pick = rng.random(shape)
    x[pick < 0.03] = np.nan
    x[(pick > 0.03) & (pick < 0.05)] = 0.0
    return x


def _imu_numpy(bias, walk, dts, normal, scale, white, full, period_s, truth, due, rows):
    """ImuModel.step_frames' numpy formulas (main, 2026-12-18)."""
    walked = walk * np.sqrt(np.asarray(dts))[:, None, None] * normal[:, :, 6:12]
    biases = bias + np.cumsum(walked, axis=0)
    pick = due if len(due) < truth.shape[0] else slice(None)
    sf, rates = truth[:, rows, 0:3], truth[:, rows, 3:6]
    true_value = np.concatenate([sf[pick], rates[pick]], axis=2)
    value = np.minimum(np.maximum(scale * true_value + biases + white * normal[:, :, 0:6], -full), full)
    total = value.sum(axis=0) * period_s
    return biases[-1], value[-1][:, 0:3], value[-1][:, 3:6], total[:, 0:3], total[:, 3:6]


@pytest.mark.parametrize("n", [1, 3, 14])
def test_the_imu_kernel_is_the_numpy_formula_bit_for_bit(n):
    rng = np.random.default_rng(n)
    for trial in range(60):
        frames_count = int(rng.integers(1, 6))
        due = np.sort(rng.choice(frames_count, int(rng.integers(1, frames_count + 1)), replace=False)).astype(np.intp)
        m, shard_rows = len(due), n + 2
        rows = np.sort(rng.choice(shard_rows, n, replace=False)).astype(np.intp)
        # the noise stream's block (sample-major): a snapshot's samples are a view of it; node-major views as well
        start = int(rng.integers(0, 64 - m))
        if trial % 2:
            normal = rng.standard_normal((64, n, 12))[start : start + m]
        else:
            normal = rng.standard_normal((n, 64, 12))[:, start : start + m].transpose(1, 0, 2)
        truth = _wild(rng, (frames_count, shard_rows, 6), 20.0)
        truth[..., 0:3][rng.random((frames_count, shard_rows, 3)) < 0.05] = 1e3  # beyond the full scale
        args = (
            _wild(rng, (n, 6), 0.1),
            np.abs(rng.standard_normal(6)) * 1e-3,
            rng.uniform(1e-3, 0.05, m),
            normal,
            1.0 + 1e-3 * rng.standard_normal((n, 6)),
            np.abs(rng.standard_normal(6)) * 0.05,
            np.repeat([160.0, 35.0], 3),
            1.0 / 150.0,
            truth,
            due,
            rows,
        )
        got = imu_frames(*args)
        want = _imu_numpy(*args)
        for k, (g, w) in enumerate(zip(got, want)):
            assert _same(g, w), f"trial {trial}, output {k}: {g} != {w}"


def test_the_attitude_kernel_is_frames_euler_to_quat_bit_for_bit():
    rng = np.random.default_rng(7)
    for n in (1, 2, 5, 100):
        angles = rng.uniform(-np.pi, np.pi, (n, 3)) * 10.0 ** rng.uniform(-9, 0, (n, 3))
        half = angles * 0.5
        want = np.stack(frames.euler_to_quat(angles[:, 0], angles[:, 1], angles[:, 2]), axis=1)
        assert _same(euler_quat(np.cos(half), np.sin(half)), want)


def _mag_numpy(quat, field, soft, soft_acts, hard, hard_acts, noise, normal, full, factor, bias):
    """MagModel.step's numpy formulas (main, 2026-12-18)."""
    reading = frames.quat_rotate_ned_to_body(quat, field)
    if soft_acts:
        bx, by, bz = reading[:, 0], reading[:, 1], reading[:, 2]
        reading = np.stack([soft[r, 0] * bx + soft[r, 1] * by + soft[r, 2] * bz for r in range(3)], axis=1)
    if hard_acts:
        reading = reading + hard
    white = noise * normal
    if factor.size:
        white = white * factor[:, None]
        reading = reading + bias
    return np.minimum(np.maximum(reading + white, -full), full)


@pytest.mark.parametrize("irons", [(False, False), (True, False), (False, True), (True, True)])
@pytest.mark.parametrize("failing", [False, True])
def test_the_magnetometer_kernel_is_the_numpy_formula_bit_for_bit(irons, failing):
    rng = np.random.default_rng(11)
    for n in (1, 4, 30):
        q = rng.standard_normal((n, 4))
        q /= np.linalg.norm(q, axis=1)[:, None]
        field = _wild(rng, (n, 3), 0.5)
        soft = np.eye(3) + 0.05 * rng.standard_normal((3, 3))
        hard = 0.02 * rng.standard_normal(3)
        normal = rng.standard_normal((n, 64, 3))[:, 5]
        factor = rng.uniform(1.0, 10.0, n) if failing else np.zeros(0)
        bias = 0.1 * rng.standard_normal((n, 3)) if failing else np.zeros((0, 3))
        args = (q, field, soft, irons[0], hard, irons[1], 0.003, normal, 0.6, factor, bias)
        assert _same(mag_readings(*args), _mag_numpy(*args))


def _baro_numpy(bias, walk_step, pressure, temperature_k, offset_c, noise_pa, noise_c, normal, factor, step_bias):
    """BaroModel.step's numpy formulas (main, 2026-12-18)."""
    new_bias = bias + walk_step * normal[:, 1]
    white = noise_pa * normal[:, 0]
    b = new_bias
    if factor.size:
        white = white * factor
        b = b + step_bias
    return new_bias, pressure + b + white, temperature_k - 273.15 + offset_c + noise_c * normal[:, 2]


@pytest.mark.parametrize("failing", [False, True])
def test_the_barometer_kernel_is_the_numpy_formula_bit_for_bit(failing):
    rng = np.random.default_rng(13)
    for n in (1, 4, 30):
        air = np.column_stack([rng.uniform(8e4, 1.02e5, n), rng.uniform(250.0, 310.0, n), np.ones(n), np.ones(n)])
        air[rng.random(n) < 0.1, 0] = np.nan
        normal = rng.standard_normal((n, 64, 3))[:, 9]
        factor = rng.uniform(1.0, 10.0, n) if failing else np.zeros(0)
        step = 30.0 * rng.standard_normal(n) if failing else np.zeros(0)
        args = (
            _wild(rng, n, 100.0),
            0.05 * np.sqrt(1 / 50),
            air[:, 0],
            air[:, 1],
            rng.standard_normal(n),
            2.0,
            0.1,
            normal,
            factor,
            step,
        )
        for g, w in zip(baro_readings(*args), _baro_numpy(*args)):
            assert _same(g, w)


@pytest.mark.parametrize("n", [1, 5, 40])
def test_the_snapshot_truth_kernel_is_the_numpy_code_bit_for_bit(n):
    """The shard sample's truth (sim/sensing.py) as the numpy code made it (main b0bb73a): the air rows times
    AIR_SCALE, fdm.imu_si of their mass column with a non-positive or NaN mass taken as 1 slug, the half Euler
    angles; with NaN, infinite, zero and negative values, and no frame at all."""
    rng = np.random.default_rng(n)
    roll = STATE_FIELDS.index("roll_rad")
    for frames_count in (0, 1, 4, 8):
        raw = _wild(rng, (frames_count, n, 6), 50.0)
        air_raw = np.abs(_wild(rng, (n, len(AIR_FIELDS)), 3.0))
        pick = rng.random(n)
        air_raw[pick < 0.2, MASS] = 0.0
        air_raw[(pick >= 0.2) & (pick < 0.3), MASS] = -2.0
        air_raw[(pick >= 0.3) & (pick < 0.35), 0] = np.inf
        states = _wild(rng, (n, len(STATE_FIELDS)), 3.0)
        states[rng.random(n) < 0.1, roll + 1] = -np.inf
        air = air_raw * AIR_SCALE
        mass = air[:, MASS]  # a column view, as the sample passed it
        want = (air, imu_si(raw, np.where(mass > 0, mass, 1.0)), states[:, roll : roll + 3] * 0.5)
        for got, expected in zip(snapshot_truth(air_raw, raw, states), want):
            assert _same(got, expected), frames_count


def test_the_finite_rows_kernel_is_numpys_isfinite_all():
    rng = np.random.default_rng(5)
    for n in (1, 7, 100):
        values = _wild(rng, (n, 3))
        values[rng.random((n, 3)) < 0.05] = np.inf
        values[rng.random((n, 3)) < 0.05] = -np.inf
        got = finite_rows(values)
        assert got.dtype == np.bool_ and np.array_equal(got, np.isfinite(values).all(axis=1))


def test_the_pressure_altitude_of_a_sample_is_pressure_altitude_m_bit_for_bit():
    """BaroModel's altitude (one numpy power and the troposphere kernel) is ``pressure_altitude_m``'s bytes: in the
    troposphere, above the tropopause (the numpy fallback), with NaNs, at 1 and many rows."""
    from imflysim.sensors.baro import _P_TROPOPAUSE_PA, _sample_altitude_m, pressure_altitude_m

    rng = np.random.default_rng(18)
    for n in (1, 3, 1000):
        low = rng.uniform(_P_TROPOPAUSE_PA, 1.1e5, n)
        mixed = rng.uniform(5e3, 1.1e5, n)
        mixed[rng.random(n) < 0.05] = np.nan
        for pressure in (low, mixed, np.full(n, _P_TROPOPAUSE_PA), np.nextafter(np.full(n, _P_TROPOPAUSE_PA), 0.0)):
            assert _same(_sample_altitude_m(pressure), pressure_altitude_m(pressure))


def test_the_air_density_kernel_is_the_numpy_formula_bit_for_bit():
    """sim/sensing.py's air density of a barometer sample, as its numpy formula made it (main, 2026-12-18)."""
    rng = np.random.default_rng(19)
    for n in (1, 4, 1000):
        pressure, temperature_c = _wild(rng, n, 1e5), _wild(rng, n, 30.0)
        want = pressure / (287.05287 * (temperature_c + 273.15))
        assert _same(air_density(pressure, temperature_c, 287.05287), want)
        column = np.column_stack([pressure, temperature_c])  # column views, as a sample's arrays may be
        assert _same(air_density(column[:, 0], column[:, 1], 287.05287), want)


def _gps_numpy(error, sigma, tau, dt_s, normal, uniform, velocity_sigma, factor, bias, truth, spec, channel_bad):
    """GpsModel._measure's numpy formulas before its outage zones (main b0bb73a, 2026-12-18)."""
    from imflysim.sensors.noise import gauss_markov_step

    n = len(error)
    new_error = gauss_markov_step(error, sigma, tau, dt_s, normal[:, :3])
    err = new_error
    vel_noise = velocity_sigma * normal[:, 3:]
    f = np.ones(n)
    if factor.size:
        f = factor
        err = err * f[:, None] + bias
        vel_noise = vel_noise * f[:, None]
    lat, lon, alt = frames.ned_offset_to_geodetic(err[:, 0], err[:, 1], err[:, 2], *truth[:3])
    eph, epv = spec["h"] * f, spec["v"] * f
    values = [lat, lon, alt, truth[3] + vel_noise, np.full(n, 3, dtype=np.int8), np.full(n, 16, dtype=np.int16)]
    values += [eph, epv, eph / spec["uere"], epv / spec["uere"]]
    lost = uniform[:, 0] < np.where(channel_bad, spec["loss"][1], spec["loss"][0])
    bad = np.where(channel_bad, uniform[:, 1] >= spec["p_bg"], uniform[:, 1] < spec["p_gb"])
    return new_error, values, ~lost, bad


@pytest.mark.parametrize("failing", [False, True])
def test_the_gps_kernel_is_the_numpy_formula_bit_for_bit(failing):
    """kernels.gps_measurement against GpsModel._measure's numpy code: random truths (state-row column views, with
    NaN, infinite and out-of-range latitudes and altitudes), the draws' block views, both channel states."""
    from imflysim.sensors.gps import _DEG_PER_RAD

    rng = np.random.default_rng(21 + failing)
    spec = {"h": 1.1, "v": 2.3, "uere": 2.35, "loss": (0.02, 0.6), "p_bg": 0.3, "p_gb": 0.05}
    for n in (1, 3, 50):
        for trial in range(20):
            states = np.column_stack(
                [
                    rng.uniform(-95.0, 95.0, n),  # beyond the poles too
                    rng.uniform(-400.0, 400.0, n),
                    _wild(rng, n, 3000.0),
                    _wild(rng, (n, 3), 30.0),
                ]
            )
            near_zero = rng.random(n) < 0.3  # (where the fix's offset is not lost in the coordinate's last bits)
            states[near_zero, 0:2] = rng.uniform(-1e-4, 1e-4, (int(near_zero.sum()), 2))
            states[rng.random(n) < 0.05, 0] = np.inf
            states[rng.random(n) < 0.05, 2] = -np.inf
            lat, lon, alt, vel = states[:, 0], states[:, 1], states[:, 2], states[:, 3:6]  # column views
            error = _wild(rng, (n, 3), 3.0)
            sigma, tau = np.array([1.1, 1.1, 2.3]), rng.uniform(0.5, 400.0, 3)
            dt_s = float(rng.uniform(0.01, 1.0))
            normal = rng.standard_normal((64, n, 6))[int(rng.integers(64))]
            uniform = rng.random((64, n, 2))[int(rng.integers(64))]
            factor = rng.uniform(1.0, 10.0, n) if failing else np.zeros(0)
            bias = 5.0 * rng.standard_normal((n, 3)) if failing else np.zeros((0, 3))
            channel_bad = rng.random(n) < 0.4
            with np.errstate(all="ignore"):  # (the infinite latitudes' sines)
                want_error, want, want_delivered, want_bad = _gps_numpy(
                    error, sigma, tau, dt_s, normal, uniform, 0.2, factor, bias, (lat, lon, alt, vel), spec, channel_bad
                )
                lat_rad = np.radians(lat)
                sin_lat, cos_lat = np.sin(lat_rad), np.cos(lat_rad)
            got = [np.empty(n), np.empty(n), np.empty(n), np.empty((n, 3)), np.empty(n, dtype=np.int8)]
            got += [np.empty(n, dtype=np.int16), np.empty(n), np.empty(n), np.empty(n), np.empty(n)]
            got_error, got_delivered, got_bad = np.empty((n, 3)), np.empty(n, dtype=bool), np.empty(n, dtype=bool)
            kernels.gps_measurement(
                error, np.exp(-dt_s / tau), sigma, normal, uniform, 0.2, factor, bias, sin_lat, cos_lat,
                lat, lon, alt, vel, frames.WGS84_A_M, frames.WGS84_E2, spec["h"], spec["v"],
                spec["uere"], 3, 16, channel_bad, *spec["loss"], spec["p_bg"], spec["p_gb"], _DEG_PER_RAD,
                got_error, *got, got_delivered, got_bad,
            )  # fmt: skip
            assert _same(got_error, want_error), (n, trial)
            for k, (g, w) in enumerate(zip(got, want)):
                assert g.dtype == w.dtype and g.tobytes() == np.ascontiguousarray(w).tobytes(), (n, trial, k)
            assert np.array_equal(got_delivered, want_delivered) and np.array_equal(got_bad, want_bad)
