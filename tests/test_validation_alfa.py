"""The ALFA replay: the log's conventions, determinism, divergence, honest tuning, and a regression pin."""

from dataclasses import replace

import numpy as np
import pytest

from imflysim.physics.environment import Environment
from imflysim.physics.fdm import InitialState, JSBSimFDM
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.validation import alfa_replay, tuning
from imflysim.validation.alfa import Series, load_alfa
from imflysim.validation.alfa_replay import AlfaSegment, TimeSpan, replay
from imflysim.validation.logs import read_columns
from imflysim.validation.tool import ALFA_DIR


@pytest.fixture(scope="module")
def flight():
    return load_alfa(ALFA_DIR)


def test_the_measured_attitude_is_what_nav_info_holds(flight):
    """nav_info's ``measured`` pitch is the stamped attitude, held until the next message: the comparison
    uses the attitude samples themselves, and our NED pitch has the log's sign."""
    nav = read_columns(ALFA_DIR / "mavros-nav_info-pitch.csv", ("%time", "field.measured"))
    t = (nav["%time"] - nav["%time"][0]) * 1e-9
    later = np.searchsorted(t, flight.attitude_time_s[5:-5] + 0.15)  # well after each sample arrived
    assert np.allclose(nav["field.measured"][later], np.degrees(flight.pitch_rad[5:-5]), atol=1e-4)


def test_the_wind_estimate_is_read_as_mavros_2018_wrote_it(flight):
    """MAVROS of 2018 wrote x = east and y = −north of the wind: ground minus air velocity agrees with that
    reading (and not with today's, which flips the north component)."""
    t = flight.vel_ned_mps.time_s
    normal = t < flight.engine_cut_s
    airspeed = flight.airspeed_mps.interp(t[normal])
    yaw = np.interp(t[normal], flight.attitude_time_s, np.unwrap(flight.yaw_rad))
    implied = flight.vel_ned_mps.values[normal, :2] - airspeed[:, None] * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    logged = flight.wind_ned_mps.values[flight.wind_ned_mps.time_s < flight.engine_cut_s, :2].mean(axis=0)
    implied_mean = implied.mean(axis=0)
    assert np.sign(implied_mean[0]) == np.sign(logged[0]) == -1.0  # the air moves south
    assert np.linalg.norm(implied_mean - logged) < np.linalg.norm(implied_mean - logged * [-1.0, 1.0])


def test_the_segments_split_the_normal_flight_at_its_middle(flight):
    tune, test, glide = (alfa_replay.segment_span(flight, s) for s in AlfaSegment)
    assert flight.engine_cut_s == pytest.approx(116.26, abs=0.01)
    assert tune.start_s == 0.0 and tune.end_s == test.start_s == pytest.approx(flight.engine_cut_s / 2)
    assert test.end_s == glide.start_s == flight.engine_cut_s and glide.end_s == flight.end_s


def test_the_replay_is_deterministic(flight):
    span = TimeSpan(60.0, 66.0)
    a = replay(flight, AlfaSegment.TEST, span=span)
    b = replay(flight, AlfaSegment.TEST, span=span)
    assert np.array_equal(a.simulated_pitch_deg, b.simulated_pitch_deg)
    assert np.array_equal(a.trace["alt_amsl_m"], b.trace["alt_amsl_m"])
    assert a.pitch_error == b.pitch_error


def test_regression_pitch_error_of_a_short_fixed_segment(flight):
    """REGRESSION TEST (not a validation figure): the pitch error statistics of 70–80 s of the held-out half,
    pinned to catch unintended changes to the model, the loops or the replay. Re-pin after a deliberate change."""
    r = replay(flight, AlfaSegment.TEST, span=TimeSpan(70.0, 80.0))
    assert not r.diverged
    e = r.pitch_error
    assert e.n == PINNED["n"]
    assert e.mean == pytest.approx(PINNED["mean"], abs=0.05)
    assert e.variance == pytest.approx(PINNED["variance"], rel=0.05)
    assert e.min == pytest.approx(PINNED["min"], abs=0.2)
    assert e.max == pytest.approx(PINNED["max"], abs=0.2)


PINNED = {"n": 23, "mean": -0.076, "variance": 2.071, "min": -1.794, "max": 2.901}
# re-pinned 2026-12-18 for the fifth round's settings (the energy balance's thrust factor, the pitch side re-tuned);
# the fourth round's were n 23, mean +0.048, variance 1.624, min -1.436, max 2.663


def test_the_replay_flies_in_the_wind_estimate_as_it_was_logged(flight):
    """In the logged wind (the default) a change of the logged estimate reaches the simulated aircraft when it was
    logged: a 6 m/s headwind gust from 65 s on raises its airspeed at once; in the segment's mean wind the airspeed
    does not jump then."""
    heading = float(np.interp(65.0, flight.attitude_time_s, np.unwrap(flight.yaw_rad)))
    w = flight.wind_ned_mps
    values = w.values.copy()
    values[w.time_s >= 65.0, :2] -= 6.0 * np.array([np.cos(heading), np.sin(heading)])  # air moving at the nose
    gusty = replace(flight, wind_ned_mps=Series(w.time_s, values))
    span = TimeSpan(60.0, 67.0)

    def airspeed_jump(f, settings):
        r = replay(f, AlfaSegment.TEST, settings, span=span)
        return float(
            np.interp(65.7, r.trace_time_s, r.trace["airspeed_mps"])
            - np.interp(64.9, r.trace_time_s, r.trace["airspeed_mps"])
        )

    logged = alfa_replay.TUNED
    mean = replace(logged, wind=alfa_replay.WindModel.MEAN)
    assert airspeed_jump(gusty, logged) - airspeed_jump(flight, logged) > 1.0
    assert abs(airspeed_jump(gusty, mean) - airspeed_jump(flight, mean)) < 0.5


def test_a_replay_that_loses_the_aircraft_says_it_diverged(flight):
    """60° of nose-down offset on every commanded pitch dives the aircraft into the ground ~4 s into the 15 s span
    (+60° stalled it until the fifth round, with the pitch error 46.6° against the 45° limit: too thin a margin)."""
    wild = replace(alfa_replay.TUNED, pitch_offset_deg=-60.0)
    r = replay(flight, AlfaSegment.TEST, wild, span=TimeSpan(60.0, 75.0))
    assert r.diverged
    assert "more than 45°" in r.diverged or "ground" in r.diverged


def test_the_tuning_objective_sees_the_first_half_only(flight):
    """Scrambling everything measured after the middle of the normal flight leaves the tuning objective
    exactly as it was: the tuner cannot see the held-out half."""
    half = flight.engine_cut_s / 2
    late = flight.attitude_time_s > half
    rng = np.random.default_rng(0)
    pitch = flight.pitch_rad.copy()
    pitch[late] = rng.normal(0.0, 0.5, late.sum())
    throttle = flight.throttle
    late_throttle = Series(throttle.time_s, np.where(throttle.time_s > half, 0.9, throttle.values))
    scrambled = replace(flight, pitch_rad=pitch, roll_rad=np.where(late, 0.3, flight.roll_rad), throttle=late_throttle)
    settings = alfa_replay.UNTUNED
    assert tuning.alfa_objective(scrambled, settings) == tuning.alfa_objective(flight, settings)
    # the logged throttle the tuned replay flies with is read up to the middle only
    tuned = alfa_replay.TUNED
    assert tuned.throttle is alfa_replay.ThrottleSource.LOGGED
    assert tuning.alfa_objective(scrambled, tuned) == tuning.alfa_objective(flight, tuned)
    # and the held-out statistics do move (the scrambling is real)
    span = TimeSpan(60.0, 64.0)
    assert (
        replay(scrambled, AlfaSegment.TEST, settings, span=span).pitch_error
        != replay(flight, AlfaSegment.TEST, settings, span=span).pitch_error
    )


def test_settings_outside_px4_ranges_are_refused():
    with pytest.raises(ValueError, match="FW_P_TC: 5 is above the maximum 1"):
        alfa_replay.UNTUNED.with_params(FW_P_TC=5.0)


def test_the_glide_flies_without_throttle(flight):
    r = replay(flight, AlfaSegment.GLIDE, span=TimeSpan(flight.engine_cut_s, flight.engine_cut_s + 6.0))
    after_spool_down = r.trace_time_s > r.start_s + 1.0  # the ESC's 0.1 s lag from the last throttle
    assert np.all(r.trace["throttle"][after_spool_down] < 1e-4)
    assert r.glide["sim_sink_mps"] > 0.0 and r.glide["log_sink_mps"] > 0.0


def test_the_t28_pitches_down_at_the_stall():
    """With ArduPlane's integrator limit on the elevator (2/3 of the up throw) and the motor off, the T-28 settles
    just past its stall, not in a deep stall: the wing's pitch break (carbonz_t28.xml, Pitch_stall_break) limits
    the angle of attack the elevator can hold. Without the break the same elevator held ~48° and sank ~9 m/s."""
    fdm = JSBSimFDM(resolve_model("carbonz_t28", DEFAULT_AIRCRAFT_DIR), 1 / 120)
    fdm.initialize(InitialState(40.0, -80.0, 300.0, 0.0, 14.0), Environment(), seed=0, trim=True)
    fdm["fcs/throttle-cmd-norm[0]"] = 0.0
    alpha_deg = []
    for _ in range(6 * 120):
        fdm["fcs/elevator-cmd-norm"] = -2.0 / 3.0
        fdm.run()
        alpha_deg.append(fdm["aero/alpha-deg"])
    settled = np.array(alpha_deg[-3 * 120 :])
    assert 11.2 < settled.mean() < 20.0  # beyond CLmax's 11.2°, well short of a deep stall (14.5° today)
    assert -fdm["velocities/h-dot-fps"] * 0.3048 < 3.0  # sinking (1.6 m/s today), not falling


def test_the_engine_cut_glide_keeps_the_aircraft_in_the_air_and_sinks_as_logged(flight):
    """The glide (never tuned on) to the end of the log: no ground contact, the tuned replay sinking 1.65 m/s
    (logged 1.36; the fourth round's 1.81), the second round's settings 1.33 m/s; without the pitch break at the
    stall the second round's settings sank 3.09 m/s and reached the ground 0.75 s before the log's end."""
    tuned, second = (replay(flight, AlfaSegment.GLIDE, s) for s in (alfa_replay.TUNED, alfa_replay.SECOND_ROUND))
    for r in (tuned, second):
        assert not r.diverged
        assert r.trace_time_s[-1] > flight.end_s - 0.5
    assert tuned.glide["sim_sink_mps"] < 2.6
    assert abs(second.glide["sim_sink_mps"] - second.glide["log_sink_mps"]) < 0.6


def test_the_stall_break_follows_the_static_stability_the_model_flies_with():
    """The break's dCm/dCL is −(x + 0.19078), the CG's distance behind the wing's aerodynamic centre
    x = (0.84975 + Cma)/CLa following from Cma (the build-up in carbonz_t28.xml): −0.2830 with the file's Cma,
    −0.3325 with half of it (a CG further aft takes more of the wing's moment away when it stalls)."""
    fdm = JSBSimFDM(resolve_model("carbonz_t28", DEFAULT_AIRCRAFT_DIR), 1 / 120)
    fdm.initialize(InitialState(40.0, -80.0, 300.0, 0.0, 16.0), Environment(), seed=0, trim=True)
    assert fdm["aero/t28/stall-break-per-dcl"] == pytest.approx(-(0.84975 - 0.44) / 4.445 - 0.19078, abs=1e-6)
    fdm["aero/t28/cma-scale"] = 0.5
    fdm.run()
    assert fdm["aero/t28/stall-break-per-dcl"] == pytest.approx(-(0.84975 - 0.22) / 4.445 - 0.19078, abs=1e-6)


def test_replay_coefficients_are_checked_by_name_and_value():
    with pytest.raises(ValueError, match=r"CMX: not a T-28 coefficient a replay sets \(one of CMQ, CMA_SCALE, CMDE, "):
        alfa_replay.ReplaySettings(airframe=(("CMX", 1.0),))
    with pytest.raises(ValueError, match="CMQ: nan is not finite"):
        alfa_replay.ReplaySettings(airframe=(("CMQ", float("nan")),))
    s = alfa_replay.ReplaySettings(airframe=(("CMQ", -12.0),))
    assert s.coefficient("CMQ") == -12.0 and s.coefficient("CMDE") == alfa_replay.AIRFRAME_DEFAULTS["CMDE"] == -0.95


def test_the_logged_throttle_drives_the_motor_through_the_esc_law(flight):
    """With ThrottleSource.LOGGED (and no speed loop on top) the motor's power fraction is the logged throttle, held
    between its ~2.5 Hz messages, to the power esc_exponent: wherever the held value has not changed for 0.6 s
    (the motor's 0.1 s lag settled), the simulated throttle is exactly that."""
    span = TimeSpan(10.0, 50.0)
    logged = replace(
        alfa_replay.TUNED,
        throttle=alfa_replay.ThrottleSource.LOGGED,
        speed_p_per_mps=0.0,
        speed_i_per_m=0.0,
        esc_exponent=2.0,
    )
    r = replay(flight, AlfaSegment.TUNE, logged, span=span)
    t = r.trace_time_s
    held = flight.throttle.hold(t)
    log = flight.throttle
    changed_at = log.time_s[np.r_[0, np.nonzero(np.diff(log.values))[0] + 1]]  # when each new value arrived
    since_change = t - changed_at[np.searchsorted(changed_at, t, side="right") - 1]
    settled = (since_change > 0.6) & (t > r.start_s + 0.6)
    assert settled.sum() > 20
    assert np.allclose(r.trace["throttle"][settled], held[settled] ** 2.0, atol=1e-3)
    cubed = replay(flight, AlfaSegment.TUNE, replace(logged, esc_exponent=3.0), span=span)
    assert np.allclose(cubed.trace["throttle"][settled], held[settled] ** 3.0, atol=1e-3)
    # the speed loop's own throttle does not follow the log (its mean is the trimmed throttle's, ~0.13)
    speed_loop = replay(flight, AlfaSegment.TUNE, alfa_replay.THIRD_ROUND, span=span)
    assert np.abs(speed_loop.trace["throttle"][settled] - held[settled] ** 2.0).mean() > 0.02


def test_a_bad_esc_exponent_is_refused():
    for bad in (float("nan"), 0.0, 9.0):
        with pytest.raises(ValueError, match=f"esc_exponent: {bad} must be within 0.5..4"):
            alfa_replay.ReplaySettings(esc_exponent=bad)


def test_the_t28_has_its_tails_downwash_lag():
    """Cmα̇ and CLα̇ of the tail's downwash lag (Nelson, *Flight Stability and Automatic Control*, §2.6 and
    §3.3): Cmq and CLq of the tail times dε/dα = 0.4995 (carbonz_t28.xml), −8.4·0.4995 and 3.5·0.4995; the moment
    opposes α̇ in an elevator step and has the size qS·c·(c/2V)·α̇·Cmα̇."""
    fdm = JSBSimFDM(resolve_model("carbonz_t28", DEFAULT_AIRCRAFT_DIR), 1 / 120)
    fdm.initialize(InitialState(40.0, -80.0, 300.0, 0.0, 16.0), Environment(), seed=0, trim=True)
    assert fdm["aero/t28/cmadot"] == pytest.approx(-8.4 * 0.4995, abs=0.01)
    assert fdm["aero/t28/cladot"] == pytest.approx(3.5 * 0.4995, abs=0.01)
    checked = 0
    for _ in range(120):
        fdm["fcs/elevator-cmd-norm"] = -0.3
        fdm.run()
        alphadot = fdm["aero/alphadot-rad_sec"]
        if abs(alphadot) > 0.05:
            moment = fdm["aero/moment/Pitch_alphadot"]
            expected = (
                fdm["aero/qbar-area"] * fdm["metrics/cbarw-ft"] * fdm["aero/ci2vel"] * alphadot * fdm["aero/t28/cmadot"]
            )
            assert moment == pytest.approx(expected, rel=1e-6)
            assert moment * alphadot < 0.0
            checked += 1
    assert checked > 10
