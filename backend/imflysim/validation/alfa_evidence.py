"""What the ALFA replay is missing, by the numbers, on the tuning half only.

The fourth round's question (docs/validation.md): the tuned replay's pitch error is ~4× the
paper's figure; which logged signal, or which part of the model, carries the difference? Each
check compares the replay of the **tuning half** (:attr:`AlfaSegment.TUNE`, scored from
:data:`~imflysim.validation.tuning.ALFA_SETTLE_S` after its start, as the tuner scores it) with
a signal the log has and the replay does not use, or replays a what-if flight:

- **airspeed**: the replay's against the measured one (a speed error is a pitch error in the phugoid band);
- **throttle**: the replay's against the logged one (``vfr_hud``);
- **elevator**: the replay's against the servo output ArduPilot logged (``mavros-rc-out`` channel 2,
  PWM (µs) → normalised by :func:`elevator_norm`). If the replay's elevator matches the real one while its
  pitch does not, the difference is the airframe's (or the air's) answer to the same elevator, not the loop;
- **bank**: how much of the pitch error in the turns a linear term of the bank error explains;
- **height**: how far below or above the logged energy height (h + V²/2g) the replay drifts;
- **what-ifs** (:func:`what_ifs`): the replay with the measured airspeed as its speed command (an oracle
  no replay has), and in the logged wind plus the gust that groundspeed − airspeed carries along the heading;
- **the pitch error's parts** (:func:`pitch_decomposition`, the fifth round): pitch = flight-path angle γ + (pitch − γ),
  the angle-of-attack part (wings level); the error's γ part (the replay's climb angle against the log's, each from
  its vertical velocity over its true airspeed) and its α part, and the airspeed and energy-height errors'
  correlation with each, band by band (:data:`DECOMPOSITION_BANDS_HZ`);
- **a linear correction** (:func:`cross_validated_correction`): the pitch error variance left when a
  ridge-regressed linear filter of the logged inputs (commanded pitch, squared commanded bank, commanded
  airspeed, logged throttle, over their last 4 s) and of the replay's own pitch predicts the replay's error,
  in blocked cross-validation inside the tuning half (each block predicted by a fit to the others; a large
  ridge λ leaves the replay's own error).

``python -m imflysim.validation.alfa_evidence`` prints them for the tuned settings; nothing here looks at the
held-out half.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace

import numpy as np

from imflysim.validation.alfa import AlfaFlight, Series
from imflysim.validation.alfa_energy import GRAVITY_MPS2, RHO0_KGPM3, isa_density_kgpm3
from imflysim.validation.alfa_replay import THIRD_ROUND, AlfaReplay, AlfaSegment, ReplaySettings, replay
from imflysim.validation.tuning import ALFA_SETTLE_S

ELEVATOR_PWM_CENTRE_US = 1500.0
ELEVATOR_PWM_THROW_US = 400.0
"""ArduPilot's default servo range, 1100–1900 µs (SERVOn_MIN/MAX/TRIM); the log's elevator stays within 1178–1593."""
TURN_BANK_DEG = 25.0
FILTER_HISTORY_S = 4.0
CV_BLOCKS = 4
RIDGE_LAMBDAS = (1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6)
DECOMPOSITION_BANDS_HZ = ((0.0, 0.05), (0.05, 0.5), (0.05, 0.2), (0.2, 0.5), (0.5, 2.0))
"""The pitch decomposition's bands (the 2.47 Hz samples reach 1.24 Hz); 0.05–0.5 Hz is the phugoid's and turns'."""


def elevator_norm(pwm_us):
    """The logged elevator servo PWM as a normalised deflection in JSBSim's sign (+1 = full nose down).

    The sign is the log's: the PWM rises where the replay's elevator goes nose down (their correlation on the
    tuning half is +0.95).
    """
    return (np.asarray(pwm_us, dtype=float) - ELEVATOR_PWM_CENTRE_US) / ELEVATOR_PWM_THROW_US


@dataclass(frozen=True)
class Evidence:
    pitch_error_variance_deg2: float
    airspeed_error_rms_mps: float
    """Replay − measured airspeed."""
    airspeed_tracking_std_mps: float
    """Measured − commanded airspeed: the real aircraft's own speed error."""
    throttle_logged_mean: float
    throttle_replay_mean: float
    throttle_correlation: float
    elevator_correlation: float
    elevator_difference_mean: float
    """Replay − logged elevator (normalised, + = the replay more nose down)."""
    elevator_difference_std: float
    elevator_logged_std: float
    pitch_error_elevator_correlation: float
    turn_samples: int
    turn_share: float
    """Share of the squared pitch error (about its mean) in turns beyond TURN_BANK_DEG."""
    turn_variance_deg2: float
    turn_variance_without_bank_error_deg2: float
    pitch_per_bank_error: float
    energy_height_drift_m: float
    """Replay − logged energy height (h + V²/2g), end of the scored part minus its start."""


def _scored(r: AlfaReplay, settle_s: float) -> np.ndarray:
    return r.compare_time_s > r.start_s + settle_s


def evidence(flight: AlfaFlight, settings: ReplaySettings, settle_s: float = ALFA_SETTLE_S) -> Evidence:
    """The checks of the module docstring for one replay of the tuning half."""
    r = replay(flight, AlfaSegment.TUNE, settings)
    if r.diverged or r.pitch_error is None:
        raise ValueError(f"the tuning half's replay diverged: {r.diverged or 'too few measurements'}")
    t0, t1 = r.start_s + settle_s, float(r.trace_time_s[-1])
    tt, trace = r.trace_time_s, r.trace

    def window(s: Series) -> tuple[np.ndarray, np.ndarray]:
        m = (s.time_s > t0) & (s.time_s <= t1)
        return s.time_s[m], s.values[m]

    ta, airspeed = window(flight.airspeed_mps)
    airspeed_error = np.interp(ta, tt, trace["airspeed_mps"]) - airspeed
    tracking = airspeed - flight.airspeed_cmd_mps.hold(ta)
    tth, throttle = window(flight.throttle)
    throttle_replay = np.interp(tth, tt, trace["throttle"])
    te, pwm = window(flight.elevator_pwm_us)
    elevator_log = elevator_norm(pwm)
    elevator_replay = np.interp(te, tt, trace["elevator"])
    elevator_difference = elevator_replay - elevator_log

    scored = _scored(r, settle_s)
    ct = r.compare_time_s[scored]
    e = r.pitch_errors_deg[scored]
    bank = np.abs(r.measured_roll_deg[scored])
    bank_error = np.abs(r.simulated_roll_deg[scored]) - bank
    turn = bank > TURN_BANK_DEG
    centred = e - e.mean()
    design = np.stack([bank_error[turn], np.ones(int(turn.sum()))], axis=1)
    coef, *_ = np.linalg.lstsq(design, e[turn], rcond=None)
    left = e[turn] - design @ coef

    th, alt = window(flight.alt_amsl_m)
    energy_log = alt + flight.airspeed_mps.interp(th) ** 2 / (2 * GRAVITY_MPS2)
    energy_replay = np.interp(th, tt, trace["alt_amsl_m"] + trace["airspeed_mps"] ** 2 / (2 * GRAVITY_MPS2))
    drift = energy_replay - energy_log
    return Evidence(
        pitch_error_variance_deg2=float(e.var(ddof=1)),
        airspeed_error_rms_mps=float(np.sqrt(np.mean(airspeed_error**2))),
        airspeed_tracking_std_mps=float(tracking.std()),
        throttle_logged_mean=float(throttle.mean()),
        throttle_replay_mean=float(throttle_replay.mean()),
        throttle_correlation=float(np.corrcoef(throttle, throttle_replay)[0, 1]),
        elevator_correlation=float(np.corrcoef(elevator_log, elevator_replay)[0, 1]),
        elevator_difference_mean=float(elevator_difference.mean()),
        elevator_difference_std=float(elevator_difference.std()),
        elevator_logged_std=float(elevator_log.std()),
        pitch_error_elevator_correlation=float(np.corrcoef(e, np.interp(ct, te, elevator_difference))[0, 1]),
        turn_samples=int(turn.sum()),
        turn_share=float((centred[turn] ** 2).sum() / (centred**2).sum()),
        turn_variance_deg2=float(e[turn].var(ddof=1)),
        turn_variance_without_bank_error_deg2=float(left.var(ddof=1)),
        pitch_per_bank_error=float(coef[0]),
        energy_height_drift_m=float(drift[-1] - drift[0]),
    )


@dataclass(frozen=True)
class BandParts:
    """One band of :class:`PitchDecomposition` (powers as variance shares of the scored samples, deg²)."""

    band_hz: tuple[float, float]
    error_power_deg2: float
    gamma_power_deg2: float
    alpha_power_deg2: float
    gamma_alpha_correlation: float
    airspeed_gamma_correlation: float
    """The airspeed error's (replay − measured) correlation with the error's γ part in this band."""
    airspeed_alpha_correlation: float
    energy_gamma_correlation: float
    """The energy-height error's (replay − log) correlation with the γ part in this band."""
    energy_alpha_correlation: float
    airspeed_error_correlation: float
    """The airspeed error's correlation with the pitch error itself in this band."""
    energy_error_correlation: float


@dataclass(frozen=True)
class PitchDecomposition:
    """The pitch error split as pitch = γ + (pitch − γ): the flight-path-angle part and the angle-of-attack part."""

    variance_deg2: float
    gamma_variance_deg2: float
    """Of the γ part: the replay's climb angle − the log's."""
    alpha_variance_deg2: float
    """Of the α part: (pitch − γ) of the replay − of the log."""
    gamma_alpha_covariance_deg2: float
    """The two parts' covariance (variance = γ + α + 2 × this)."""
    gamma_mean_deg: float
    alpha_mean_deg: float
    airspeed_error_rms_mps: float
    airspeed_error_mean_mps: float
    energy_error_std_m: float
    bands: tuple[BandParts, ...]


def _climb_angle_deg(climb_mps, cas_mps, alt_amsl_m) -> np.ndarray:
    tas = np.asarray(cas_mps) * np.sqrt(RHO0_KGPM3 / isa_density_kgpm3(alt_amsl_m))
    return np.degrees(np.arcsin(np.clip(np.asarray(climb_mps) / np.maximum(tas, 1.0), -1.0, 1.0)))


def _band(x: np.ndarray, band_hz: tuple[float, float], rate_hz: float) -> np.ndarray:
    spectrum = np.fft.rfft(x - x.mean())
    freq = np.fft.rfftfreq(x.size, 1.0 / rate_hz)
    spectrum[(freq < band_hz[0]) | (freq >= band_hz[1])] = 0.0
    return np.fft.irfft(spectrum, n=x.size)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    den = float(np.sqrt((a @ a) * (b @ b)))
    return float(a @ b) / den if den > 0 else 0.0


def pitch_decomposition(
    flight: AlfaFlight, settings: ReplaySettings, settle_s: float = ALFA_SETTLE_S
) -> PitchDecomposition:
    """The tuning half's scored pitch error in its γ and α parts, at the measurement instants.

    γ = asin(climb / V_tas) for both: the replay's from its vertical speed and airspeed; the log's from the logged
    vertical velocity (``nav_info-velocity``, 19 Hz) and the measured airspeed (V_tas = V_cas·√(ρ0/ρ) at the
    altitude). The bands are of the samples' periodogram (as :mod:`~imflysim.validation.error_profile`'s);
    band powers are shares of the variance (they add up to it over disjoint bands)."""
    r = replay(flight, AlfaSegment.TUNE, settings)
    if r.diverged or r.pitch_error is None:
        raise ValueError(f"the tuning half's replay diverged: {r.diverged or 'too few measurements'}")
    t1 = float(r.trace_time_s[-1])
    tt, trace = r.trace_time_s, r.trace
    scored = _scored(r, settle_s)
    ct = r.compare_time_s[scored]

    def logged(s: Series) -> np.ndarray:
        m = s.time_s <= t1
        return np.interp(ct, s.time_s[m], s.values[m] if s.values.ndim == 1 else s.values[m, 2])

    airspeed_log = logged(flight.airspeed_mps)
    alt_log = logged(flight.alt_amsl_m)
    gamma_log = _climb_angle_deg(-logged(flight.vel_ned_mps), airspeed_log, alt_log)
    airspeed_sim = np.interp(ct, tt, trace["airspeed_mps"])
    alt_sim = np.interp(ct, tt, trace["alt_amsl_m"])
    gamma_sim = _climb_angle_deg(np.interp(ct, tt, trace["climb_mps"]), airspeed_sim, alt_sim)
    e = r.pitch_errors_deg[scored]
    gamma_part = gamma_sim - gamma_log
    alpha_part = e - gamma_part
    airspeed_error = airspeed_sim - airspeed_log
    energy_error = (alt_sim + airspeed_sim**2 / (2 * GRAVITY_MPS2)) - (alt_log + airspeed_log**2 / (2 * GRAVITY_MPS2))
    rate_hz = 1.0 / float(np.median(np.diff(ct)))
    n = e.size
    bands = []
    for band in DECOMPOSITION_BANDS_HZ:
        parts = [_band(x, band, rate_hz) for x in (e, gamma_part, alpha_part, airspeed_error, energy_error)]
        be, bg, ba, bv, bh = parts
        bands.append(
            BandParts(
                band_hz=band,
                error_power_deg2=float(be @ be) / (n - 1),
                gamma_power_deg2=float(bg @ bg) / (n - 1),
                alpha_power_deg2=float(ba @ ba) / (n - 1),
                gamma_alpha_correlation=_corr(bg, ba),
                airspeed_gamma_correlation=_corr(bv, bg),
                airspeed_alpha_correlation=_corr(bv, ba),
                energy_gamma_correlation=_corr(bh, bg),
                energy_alpha_correlation=_corr(bh, ba),
                airspeed_error_correlation=_corr(bv, be),
                energy_error_correlation=_corr(bh, be),
            )
        )
    cov = np.cov(gamma_part, alpha_part)
    return PitchDecomposition(
        variance_deg2=float(e.var(ddof=1)),
        gamma_variance_deg2=float(cov[0, 0]),
        alpha_variance_deg2=float(cov[1, 1]),
        gamma_alpha_covariance_deg2=float(cov[0, 1]),
        gamma_mean_deg=float(gamma_part.mean()),
        alpha_mean_deg=float(alpha_part.mean()),
        airspeed_error_rms_mps=float(np.sqrt(np.mean(airspeed_error**2))),
        airspeed_error_mean_mps=float(airspeed_error.mean()),
        energy_error_std_m=float(energy_error.std(ddof=1)),
        bands=tuple(bands),
    )


def decomposition_lines(d: PitchDecomposition) -> list[str]:
    out = [
        f"pitch error {d.variance_deg2:.3f} deg² = γ part {d.gamma_variance_deg2:.3f} + α part "
        f"{d.alpha_variance_deg2:.3f} + 2 × covariance {d.gamma_alpha_covariance_deg2:+.3f}; airspeed error "
        f"{d.airspeed_error_rms_mps:.2f} m/s RMS (mean {d.airspeed_error_mean_mps:+.2f}), energy-height error std "
        f"{d.energy_error_std_m:.2f} m",
        "band (Hz)    error   γ part  α part  corr(γ,α)  airspeed err. with error / γ / α   "
        "energy err. with error / γ / α",
    ]
    for b in d.bands:
        lo, hi = b.band_hz
        out.append(
            f"{lo:4.2f}-{hi:4.2f}  {b.error_power_deg2:6.3f}  {b.gamma_power_deg2:6.3f}  {b.alpha_power_deg2:6.3f}"
            f"  {b.gamma_alpha_correlation:+9.2f}  {b.airspeed_error_correlation:+13.2f} / "
            f"{b.airspeed_gamma_correlation:+5.2f} / {b.airspeed_alpha_correlation:+5.2f}  "
            f"{b.energy_error_correlation:+17.2f} / {b.energy_gamma_correlation:+5.2f} / "
            f"{b.energy_alpha_correlation:+5.2f}"
        )
    return out


def gust_wind(flight: AlfaFlight) -> Series:
    """The logged wind plus the gust along the heading that groundspeed − airspeed carries, at the airspeed's rate.

    Gust = (ground velocity − logged wind) along the heading − true airspeed (the measured airspeed × √(ρ0/ρ)
    at the flight's ~380 m, 1.019); added to the wind along the heading (a tailwind gust is positive).
    """
    a = flight.airspeed_mps
    changed = np.nonzero(np.diff(a.values) != 0)[0] + 1
    t = a.time_s[changed]
    yaw = np.interp(t, flight.attitude_time_s, np.unwrap(flight.yaw_rad))
    v, w = flight.vel_ned_mps, flight.wind_ned_mps
    wind = np.stack([np.interp(t, w.time_s, w.values[:, j]) for j in range(3)], axis=1)
    air_n = np.interp(t, v.time_s, v.values[:, 0]) - wind[:, 0]
    air_e = np.interp(t, v.time_s, v.values[:, 1]) - wind[:, 1]
    gust = air_n * np.cos(yaw) + air_e * np.sin(yaw) - a.values[changed] * 1.019
    return Series(t, wind + np.stack([gust * np.cos(yaw), gust * np.sin(yaw), np.zeros_like(t)], axis=1))


def _objective_parts(r: AlfaReplay, settle_s: float) -> tuple[float, float]:
    scored = _scored(r, settle_s)
    return float(r.pitch_errors_deg[scored].var(ddof=1)), float(r.pitch_errors_deg[scored].mean())


def what_ifs(flight: AlfaFlight, settings: ReplaySettings, settle_s: float = ALFA_SETTLE_S) -> dict[str, tuple]:
    """(pitch error variance, mean, why it diverged) on the tuning half's scored part: as logged, and two what-if
    flights. The oracle's speed loop is the settings' own, or the third round's when the settings fly without one."""
    speed_loop = settings
    if settings.speed_p_per_mps == 0.0 and settings.speed_i_per_m == 0.0:
        speed_loop = replace(
            settings, speed_p_per_mps=THIRD_ROUND.speed_p_per_mps, speed_i_per_m=THIRD_ROUND.speed_i_per_m
        )
    runs = {
        "as logged": (flight, settings),
        "speed command = the measured airspeed (an oracle)": (
            replace(flight, airspeed_cmd_mps=flight.airspeed_mps),
            speed_loop,
        ),
        "wind = logged + groundspeed - airspeed gust": (replace(flight, wind_ned_mps=gust_wind(flight)), settings),
    }
    out = {}
    for name, (f, s) in runs.items():
        r = replay(f, AlfaSegment.TUNE, s)
        out[name] = (*_objective_parts(r, settle_s), r.diverged)
    return out


def _history(signal_at, t: np.ndarray, rate_hz: float, history_s: float) -> np.ndarray:
    lags = np.arange(0.0, history_s + 1e-9, 1.0 / rate_hz)
    return np.stack([signal_at(t - lag) for lag in lags], axis=1)


def cross_validated_correction(
    flight: AlfaFlight, settings: ReplaySettings, settle_s: float = ALFA_SETTLE_S
) -> dict[float, float]:
    """Ridge λ → the pitch error variance (deg²) left after the linear correction of the replay's error, each of
    CV_BLOCKS contiguous blocks of the tuning half's scored part predicted by a fit to the other blocks."""
    r = replay(flight, AlfaSegment.TUNE, settings)
    scored = _scored(r, settle_s)
    t = r.compare_time_s[scored]
    rate_hz = 1.0 / float(np.median(np.diff(t)))
    offset_rad = math.radians(settings.pitch_offset_deg)
    columns = [
        _history(lambda x: np.degrees(flight.pitch_cmd_rad.hold(x) + offset_rad), t, rate_hz, FILTER_HISTORY_S),
        _history(lambda x: np.degrees(flight.roll_cmd_rad.hold(x)) ** 2 / 100.0, t, rate_hz, FILTER_HISTORY_S),
        _history(flight.airspeed_cmd_mps.hold, t, rate_hz, FILTER_HISTORY_S),
        _history(lambda x: 10.0 * flight.throttle.hold(x), t, rate_hz, FILTER_HISTORY_S),
        _history(lambda x: np.interp(x, r.trace_time_s, r.trace["pitch_deg"]), t, rate_hz, FILTER_HISTORY_S),
    ]
    x = np.concatenate(columns, axis=1)
    y = r.measured_pitch_deg[scored] - r.simulated_pitch_deg[scored]
    block = np.minimum((np.arange(t.size) * CV_BLOCKS) // t.size, CV_BLOCKS - 1)
    out = {}
    for lam in RIDGE_LAMBDAS:
        predicted = np.empty_like(y)
        for b in range(CV_BLOCKS):
            fit, test = block != b, block == b
            mean_x, mean_y = x[fit].mean(axis=0), y[fit].mean()
            xc = x[fit] - mean_x
            w = np.linalg.solve(xc.T @ xc + lam * np.eye(x.shape[1]), xc.T @ (y[fit] - mean_y))
            predicted[test] = (x[test] - mean_x) @ w + mean_y
        out[lam] = float((y - predicted).var(ddof=1))
    return out


def lines(ev: Evidence) -> list[str]:
    return [
        f"pitch error variance (scored part): {ev.pitch_error_variance_deg2:.3f} deg²",
        f"airspeed: replay − measured {ev.airspeed_error_rms_mps:.2f} m/s RMS (the real aircraft's own error "
        f"against its command: {ev.airspeed_tracking_std_mps:.2f} m/s std)",
        f"throttle: logged mean {ev.throttle_logged_mean:.3f}, the replay's {ev.throttle_replay_mean:.3f}, "
        f"correlation {ev.throttle_correlation:+.2f}",
        f"elevator: replay vs logged servo, correlation {ev.elevator_correlation:+.3f}; difference mean "
        f"{ev.elevator_difference_mean:+.3f}, std {ev.elevator_difference_std:.3f} (the logged elevator's std "
        f"{ev.elevator_logged_std:.3f}); the pitch error's correlation with it "
        f"{ev.pitch_error_elevator_correlation:+.2f}",
        f"turns beyond {TURN_BANK_DEG:.0f}° of bank: {ev.turn_samples} samples, {100 * ev.turn_share:.0f} % of the "
        f"squared error; their variance {ev.turn_variance_deg2:.3f} → {ev.turn_variance_without_bank_error_deg2:.3f} "
        f"deg² without a linear term of the bank error ({ev.pitch_per_bank_error:+.2f}° of pitch per degree)",
        f"energy height: the replay drifts {ev.energy_height_drift_m:+.1f} m against the log over the scored part",
    ]


def main() -> int:
    from imflysim.validation import alfa_replay
    from imflysim.validation.alfa import load_alfa
    from imflysim.validation.error_profile import measurement_jitter_deg2
    from imflysim.validation.tool import ALFA_DIR

    flight = load_alfa(ALFA_DIR)
    half = alfa_replay.segment_span(flight, AlfaSegment.TUNE)
    inside = (flight.attitude_time_s > half.start_s) & (flight.attitude_time_s <= half.end_s)
    jitter = measurement_jitter_deg2(np.degrees(flight.pitch_rad[inside]))
    print(f"tuning half: the measured pitch's own jitter (white-noise bound) {jitter:.3f} deg²")
    variants = {
        "third round (speed loop)": alfa_replay.THIRD_ROUND,
        "fourth round (the logged throttle)": alfa_replay.FOURTH_ROUND,
        "tuned (now: the fifth round, the energy balance's thrust)": alfa_replay.TUNED,
    }
    for label, settings in variants.items():
        print(f"tuning half, {label}:")
        for line in lines(evidence(flight, settings)):
            print("  " + line)
        for line in decomposition_lines(pitch_decomposition(flight, settings)):
            print("  " + line)
        for name, (variance, mean, diverged) in what_ifs(flight, settings).items():
            print(f"  what-if, {name}: variance {variance:.3f} deg², mean {mean:+.3f}° {diverged}".rstrip())
        corrections = cross_validated_correction(flight, settings)
        print(
            "  linear correction of the logged inputs + the replay, blocked cross-validation: "
            + ", ".join(f"λ {lam:g}: {v:.3f}" for lam, v in corrections.items())
            + " deg²"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
