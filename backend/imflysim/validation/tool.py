"""``imflysim validate``: run the replays, print the figures, write the report.

:func:`validate` is the command's body (the CLI only parses arguments): it loads the
flights (the vendored copies in ``validation/data/`` unless ``data_dir`` says otherwise),
runs the chosen segments, prints the statistics the paper prints, writes the Markdown
report with its figures, and returns the exit code: 0, or :data:`EXIT_DIVERGED` when a
replay diverged. A bad or missing log raises :class:`~imflysim.errors.FlightLogError`
(the CLI prints it and exits 2).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TextIO

from imflysim.validation import alfa_energy, alfa_replay, nanobench_baseline, nanobench_replay, tuning
from imflysim.validation.alfa import load_alfa
from imflysim.validation.alfa_replay import AlfaSegment
from imflysim.validation.nanobench import REPORTED_RUN, TUNING_RUN, load_run, run_path
from imflysim.validation.nanobench_replay import ReplayMode
from imflysim.validation.report import (
    PAPER_PITCH,
    PHYSICS_BASELINE_DEG,
    SEGMENT_TITLES,
    write_alfa_report,
    write_nanobench_report,
)

DATA_DIR = Path(__file__).resolve().parent / "data"
ALFA_DIR = DATA_DIR / "alfa-carbonz"
NANOBENCH_DIR = DATA_DIR / "nanobench"
EXIT_DIVERGED = 1


class Target(str, enum.Enum):
    ALFA = "alfa"
    NANOBENCH = "nanobench"


ALL = "all"
SEGMENTS = {
    Target.ALFA: {ALL: (AlfaSegment.TEST, AlfaSegment.TUNE, AlfaSegment.GLIDE), **{s.value: (s,) for s in AlfaSegment}},
    Target.NANOBENCH: {ALL: (REPORTED_RUN, TUNING_RUN), REPORTED_RUN: (REPORTED_RUN,), TUNING_RUN: (TUNING_RUN,)},
}
"""What ``--segment`` accepts per target (the first entry of ``all`` is the reported one)."""

Progress = Callable[[float], None]


def segment_choices(target: Target) -> list[str]:
    return list(SEGMENTS[target])


def validate(
    target: Target,
    segment: str = ALL,
    out: Path | None = None,
    data_dir: Path | None = None,
    out_stream: TextIO | None = None,
    progress_factory: Callable[[float, str], Progress] | None = None,
    command: str = "imflysim validate",
) -> int:
    """Run one target's replays; print, report, return the exit code."""
    if segment not in SEGMENTS[target]:
        raise ValueError(f"--segment for {target.value} must be one of {', '.join(SEGMENTS[target])}, not {segment!r}")
    out = out or Path("validation-report") / target.value
    if target is Target.ALFA:
        return _alfa(SEGMENTS[target][segment], out, data_dir or ALFA_DIR, out_stream, progress_factory, command)
    return _nanobench(SEGMENTS[target][segment], out, data_dir or NANOBENCH_DIR, out_stream, progress_factory, command)


def _say(stream: TextIO | None, text: str) -> None:
    print(text, file=stream)


def _alfa(segments, out: Path, data_dir: Path, stream, progress_factory, command: str) -> int:
    flight = load_alfa(data_dir)
    spans = [alfa_replay.segment_span(flight, s) for s in segments]
    progress = progress_factory(sum(s.duration_s for s in spans), "ALFA replay") if progress_factory else None
    replays = [alfa_replay.replay(flight, s, alfa_replay.TUNED, progress=progress) for s in segments]
    _say(
        stream,
        f"ALFA, Carbon Z T-28: inputs at {flight.rate_hz('pitch_cmd_rad'):.1f} Hz (commanded pitch/roll), "
        f"{flight.rate_hz('airspeed_cmd_mps'):.1f} Hz (airspeed); measured attitude at "
        f"{flight.rate_hz('attitude'):.2f} Hz; engine cut at {flight.engine_cut_s:.2f} s",
    )
    diverged = []
    for r in replays:
        _say(
            stream,
            f"[{r.segment.value}] {SEGMENT_TITLES[r.segment]}, {r.start_s:.2f}–{r.span.end_s:.2f} s, "
            f"{0 if r.pitch_error is None else r.pitch_error.n} measurements",
        )
        if r.pitch_error is not None:
            e = r.pitch_error
            _say(stream, f"pitch error min: {e.min:.2f} deg, max: {e.max:.2f} deg, mean: {e.mean:+.3f} deg")
            _say(stream, f"pitch error variance: {e.variance:.3f} deg²")
        if r.glide:
            g = r.glide
            _say(stream, f"glide sink rate: simulated {g['sim_sink_mps']:.2f} m/s, logged {g['log_sink_mps']:.2f} m/s")
        if r.diverged:
            diverged.append(f"{r.segment.value}: {r.diverged}")
    _say(
        stream,
        f"paper (Figs. 7–8): min {PAPER_PITCH.min} deg, max {PAPER_PITCH.max} deg, "
        f"mean {PAPER_PITCH.mean} deg, "
        f"variance {PAPER_PITCH.variance} deg²",
    )
    path = write_alfa_report(flight, replays, out, command, alfa_settings_lines())
    _say(stream, f"report: {path}")
    return _diverged(diverged, stream)


def alfa_settings_lines() -> list[str]:
    t, u = alfa_replay.TUNED, alfa_replay.UNTUNED
    names = sorted({n for n, _ in t.loop_params})
    lines = [f"pitch loop: {t.pitch_loop.value} (the roll loop: imfly_fw's)"]
    if t.pitch_loop is alfa_replay.PitchLoop.ARDUPLANE:
        lines += [
            f"{name}: {getattr(t.arduplane, field):g} (ArduPlane default {getattr(u.arduplane, field):g})"
            for name, field in tuning.ARDUPLANE_PARAMS.items()
        ]
        names = [n for n in names if not n.startswith("FW_P")]
    lines += [f"{n}: {t.param(n):g} (PX4 default {u.param(n):g})" for n in names]
    lines += [
        f"{name}: {t.coefficient(name):g} (the model file's estimate {alfa_replay.AIRFRAME_DEFAULTS[name]:g})"
        for name, _ in t.airframe
    ]
    if t.throttle is alfa_replay.ThrottleSource.LOGGED:
        lines.append(f"throttle: the logged one, motor power fraction = throttle ** {t.esc_exponent:g}")
    lines += [
        f"speed loop P {t.speed_p_per_mps:g} per m/s (untuned {u.speed_p_per_mps:g}), "
        f"I {t.speed_i_per_m:g} per m (untuned {u.speed_i_per_m:g})",
        f"commanded-pitch offset {t.pitch_offset_deg:+.2f} deg (untuned {u.pitch_offset_deg:+.2f})",
    ]
    return lines


def _nanobench(names, out: Path, data_dir: Path, stream, progress_factory, command: str) -> int:
    runs = {name: load_run(run_path(data_dir, name)) for name in names}
    settings = nanobench_replay.TUNED
    total = 0.0
    for run in runs.values():
        n = len(nanobench_replay.start_indices(run))
        flying_t = run.time_s[run.flying()]
        total += 2 * n * max(nanobench_replay.HORIZONS_S) + float(flying_t[-1] - flying_t[0])
    progress = progress_factory(total, "NanoBench replay") if progress_factory else None
    horizons, follows, diverged = [], [], []
    for name, run in runs.items():
        role = "reported run" if name == REPORTED_RUN else "tuning run"
        _say(stream, f"NanoBench {name} ({role}): {run.rate_hz:.1f} Hz (Vicon, motor commands, setpoints)")
        for mode in (ReplayMode.OPEN_LOOP, ReplayMode.CLOSED_LOOP):
            r = nanobench_replay.horizon_replay(run, mode, settings, progress=progress)
            horizons.append(r)
            for h in r.horizons:
                _say(
                    stream,
                    f"{mode.value} {h.horizon_s:.1f} s horizon: attitude error {h.attitude_deg.mean:.2f} deg, "
                    f"position error {h.position_m.mean:.3f} m ({h.attitude_deg.n} starts)",
                )
            if r.diverged:
                diverged.append(f"{name} {mode.value}: {r.diverged}")
        f = nanobench_replay.follow(run, settings, progress=progress)
        follows.append(f)
        _say(
            stream,
            f"closed loop over the flight: position error mean {f.position_error.mean:.3f} m, "
            f"attitude error mean {f.attitude_error.mean:.2f} deg",
        )
        if f.diverged:
            diverged.append(f"{name} closed loop: {f.diverged}")
    _say(stream, f"reference: physics-model baseline {PHYSICS_BASELINE_DEG} deg at the 0.5 s horizon")
    baselines = tuple(nanobench_baseline.baseline_errors(run) for run in runs.values())
    for b in baselines:
        for line in nanobench_baseline.lines(b):
            _say(stream, line)
    path = write_nanobench_report(runs, horizons, follows, out, command, crazyflie_settings_lines(), baselines)
    _say(stream, f"report: {path}")
    return _diverged(diverged, stream)


def crazyflie_settings_lines() -> list[str]:
    t = nanobench_replay.TUNED
    x_c, y_c = t.cg_offset_frd_m
    return [
        f"motor lag {t.motor_tau_s * 1000:.0f} ms (spinning down {t.tau_down_s * 1000:.0f} ms), "
        f"command delay {t.command_delay_s * 1000:.0f} ms",
        f"open loop: the moment the model leaves unexplained before each start ({t.moment_estimate.value}, "
        f"{t.moment_window_s:g} s) is carried into the horizon (a CG offset; the past only)",
        f"centre of gravity {x_c * 1000:+.2f} mm forward, {y_c * 1000:+.2f} mm right of the rotors' centre",
        "rotor model: the crazyflie21 model file's (identified on the tuning run, aircraft/README.md)",
        "controller: " + (", ".join(f"{n} {v:g}" for n, v in t.controller) or "PX4 defaults"),
    ]


def _diverged(diverged: list[str], stream) -> int:
    if not diverged:
        return 0
    for d in diverged:
        _say(stream, f"error: the replay diverged: {d}")
    return EXIT_DIVERGED


def tune(target: Target, data_dir: Path | None = None, out_stream: TextIO | None = None) -> int:
    """Run the tuning on the tuning data and print the result (the code is not changed)."""
    if target is Target.ALFA:
        flight = load_alfa(data_dir or ALFA_DIR)

        def every_20th(k: int, value: float) -> None:
            if k % 20 == 0:
                _say(out_stream, f"evaluation {k}: {value:.4f}")

        # the fifth round's tuning: the energy balance fitted on the tuning half's logged quantities (the thrust
        # factor; alfa_energy), then the pitch side re-tuned from the fourth round's values on that model
        half = alfa_replay.segment_span(flight, alfa_replay.AlfaSegment.TUNE)
        fourth = alfa_replay.FOURTH_ROUND
        energy = alfa_energy.fit_energy(flight, half.start_s, half.end_s, fourth.esc_exponent)
        for line in alfa_energy.lines(energy):
            _say(out_stream, "energy balance: " + line)
        start = replace(fourth, airframe=tuple(sorted((dict(fourth.airframe) | energy.airframe()).items())))
        res = tuning.tune_alfa(flight, start, knobs=tuning.pitch_side_knobs(start), progress=every_20th)
        _say(
            out_stream,
            f"objective on the tuning half: {res.objective_before:.4f} → {res.objective_after:.4f} "
            f"deg² ({res.evaluations} evaluations)",
        )
        for name in res.values_after:
            _say(out_stream, f"{name}: {res.values_before[name]:.4g} → {res.values_after[name]:.4g}")
        return 0
    run = load_run(run_path(data_dir or NANOBENCH_DIR, TUNING_RUN))
    res = tuning.tune_crazyflie(run, nanobench_replay.UNTUNED, progress=lambda text: _say(out_stream, text))
    s, fit = res.settings, res.identification.fit
    _say(
        out_stream,
        f"motor lag {s.motor_tau_s} s (spinning down {s.tau_down_s} s); command delay {s.command_delay_s} s; "
        f"moment estimate {s.moment_estimate.value} {s.moment_window_s} s",
    )
    _say(
        out_stream,
        f"thrust per motor {fit.thrust_coef_n:.5g} v^{fit.thrust_exponent:.2f} N "
        f"(residual {res.identification.thrust_rms_n:.4f} N RMS); rotor drag {fit.drag_n_per_mps:.4g} "
        f"N/(m/s); flapping: roll {fit.flapping_roll_nm_per_mps:.3e}, "
        f"pitch {fit.flapping_pitch_nm_per_mps:.3e} N m/(m/s) (the model file carries these)",
    )
    _say(
        out_stream,
        f"centre of gravity: {fit.cg_offset_frd_m[0]:.5f} m forward, {fit.cg_offset_frd_m[1]:.5f} m "
        "right of the rotors' centre (the replay's settings carry these)",
    )
    _say(out_stream, "controller: " + ", ".join(f"{n} {v:g}" for n, v in s.controller))
    return 0
