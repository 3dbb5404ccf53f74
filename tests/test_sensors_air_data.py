"""Barometer, airspeed and rangefinder models: noise and drift recovered by Allan deviation,
the standard atmosphere against ICAO's table and JSBSim's atmosphere, geometry, failures."""

from __future__ import annotations

import numpy as np
import pytest

from imflysim.frames import FT_TO_M, euler_to_quat
from imflysim.physics.environment import Environment
from imflysim.physics.fdm import InitialState, JSBSimFDM
from imflysim.physics.models import resolve_model
from imflysim.schema.sensors import AirspeedSpec, BaroSpec, FailureKind, RangefinderSpec, SensorName
from imflysim.sensors.airspeed import AirspeedModel
from imflysim.sensors.baro import BaroModel, pressure_altitude_m, standard_pressure_pa
from imflysim.sensors.failures import FailureCommand
from imflysim.sensors.rangefinder import RangefinderModel
from sensor_helpers import ORIGIN, allan_deviation, at, fit_white_and_random_walk, truth

PSF_TO_PA = 47.880259


def _series(model, n: int, steps: int, field: str, **fields) -> np.ndarray:
    out = np.empty((steps, n))
    base = truth(0.0, n, **fields)
    for k in range(steps):
        out[k] = getattr(model.step(at(base, k / model.rate_hz)), field)
    return out


@pytest.mark.parametrize(
    "make, field, noise, walk",
    [
        (
            lambda seeds: BaroModel(BaroSpec(), seeds),
            "pressure_pa",
            BaroSpec().noise_pa,
            BaroSpec().bias_random_walk_pa_per_sqrt_s,
        ),
        (
            lambda seeds: AirspeedModel(AirspeedSpec(), seeds),
            "diff_pressure_pa",
            AirspeedSpec().noise_pa,
            AirspeedSpec().bias_random_walk_pa_per_sqrt_s,
        ),
        (
            lambda seeds: AirspeedModel(AirspeedSpec(noise_pa=0.5, bias_random_walk_pa_per_sqrt_s=0.3), seeds),
            "diff_pressure_pa",
            0.5,
            0.3,
        ),
    ],
    ids=["baro-defaults", "airspeed-defaults", "airspeed-other"],
)
def test_noise_and_drift_are_recovered_by_allan_deviation(make, field, noise, walk):
    n, steps = 40, 20_000
    model = make(list(range(n)))
    data = _series(model, n, steps, field, true_airspeed_mps=20.0)
    rate = model.rate_hz
    taus, adev = allan_deviation(data, rate, np.logspace(np.log10(1.0 / rate), np.log10(steps / rate / 8), 30))
    n_hat, k_hat = fit_white_and_random_walk(taus, np.sqrt(np.mean(adev**2, axis=1)))
    assert n_hat == pytest.approx(noise / np.sqrt(rate), rel=0.10)  # white σ per sample = density · √rate
    assert k_hat == pytest.approx(walk, rel=0.10)


def test_standard_atmosphere_matches_the_icao_table():
    # ICAO Doc 7488 / ISO 2533: pressure at geopotential altitude
    table = {
        0.0: 101_325.0,
        1000.0: 89_874.6,
        3000.0: 70_108.5,
        5000.0: 54_019.9,
        11_000.0: 22_632.1,
        15_000.0: 12_044.6,
    }
    for alt, p in table.items():
        assert standard_pressure_pa(alt) == pytest.approx(p, rel=2e-5)
        assert pressure_altitude_m(p) == pytest.approx(alt, abs=0.5)
    h = np.linspace(-500.0, 19_000.0, 200)
    np.testing.assert_allclose(pressure_altitude_m(standard_pressure_pa(h)), h, atol=1e-6)


def test_baro_altitude_from_jsbsim_atmosphere_pressure():
    """The model's input chain for phase B: JSBSim's static pressure (psf → Pa) at a known
    altitude gives back that altitude through the standard atmosphere (geometric vs
    geopotential altitude differs by h²/R: 0.2 m at 1.2 km)."""
    fdm = JSBSimFDM(resolve_model("imfly_quad"), 1 / 120)
    fdm.initialize(InitialState(ORIGIN[0], ORIGIN[1], 1200.0), Environment(terrain_elevation_m=0.0), 1)
    pressure = fdm["atmosphere/P-psf"] * PSF_TO_PA
    alt = fdm["position/h-sl-ft"] * FT_TO_M
    assert pressure_altitude_m(pressure) == pytest.approx(alt, abs=1.0)
    model = BaroModel(
        BaroSpec(
            noise_pa=0.0,
            bias_random_walk_pa_per_sqrt_s=0.0,
            turn_on_bias_sigma_pa=0.0,
            temperature_noise_c=0.0,
            temperature_offset_sigma_c=0.0,
        ),
        [1],
    )
    s = model.step(truth(0.0, 1, static_pressure_pa=pressure, temperature_k=fdm["atmosphere/T-R"] * 5 / 9))
    assert s.alt_m[0] == pytest.approx(alt, abs=1.0)
    assert s.temperature_c[0] == pytest.approx(15.0 - 0.0065 * alt, abs=0.1)


def test_baro_failures():
    model = BaroModel(BaroSpec(noise_pa=0.5, bias_random_walk_pa_per_sqrt_s=0.0, turn_on_bias_sigma_pa=0.0), [1, 2, 3])
    model.command(FailureCommand(SensorName.BARO, FailureKind.BIAS_STEP, (0,), 1.0, 1.0, bias=(-120.0,)))
    model.command(FailureCommand(SensorName.BARO, FailureKind.FREEZE, (1,), 1.0, 1.0))
    model.command(FailureCommand(SensorName.BARO, FailureKind.STOP, (2,), 1.0))
    p, stamps = [], []
    for k in range(150):
        s = model.step(truth(k / 50.0, 3))
        p.append(s.pressure_pa)
        stamps.append(s.time_s)
    t = np.arange(150) / 50.0
    p, stamps = np.array(p), np.array(stamps)
    during = (t >= 1.0) & (t < 2.0)
    assert p[during, 0].mean() == pytest.approx(100_000.0 - 120.0, abs=0.5)
    assert abs(p[~during, 0].mean() - 100_000.0) < 0.5
    assert np.all(p[during, 1] == p[49, 1]) and len(set(p[~during, 1])) > 50
    assert np.all(stamps[t >= 1.0, 2] == 0.98) and np.all(stamps[:, 1] == t)


def test_airspeed_is_dynamic_pressure_and_indicated_airspeed():
    quiet = AirspeedSpec(noise_pa=0.0, turn_on_offset_sigma_pa=0.0, bias_random_walk_pa_per_sqrt_s=0.0)
    model = AirspeedModel(quiet, [1, 2, 3])
    s = model.step(truth(0.0, 3, true_airspeed_mps=(20.0, 20.0, 200.0), air_density_kgpm3=(1.2, 1.225, 1.225)))
    assert s.diff_pressure_pa[0] == pytest.approx(0.5 * 1.2 * 400.0)
    assert s.indicated_airspeed_mps[1] == pytest.approx(20.0)  # at sea-level density IAS = TAS
    assert s.indicated_airspeed_mps[0] == pytest.approx(20.0 * np.sqrt(1.2 / 1.225))
    assert s.diff_pressure_pa[2] == quiet.range_pa  # 200 m/s is past ±1 psi


def test_rangefinder_slant_range_limits_and_noise():
    spec = RangefinderSpec(enabled=True, noise_m=0.0, min_range_m=0.3, max_range_m=40.0)
    model = RangefinderModel(spec, [1, 2, 3, 4, 5])
    q = np.stack(
        euler_to_quat(
            np.array([0.0, np.radians(30), 0.0, 0.0, np.radians(100)]),
            np.array([0.0, 0.0, np.radians(20), 0.0, 0.0]),
            np.zeros(5),
        ),
        axis=1,
    )
    s = model.step(truth(0.0, 5, quat_wxyz=q, alt_agl_m=(10.0, 10.0, 10.0, 50.0, 10.0)))
    assert s.distance_m[0] == pytest.approx(10.0)
    assert s.distance_m[1] == pytest.approx(10.0 / np.cos(np.radians(30)))
    assert s.distance_m[2] == pytest.approx(10.0 / np.cos(np.radians(20)))
    assert list(s.valid) == [True, True, True, False, False]  # out of range; beam above the horizon
    assert np.isnan(s.distance_m[3]) and np.isnan(s.distance_m[4])
    noisy = RangefinderModel(RangefinderSpec(enabled=True), list(range(200)))
    d = _series(noisy, 200, 100, "distance_m", alt_agl_m=12.0)
    assert np.std(d - 12.0) == pytest.approx(0.025, rel=0.05)
