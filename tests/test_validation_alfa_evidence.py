"""What the ALFA replay is missing (validation/alfa_evidence.py): its checks read the tuning half only, and what
they found holds (the replay's elevator is the logged one; no linear correction of the logged inputs helps)."""

from dataclasses import replace

import numpy as np
import pytest

from imflysim.validation import alfa_evidence, alfa_replay
from imflysim.validation.alfa import Series, load_alfa
from imflysim.validation.tool import ALFA_DIR


@pytest.fixture(scope="module")
def flight():
    return load_alfa(ALFA_DIR)


@pytest.fixture(scope="module")
def tuned_evidence(flight):
    return alfa_evidence.evidence(flight, alfa_replay.TUNED)


def test_the_logged_elevator_is_read_in_the_replays_sign_and_scale():
    """1500 µs is neutral, ±400 µs the full throw, a higher PWM nose down (JSBSim's +1)."""
    assert np.allclose(alfa_evidence.elevator_norm([1100.0, 1500.0, 1700.0, 1900.0]), [-1.0, 0.0, 0.5, 1.0])


def test_the_replays_elevator_follows_the_logged_one_while_its_pitch_does_not(flight, tuned_evidence):
    """The replay's pitch loop makes the elevator the real aircraft's autopilot made (correlation 0.94 on the tuning
    half's scored part, a difference of a third of the elevator's own spread): the pitch error left is the airframe's
    or the air's answer to the same elevator, not the loop's. Reversing the log's sign would make it negative."""
    ev = tuned_evidence
    assert ev.elevator_correlation > 0.85
    assert ev.elevator_difference_std < 0.6 * ev.elevator_logged_std
    assert ev.pitch_error_variance_deg2 > 1.0  # while the pitch error stays well above the paper's 0.476


def test_the_evidence_reads_the_tuning_half_only(flight, tuned_evidence):
    """Everything measured or logged after the middle of the normal flight scrambled: the same evidence."""
    half = flight.engine_cut_s / 2

    def late(s: Series, value: float) -> Series:
        return Series(s.time_s, np.where(s.time_s > half, value, s.values))

    late_attitude = flight.attitude_time_s > half
    scrambled = replace(
        flight,
        pitch_rad=np.where(late_attitude, 0.2, flight.pitch_rad),
        roll_rad=np.where(late_attitude, -0.4, flight.roll_rad),
        airspeed_mps=late(flight.airspeed_mps, 30.0),
        throttle=late(flight.throttle, 0.9),
        elevator_pwm_us=late(flight.elevator_pwm_us, 1900.0),
        alt_amsl_m=late(flight.alt_amsl_m, 0.0),
    )
    assert alfa_evidence.evidence(scrambled, alfa_replay.TUNED) == tuned_evidence


def test_no_linear_correction_of_the_logged_inputs_beats_the_replay(flight, tuned_evidence):
    """Blocked cross-validation inside the tuning half: a ridge-regressed filter of the commands, the logged throttle
    and the replay's own pitch, fitted to the replay's error on three blocks, leaves at least the replay's own error
    variance on the fourth, at every ridge λ (what is left is not a linear term of these inputs)."""
    left = alfa_evidence.cross_validated_correction(flight, alfa_replay.TUNED)
    assert set(left) == set(alfa_evidence.RIDGE_LAMBDAS)
    assert min(left.values()) > 0.95 * tuned_evidence.pitch_error_variance_deg2


@pytest.fixture(scope="module")
def tuned_decomposition(flight):
    return alfa_evidence.pitch_decomposition(flight, alfa_replay.TUNED)


def test_the_pitch_decomposition_reads_the_tuning_half_only(flight, tuned_decomposition):
    """The fifth round's split of the pitch error into its flight-path-angle and angle-of-attack parts: everything
    logged after the middle of the normal flight scrambled (the vertical velocity too), the same split."""
    half = flight.engine_cut_s / 2

    def late(s: Series, value: float) -> Series:
        after = s.time_s > half
        return Series(s.time_s, np.where(after[:, None] if s.values.ndim > 1 else after, value, s.values))

    late_attitude = flight.attitude_time_s > half
    scrambled = replace(
        flight,
        pitch_rad=np.where(late_attitude, 0.2, flight.pitch_rad),
        airspeed_mps=late(flight.airspeed_mps, 30.0),
        alt_amsl_m=late(flight.alt_amsl_m, 0.0),
        vel_ned_mps=late(flight.vel_ned_mps, 5.0),
    )
    assert alfa_evidence.pitch_decomposition(scrambled, alfa_replay.TUNED) == tuned_decomposition


def test_the_climb_angle_part_follows_the_logged_climb(flight, tuned_decomposition):
    """A logged vertical velocity 1 m/s further down (a sink the replay does not have) moves the error's γ part by
    about +asin(1/V_tas) (+3.5° at 16.5 m/s) and its α part by as much the other way; the pitch error itself, which
    does not read the climb (the replay's initial state does: the sink starts after it), stays."""
    v = flight.vel_ned_mps
    after_start = (v.time_s > 2.0)[:, None] * np.array([0.0, 0.0, 1.0])
    sinking = replace(flight, vel_ned_mps=Series(v.time_s, v.values + after_start))
    d = alfa_evidence.pitch_decomposition(sinking, alfa_replay.TUNED)
    ref = tuned_decomposition
    assert d.variance_deg2 == ref.variance_deg2
    shift = d.gamma_mean_deg - ref.gamma_mean_deg
    assert 2.5 < shift < 4.5
    assert d.alpha_mean_deg - ref.alpha_mean_deg == pytest.approx(-shift, abs=1e-9)


def test_the_decompositions_bands_split_the_error(tuned_decomposition):
    """The disjoint bands' powers add up to the variance (0–0.05, 0.05–0.5 and 0.5–2 Hz cover the periodogram), and the
    phugoid band carries most of it (1.34 of 1.72 deg² on the tuned replay)."""
    bands = {b.band_hz: b for b in tuned_decomposition.bands}
    disjoint = [(0.0, 0.05), (0.05, 0.5), (0.5, 2.0)]
    assert sum(bands[b].error_power_deg2 for b in disjoint) == pytest.approx(
        tuned_decomposition.variance_deg2, rel=1e-6
    )
    assert bands[(0.05, 0.5)].error_power_deg2 > 0.5 * tuned_decomposition.variance_deg2
