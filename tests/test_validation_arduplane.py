"""ArduPlane's pitch loop for the ALFA replay (its terms by hand, its limits, its errors, its hold on the T-28), and
the error profile's arithmetic."""

import math

import numpy as np
import pytest

from imflysim.physics.environment import Environment
from imflysim.physics.fdm import InitialState, JSBSimFDM
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.validation.alfa import load_alfa
from imflysim.validation.alfa_replay import AlfaSegment, TimeSpan, replay
from imflysim.validation.arduplane_pitch import (
    SERVO_THROW_DEG,
    UPDATE_HZ,
    ArduPlanePitchGains,
    ArduPlanePitchLoop,
    speed_scaler,
)
from imflysim.validation.error_profile import measurement_jitter_deg2, profile
from imflysim.validation.tool import ALFA_DIR

RAD = math.pi / 180


def test_one_update_is_the_sum_of_arduplanes_terms():
    """ArduPlane's defaults, 15 m/s (scaler 1), wings level, no pitch rate, 5° below the command: desired rate
    5/0.5 = 10 °/s; P path 10·((1 − 0.3·0.5)·0.5 − 0.04) = 3.85°, D 0.04·10 = 0.40°, integrator
    10·0.3·0.5·(1/50) = 0.03°: 4.28° of a ±45° servo, nose up, which is −4.28/45 in JSBSim's sign."""
    loop = ArduPlanePitchLoop(ArduPlanePitchGains(servo_tau_s=0.0), trim_elevator_norm=0.0, physics_dt_s=0.01)
    out = loop.step(5 * RAD, 0.0, 0.0, 0.0, 15.0)
    assert out == pytest.approx(-(3.85 + 0.40 + 0.03) / SERVO_THROW_DEG, abs=1e-9)
    assert loop.integrator_deg == pytest.approx(0.03, abs=1e-12)


def test_the_output_is_held_between_updates_and_the_servo_lags_it():
    loop = ArduPlanePitchLoop(ArduPlanePitchGains(servo_tau_s=0.05), trim_elevator_norm=0.0, physics_dt_s=0.005)
    frames = int(round(1.0 / UPDATE_HZ / 0.005))  # 4 frames per update
    outs = [loop.step(5 * RAD, 0.0, 0.0, 0.0, 15.0) for _ in range(frames)]
    assert loop.command_norm < 0.0
    assert all(b < a for a, b in zip(outs, outs[1:]))  # moving towards the held command ...
    assert outs[-1] > loop.command_norm / 2  # ... at the servo's pace (1 − e^(−0.02/0.05) = 33 % of the way)


def test_the_integrator_stops_at_imax():
    loop = ArduPlanePitchLoop(ArduPlanePitchGains(), trim_elevator_norm=0.0, physics_dt_s=0.02)
    for _ in range(50 * 120):  # two minutes 10° below the command
        loop.step(10 * RAD, 0.0, 0.0, 0.0, 15.0)
    assert loop.integrator_deg == pytest.approx(30.0)  # IMAX 3000 cd


def test_the_turn_offset_and_the_speed_scaler():
    """At 45° of bank and 15 m/s the coordinated turn's pitch rate is g/V·tan φ·sin φ = 26.49 °/s: a loop with
    the pitch on its command still pulls by that rate (PTCH2SRV_RLL 1)."""
    gains = ArduPlanePitchGains(servo_tau_s=0.0, i=0.0, d=0.0, p=1.0, tconst_s=0.5)
    loop = ArduPlanePitchLoop(gains, trim_elevator_norm=0.0, physics_dt_s=0.02)
    out = loop.step(0.0, 0.0, 45 * RAD, 0.0, 15.0)
    rate = math.degrees(9.80665 / 15.0 * math.tan(45 * RAD) * math.sin(45 * RAD))
    assert rate == pytest.approx(26.49, abs=0.01)
    assert out == pytest.approx(-rate * 0.5 / SERVO_THROW_DEG, abs=1e-9)
    assert speed_scaler(gains, 7.5) == pytest.approx(2.0)  # SCALING_SPEED 15 / airspeed
    assert speed_scaler(gains, 30.0) == pytest.approx(0.5)
    # limited to [min(0.5, 0.5·ARSPD_FBW_MIN/15), max(2, 1.5·ARSPD_FBW_MAX/15)] = [0.3, 2.2]
    assert speed_scaler(gains, 60.0) == pytest.approx(0.3)
    assert speed_scaler(gains, 5.0) == pytest.approx(2.2)


def test_bad_gains_say_which_and_why():
    with pytest.raises(ValueError, match=r"tconst_s = 0.05 must be >= 0.1 s"):
        ArduPlanePitchGains(tconst_s=0.05)
    with pytest.raises(ValueError, match=r"imax_cd = 5000.0 must be within 0..4500"):
        ArduPlanePitchGains(imax_cd=5000.0)
    with pytest.raises(ValueError, match=r"servo_tau_s = nan"):
        ArduPlanePitchGains(servo_tau_s=float("nan"))


def test_the_t28_elevator_follows_the_override_only_when_it_is_on():
    fdm = JSBSimFDM(resolve_model("carbonz_t28", DEFAULT_AIRCRAFT_DIR), 1 / 120)
    fdm.initialize(InitialState(40.0, -80.0, 300.0, 0.0, 16.0), Environment(), seed=0, trim=True)
    fdm["fcs/elevator-cmd-norm"] = 0.25
    fdm["validation/elevator-cmd-norm"] = -0.5
    fdm.run()
    assert fdm["fcs/elevator-pos-norm"] == pytest.approx(0.25 + fdm["fcs/pitch-trim-cmd-norm"], abs=1e-6)
    fdm["validation/elevator-override"] = 1.0
    fdm.run()
    assert fdm["fcs/elevator-pos-norm"] == pytest.approx(-0.5 + fdm["fcs/pitch-trim-cmd-norm"], abs=1e-6)


def test_the_jitter_bound_finds_white_noise_on_a_smooth_motion():
    """The measurement-jitter bound of validation/error_profile.py: white noise of 0.4 deg² on a slow 5° swing
    (the ALFA pitch's kind, sampled at 2.47 Hz) reads 0.4 deg² within 10 %; the swing alone reads ~0."""
    rng = np.random.default_rng(1)
    t = np.arange(20_000) / 2.47
    swing = 5.0 * np.sin(2 * np.pi * 0.05 * t)
    noise = rng.normal(0.0, math.sqrt(0.4), t.size)
    assert measurement_jitter_deg2(swing + noise) == pytest.approx(0.4, rel=0.1)
    assert measurement_jitter_deg2(swing) < 0.01
    with pytest.raises(ValueError, match="at least 3 measurements, got 2"):
        measurement_jitter_deg2(np.zeros(2))


def test_the_error_profile_of_a_replay_adds_up():
    flight = load_alfa(ALFA_DIR)
    r = replay(flight, AlfaSegment.TEST, span=TimeSpan(60.0, 90.0))
    p = profile(r)
    assert sum(share for _, _, share in p.bank_shares) == pytest.approx(1.0)
    assert sum(n for _, n, _ in p.bank_shares) == r.compare_time_s.size
    assert sum(share for _, share in p.frequency_shares) == pytest.approx(1.0)
    assert p.variance_deg2 == pytest.approx(r.pitch_error.variance)
