"""GPS model: error statistics, latency, burst loss, outage zones, failures, determinism.

Statistical tests run many vehicles at once (the model is vectorised) with fixed seeds,
long enough that the estimates sit well inside their tolerances."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest

from imflysim.frames import geodetic_to_ned, ned_offset_to_geodetic, ned_to_geodetic
from imflysim.schema.sensors import FailureKind, GpsLossSpec, GpsOutageZone, GpsSpec, SensorName
from imflysim.sensors.failures import FailureCommand
from imflysim.sensors.gps import GpsFixType, GpsModel
from sensor_helpers import ORIGIN, at, truth

STILL = dict(horizontal_sigma_m=0.0, vertical_sigma_m=0.0, velocity_sigma_mps=0.0)


def _error_ned(sample, lat, lon, alt) -> np.ndarray:
    n, e, d = geodetic_to_ned(sample.lat_deg, sample.lon_deg, sample.alt_amsl_m, lat, lon, alt)
    return np.stack([n, e, d], axis=-1)


def _fly_static(spec: GpsSpec, n: int, epochs: int, seeds=None):
    model = GpsModel(spec, seeds or list(range(100, 100 + n)))
    out = []
    base = truth(0.0, n)
    for k in range(epochs):
        s = model.step(at(base, k / spec.rate_hz))
        out.append(s)
    return model, out


def test_error_sigma_and_time_constant_are_recovered():
    spec = GpsSpec(
        rate_hz=5.0,
        latency_s=0.0,
        horizontal_sigma_m=2.0,
        horizontal_time_constant_s=2.0,
        vertical_sigma_m=3.0,
        vertical_time_constant_s=4.0,
    )
    n, epochs = 200, 3000
    _, samples = _fly_static(spec, n, epochs)
    lat = np.array([s.lat_deg for s in samples])
    lon = np.array([s.lon_deg for s in samples])
    alt = np.array([s.alt_amsl_m for s in samples])
    err = np.stack(geodetic_to_ned(lat, lon, alt, ORIGIN[0], ORIGIN[1], ORIGIN[2] + 100.0), axis=-1)  # (t, n, 3)
    dt = 1.0 / spec.rate_hz
    for axes, sigma, tau in (([0, 1], 2.0, 2.0), ([2], 3.0, 4.0)):
        x = err[:, :, axes]
        assert np.sqrt(np.mean(x**2)) == pytest.approx(sigma, rel=0.10)
        rho = np.mean(x[1:] * x[:-1]) / np.mean(x**2)
        assert -dt / math.log(rho) == pytest.approx(tau, rel=0.10)
    # the reported accuracy is the model's: eph per horizontal axis, HDOP over the UERE
    last = samples[-1]
    assert np.all(last.eph_m == 2.0) and np.all(last.epv_m == 3.0)
    np.testing.assert_allclose(last.hdop, 2.0 / spec.uere_m)
    np.testing.assert_allclose(last.vdop, 3.0 / spec.uere_m)
    assert np.all(last.fix_type == GpsFixType.FIX_3D) and np.all(last.satellites == spec.satellites)


def test_small_offsets_to_geodetic_agree_with_the_full_conversion():
    rng = np.random.default_rng(2)
    lat, lon, alt = rng.uniform(-85, 85, 500), rng.uniform(-180, 180, 500), rng.uniform(-100, 9000, 500)
    for size_m, atol_m in ((30.0, 2e-3), (3.0, 2e-5)):  # the tangent plane leaves a parallel by d²·tan(lat)/2R
        offset = rng.uniform(-size_m, size_m, (3, 500))
        fast = ned_offset_to_geodetic(*offset, lat, lon, alt)
        back = np.stack(pymap3d.geodetic2ned(*fast, lat, lon, alt))  # the full conversion, one origin per row
        np.testing.assert_allclose(back, offset, atol=atol_m)


def _track_north_m(t):
    """A wandering track (incommensurate sines), so the cross-correlation has one peak."""
    t = np.asarray(t)
    return 80.0 * np.sin(0.37 * t) + 45.0 * np.sin(1.13 * t + 0.4) + 20.0 * np.sin(2.9 * t + 1.0)


@pytest.mark.slow
@pytest.mark.parametrize("latency_s", [0.0, 0.2, 0.35, 1.0])
def test_latency_is_recovered_by_cross_correlation(latency_s):
    spec = GpsSpec(rate_hz=5.0, latency_s=latency_s, horizontal_sigma_m=0.5, vertical_sigma_m=0.5)
    n, rate = 4, 50.0
    model = GpsModel(spec, [1, 2, 3, 4])
    times, norths = [], []
    last = None
    for k in range(int(90 * rate)):
        t = k / rate
        lat, lon, _ = ned_to_geodetic(_track_north_m(t), 0.0, 0.0, *ORIGIN)
        s = model.step(truth(t, n, lat_deg=lat, lon_deg=lon, alt_amsl_m=ORIGIN[2]))
        if s is not last and s.fresh.all():
            north, _, _ = geodetic_to_ned(s.lat_deg, s.lon_deg, s.alt_amsl_m, *ORIGIN)
            times.append(t)
            norths.append(north)
        last = s
    times, norths = np.array(times), np.array(norths)  # delivered fixes, stamped when they came out
    lags = np.arange(0.0, 2.0, 0.01)
    scores = []
    for lag in lags:
        ref = _track_north_m(times - lag)[:, None]
        a, b = norths - norths.mean(axis=0), ref - ref.mean()
        scores.append(np.mean(np.sum(a * b, axis=0) / np.sqrt(np.sum(a * a, axis=0) * np.sum(b * b))))
    found = lags[int(np.argmax(scores))]
    assert abs(found - latency_s) < 1.0 / spec.rate_hz, found


def _loss_runs(lost: np.ndarray) -> list[int]:
    runs = []
    for col in lost.T:
        edges = np.diff(np.concatenate([[0], col.astype(int), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        runs.extend((ends - starts).tolist())
    return runs


def test_gilbert_loss_rate_and_burst_length():
    spec = GpsSpec(rate_hz=5.0, latency_s=0.0, loss=GpsLossSpec(rate=0.2, mean_burst_samples=4.0))
    _, samples = _fly_static(spec, 100, 5000)
    lost = ~np.array([s.fresh for s in samples])
    assert lost.mean() == pytest.approx(0.2, rel=0.10)
    assert np.mean(_loss_runs(lost)) == pytest.approx(4.0, rel=0.10)


def test_gilbert_elliott_loss_in_both_states():
    spec = GpsSpec(
        rate_hz=5.0,
        latency_s=0.0,
        loss=GpsLossSpec(rate=0.15, mean_burst_samples=10.0, loss_in_good=0.02, loss_in_bad=0.6),
    )
    _, samples = _fly_static(spec, 100, 5000)
    lost = ~np.array([s.fresh for s in samples])
    assert lost.mean() == pytest.approx(0.15, rel=0.10)
    # bursts: losses cluster, far more than independent losses of the same rate would
    p_next_lost = np.mean(lost[1:][lost[:-1]])
    assert p_next_lost > 0.3


def test_no_loss_delivers_every_fix():
    _, samples = _fly_static(GpsSpec(latency_s=0.0), 10, 200)
    assert all(s.fresh.all() for s in samples)


ZONES = [
    GpsOutageZone.model_validate(
        {
            "name": "canyon",
            "circle": {"center": {"north_m": 200.0, "east_m": -50.0}, "radius_m": 120.0},
            "alt_max_m": 50.0,
        }
    ),
    GpsOutageZone.model_validate(
        {
            "name": "jammer",
            "polygon": [
                {"north_m": -300.0, "east_m": 100.0},
                {"north_m": -300.0, "east_m": 350.0},
                {"north_m": -80.0, "east_m": 220.0},
            ],
            "alt_min_m": 40.0,
            "alt_max_m": 500.0,
            "alt_frame": "amsl",
        }
    ),
]


def _inside_expected(north, east, agl, amsl):
    in_circle = ((north - 200.0) ** 2 + (east + 50.0) ** 2 <= 120.0**2) & (agl <= 50.0)
    # triangle by barycentric coordinates (not the model's crossing-number test)
    a, b, c = np.array([-300.0, 100.0]), np.array([-300.0, 350.0]), np.array([-80.0, 220.0])
    v0, v1 = c - a, b - a
    p = np.stack([north, east], axis=-1) - a
    d00, d01, d11 = v0 @ v0, v0 @ v1, v1 @ v1
    d20, d21 = p @ v0, p @ v1
    den = d00 * d11 - d01 * d01
    u, v = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
    in_triangle = (u >= 0) & (v >= 0) & (u + v <= 1) & (amsl >= 40.0) & (amsl <= 500.0)
    return in_circle | in_triangle


def test_outage_zones_drop_the_fix_inside_and_only_inside():
    north, east = np.meshgrid(np.arange(-400.0, 400.0, 9.7) + 0.31, np.arange(-300.0, 450.0, 9.7) + 0.17)
    north, east = north.ravel(), east.ravel()
    n = len(north)
    agl = np.where(np.arange(n) % 3 == 0, 80.0, 30.0)  # a third of them above the canyon's ceiling
    amsl = agl + ORIGIN[2]
    lat, lon, _ = ned_to_geodetic(north, east, 0.0, *ORIGIN)
    model = GpsModel(GpsSpec(latency_s=0.0), list(range(n)), ZONES, ORIGIN)
    s = model.step(truth(0.0, n, lat_deg=lat, lon_deg=lon, alt_amsl_m=amsl, alt_agl_m=agl))
    expected = _inside_expected(north, east, agl, amsl)
    assert 50 < expected.sum() < n - 50
    no_fix = s.fix_type == GpsFixType.NO_FIX
    np.testing.assert_array_equal(no_fix, expected)
    assert np.all(np.isnan(s.lat_deg[no_fix])) and np.all(s.satellites[no_fix] == 0)
    assert np.all(np.isnan(s.eph_m[no_fix])) and np.all(np.isnan(s.vel_ned_mps[no_fix]))
    assert np.all(np.isfinite(s.lat_deg[~no_fix])) and np.all(s.fix_type[~no_fix] == GpsFixType.FIX_3D)


def test_zone_points_given_as_lat_lon_are_the_same_zone():
    corners_ne = [(-300.0, 100.0), (-300.0, 350.0), (-80.0, 220.0)]
    corners_ll = [ned_to_geodetic(n, e, 0.0, *ORIGIN)[:2] for n, e in corners_ne]
    center_ll = ned_to_geodetic(200.0, -50.0, 0.0, *ORIGIN)[:2]
    by_lat_lon = [
        GpsOutageZone.model_validate(
            {
                "circle": {
                    "center": {"lat_deg": float(center_ll[0]), "lon_deg": float(center_ll[1])},
                    "radius_m": 120.0,
                },
                "alt_max_m": 50.0,
            }
        ),
        GpsOutageZone.model_validate(
            {
                "polygon": [{"lat_deg": float(la), "lon_deg": float(lo)} for la, lo in corners_ll],
                "alt_min_m": 40.0,
                "alt_max_m": 500.0,
                "alt_frame": "amsl",
            }
        ),
    ]
    north, east = np.meshgrid(np.arange(-400.0, 400.0, 13.1) + 0.29, np.arange(-300.0, 450.0, 13.1) + 0.41)
    north, east = north.ravel(), east.ravel()
    n = len(north)
    lat, lon, _ = ned_to_geodetic(north, east, 0.0, *ORIGIN)
    fields = dict(lat_deg=lat, lon_deg=lon, alt_amsl_m=ORIGIN[2] + 45.0, alt_agl_m=45.0)
    a = GpsModel(GpsSpec(latency_s=0.0), list(range(n)), ZONES, ORIGIN).step(truth(0.0, n, **fields))
    b = GpsModel(GpsSpec(latency_s=0.0), list(range(n)), by_lat_lon, ORIGIN).step(truth(0.0, n, **fields))
    assert (a.fix_type == GpsFixType.NO_FIX).sum() > 100
    np.testing.assert_array_equal(a.fix_type, b.fix_type)


def test_a_vehicle_crossing_a_zone_loses_the_fix_for_its_time_inside_delayed_by_the_latency():
    latency = 0.4
    model = GpsModel(GpsSpec(latency_s=latency, **STILL), [1], ZONES, ORIGIN)
    speed, rate = 20.0, 50.0
    seen = []
    last = None
    for k in range(int(40 * rate)):
        t = k / rate
        north = -200.37 + speed * t  # along east = -50 m through the canyon's centre, 30 m up
        lat, lon, _ = ned_to_geodetic(north, -50.0, 0.0, *ORIGIN)
        s = model.step(truth(t, 1, lat_deg=lat, lon_deg=lon, alt_amsl_m=ORIGIN[2] + 30.0, alt_agl_m=30.0))
        if s is not last and s.fresh[0]:
            seen.append((t, int(s.fix_type[0])))
        last = s
    for t, fix in seen:
        measured_north = -200.37 + speed * (t - latency)
        inside = abs(measured_north - 200.0) <= 120.0
        assert fix == (GpsFixType.NO_FIX if inside else GpsFixType.FIX_3D), (t, measured_north)
    assert sum(f == GpsFixType.NO_FIX for _, f in seen) == pytest.approx(240.0 / speed * 5, abs=1)


def test_failures_stop_freeze_bias_and_noise():
    n, rate = 6, 5.0
    model = GpsModel(
        GpsSpec(
            rate_hz=rate,
            latency_s=0.0,
            horizontal_sigma_m=0.3,
            vertical_sigma_m=0.3,
            horizontal_time_constant_s=0.5,
            vertical_time_constant_s=0.5,
        ),
        list(range(n)),
    )
    model.command(FailureCommand(SensorName.GPS, FailureKind.STOP, (0,), 10.0, 5.0))
    model.command(FailureCommand(SensorName.GPS, FailureKind.FREEZE, (1,), 10.0, 5.0))
    model.command(FailureCommand(SensorName.GPS, FailureKind.BIAS_STEP, (2,), 10.0, 5.0, bias=(30.0, -20.0, 5.0)))
    model.command(FailureCommand(SensorName.GPS, FailureKind.NOISE_BURST, (3,), 10.0, 5.0, noise_factor=10.0))
    model.command(FailureCommand(SensorName.GPS, FailureKind.STOP, (4,), 10.0))  # for ever …
    model.command(FailureCommand(SensorName.GPS, FailureKind.RESTORE, (4,), 12.0))  # … until restored
    rows = []
    for k in range(int(20 * rate)):
        s = model.step(truth(k / rate, n))
        rows.append((k / rate, s))
    t = np.array([r[0] for r in rows])
    during = (t >= 10.0) & (t < 15.0)
    fresh = np.array([r[1].fresh for r in rows])
    stamps = np.array([r[1].time_s for r in rows])
    err = np.array([_error_ned(r[1], ORIGIN[0], ORIGIN[1], ORIGIN[2] + 100.0) for r in rows])  # (t, n, 3)
    assert not fresh[during, 0].any() and fresh[~during, 0].all()
    assert np.all(stamps[during, 0] == stamps[np.flatnonzero(during)[0] - 1, 0])  # the last fix before the stop
    assert fresh[:, 1].all() and np.all(err[during, 1] == err[np.flatnonzero(during)[0] - 1, 1])
    np.testing.assert_allclose(err[during, 2].mean(axis=0), (30.0, -20.0, 5.0), atol=0.5)
    assert np.abs(err[~during, 2]).max() < 2.0
    assert np.std(err[during, 3, :2]) > 5 * np.std(err[~during, 3, :2])
    assert np.all(np.array([r[1].eph_m[3] for r in rows])[during] == pytest.approx(3.0))
    stopped_4 = (t >= 10.0) & (t < 12.0)
    assert not fresh[stopped_4, 4].any() and fresh[~stopped_4, 4].all()
    assert fresh[:, 5].all()


def test_same_seeds_same_fixes_and_other_seeds_other_fixes():
    spec = GpsSpec(loss=GpsLossSpec(rate=0.1, mean_burst_samples=3.0))

    def run(seeds):
        _, samples = _fly_static(spec, len(seeds), 100, seeds)
        return np.array([s.lat_deg for s in samples]), np.array([s.fresh for s in samples])

    a, b = run([7, 8, 9]), run([7, 8, 9])
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(np.nan_to_num(a[0]), np.nan_to_num(run([7, 8, 10])[0]))


def test_bad_commands_and_clock_are_refused():
    model = GpsModel(GpsSpec(), [1, 2])
    with pytest.raises(ValueError, match="rows \\[5\\]"):
        model.command(FailureCommand(SensorName.GPS, FailureKind.STOP, (5,), 1.0))
    with pytest.raises(ValueError, match="not baro"):
        model.command(FailureCommand(SensorName.BARO, FailureKind.STOP, (0,), 1.0))
    with pytest.raises(ValueError, match="3 value"):
        model.command(FailureCommand(SensorName.GPS, FailureKind.BIAS_STEP, (0,), 1.0, bias=(1.0,)))
    assert not model.failures[SensorName.GPS].pending
    model.step(truth(1.0, 2))
    with pytest.raises(ValueError, match="backwards"):
        model.step(truth(0.5, 2))
    with pytest.raises(ValueError, match="origin"):
        GpsModel(GpsSpec(), [1], ZONES)
