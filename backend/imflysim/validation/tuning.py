"""Tuning the replays on their tuning data only (never on what is reported).

:func:`tune_alfa` searches the ALFA replay's loop settings (a few PX4 parameters and the
speed loop) for the smallest mean squared pitch error on **the first half of the normal
flight** (:attr:`AlfaSegment.TUNE`); it cannot be pointed at the held-out half. The
search is a bounded Nelder–Mead simplex (deterministic: same start, same result). Its
result is written into :data:`imflysim.validation.alfa_replay.TUNED` by hand, with the
before and after values in docs/validation.md; ``imflysim validate alfa --tune`` runs it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace

import numpy as np

from imflysim.validation import nanobench_replay as NR
from imflysim.validation.alfa import AlfaFlight
from imflysim.validation.alfa_replay import (
    AIRFRAME_PROPERTIES,
    AlfaSegment,
    PitchLoop,
    ReplaySettings,
    ThrottleSource,
    replay,
)
from imflysim.validation.arduplane_pitch import ArduPlanePitchGains
from imflysim.validation.crazyflie_equations import RotorFit, motor_voltages, ned_to_body, rotor_thrusts
from imflysim.validation.nanobench import TUNING_RUN, NanoBenchRun

SPEED_P, SPEED_I = "speed_p_per_mps", "speed_i_per_m"
PITCH_OFFSET = "pitch_offset_deg"
ESC_EXPONENT = "esc_exponent"
_SETTINGS_FIELDS = {SPEED_P, SPEED_I, PITCH_OFFSET, ESC_EXPONENT}
"""Knobs that are fields of ReplaySettings rather than PX4 parameters."""

AIRFRAME_KNOBS: dict[str, tuple[float, float]] = {
    # the T-28's estimates (aircraft/README.md) within what airframes of its kind have
    "CMQ": (-30.0, -4.0),  # pitch damping: tail-only estimate -8.4; Cessna 172 -12.4, small UAVs to ~-38
    "CMA_SCALE": (0.5, 2.5),  # static margin 5–25 % of the chord (the estimate: 10 %)
    "CMDE": (-1.6, -0.5),  # elevator power per rad: -a_t V_H tau eta with tau 0.3–0.6 (the estimate: -0.95)
}
"""The T-28's longitudinal coefficients (:data:`~imflysim.validation.alfa_replay.AIRFRAME_PROPERTIES`) either
pitch loop's tuning may change, and within which bounds."""

ALFA_KNOBS: dict[str, tuple[float, float]] = {
    # name: (lower, upper) — PX4's own ranges where PX4 has the parameter
    "FW_R_TC": (0.4, 1.0),
    "FW_P_TC": (0.2, 1.0),
    "FW_RR_P": (0.005, 0.5),
    "FW_RR_FF": (0.1, 2.0),
    "FW_PR_P": (0.005, 0.5),
    "FW_PR_FF": (0.1, 2.0),
    "FW_PR_I": (0.0, 1.0),
    SPEED_P: (0.0, 0.3),
    PITCH_OFFSET: (-3.0, 3.0),
} | AIRFRAME_KNOBS
"""What the ALFA tuning may change with imfly_fw's pitch loop, and within which bounds."""

ARDUPLANE_PARAMS: dict[str, str] = {
    "PTCH2SRV_TCONST": "tconst_s",
    "PTCH2SRV_P": "p",
    "PTCH2SRV_D": "d",
    "PTCH2SRV_I": "i",
    "PTCH2SRV_FF": "ff",
    "PTCH2SRV_RLL": "roll_ff",
    "SERVO_TAU_S": "servo_tau_s",
}
"""ArduPlane's pitch-loop parameter names (and the servo's lag) → :class:`ArduPlanePitchGains` fields."""
assert set(ARDUPLANE_PARAMS.values()) <= {f.name for f in fields(ArduPlanePitchGains)}

ARDUPLANE_KNOBS: dict[str, tuple[float, float]] = {
    # ArduPlane's own ranges (AP_PitchController's @Range), PX4's for the roll loop (imfly_fw's either way)
    "PTCH2SRV_TCONST": (0.4, 1.0),
    "PTCH2SRV_P": (0.1, 3.0),
    "PTCH2SRV_D": (0.0, 0.2),
    "PTCH2SRV_I": (0.0, 0.5),
    "PTCH2SRV_FF": (0.0, 4.0),
    "PTCH2SRV_RLL": (0.7, 1.5),
    "SERVO_TAU_S": (0.02, 0.15),  # hobby servos: 0.1–0.15 s per 60° of transit
    "FW_R_TC": (0.4, 1.0),
    "FW_RR_P": (0.005, 0.5),
    "FW_RR_FF": (0.1, 2.0),
    SPEED_P: (0.0, 0.3),
    PITCH_OFFSET: (-3.0, 3.0),
} | AIRFRAME_KNOBS
"""What the ALFA tuning may change with ArduPlane's pitch loop (:attr:`PitchLoop.ARDUPLANE`), within which bounds."""


ESC_KNOBS: dict[str, tuple[float, float]] = {ESC_EXPONENT: (1.5, 3.0)}
"""With the logged throttle (:attr:`ThrottleSource.LOGGED`) the ESC law's exponent is a knob too: between the
propeller's power at a fixed advance ratio over its speed (3, the speed following the throttle) and 1.5."""


def knob_bounds(settings: ReplaySettings) -> dict[str, tuple[float, float]]:
    """The knobs and bounds of the settings' pitch loop (and throttle source)."""
    knobs = ARDUPLANE_KNOBS if settings.pitch_loop is PitchLoop.ARDUPLANE else ALFA_KNOBS
    return knobs | ESC_KNOBS if settings.throttle is ThrottleSource.LOGGED else knobs


ENERGY_SIDE_KNOBS = frozenset({ESC_EXPONENT, SPEED_P})
"""Since the fifth round the thrust against the logged throttle is the energy balance's
(:mod:`~imflysim.validation.alfa_energy`, fitted on the logged quantities, not on the pitch): the pitch tuning leaves
the ESC law and the speed loop where it puts them."""


def pitch_side_knobs(settings: ReplaySettings) -> list[str]:
    """The knobs of :func:`knob_bounds` the fifth round's tuning moves: all but :data:`ENERGY_SIDE_KNOBS`."""
    return [name for name in knob_bounds(settings) if name not in ENERGY_SIDE_KNOBS]


@dataclass(frozen=True)
class TuningResult:
    settings: ReplaySettings
    objective_before: float
    objective_after: float
    evaluations: int
    values_before: dict[str, float]
    values_after: dict[str, float]


def _get(settings: ReplaySettings, name: str) -> float:
    if name in _SETTINGS_FIELDS:
        return getattr(settings, name)
    if name in ARDUPLANE_PARAMS:
        return getattr(settings.arduplane, ARDUPLANE_PARAMS[name])
    if name in AIRFRAME_PROPERTIES:
        return settings.coefficient(name)
    return settings.param(name)


def _set(settings: ReplaySettings, values: dict[str, float]) -> ReplaySettings:
    named_elsewhere = _SETTINGS_FIELDS | ARDUPLANE_PARAMS.keys() | AIRFRAME_PROPERTIES.keys()
    loop = {k: v for k, v in values.items() if k not in named_elsewhere}
    own = {k: v for k, v in values.items() if k in _SETTINGS_FIELDS}
    gains = {ARDUPLANE_PARAMS[k]: v for k, v in values.items() if k in ARDUPLANE_PARAMS}
    airframe = dict(settings.airframe) | {k: v for k, v in values.items() if k in AIRFRAME_PROPERTIES}
    return replace(
        settings.with_params(**loop),
        arduplane=replace(settings.arduplane, **gains),
        airframe=tuple(sorted(airframe.items())),
        **own,
    )


ROLL_WEIGHT = 0.25
"""Weight of the roll error in the objective: the roll loop shapes the pitch in turns, so it must track too."""
ALFA_SETTLE_S = 10.0
"""The objective scores the tuning half from this long after the replay's start: the first 10 s (a 50° banked
climbing turn the replay starts in, its loops' integrators empty) carried 47 % of the tuned replay's squared error
there (``python -m imflysim.validation.error_profile``), a start transient the tuner would otherwise fit. Chosen
on the tuning half before the held-out half was replayed with it; the reported figures score every measurement."""


def alfa_objective(flight: AlfaFlight, settings: ReplaySettings, settle_s: float = ALFA_SETTLE_S) -> float:
    """Mean squared pitch error + ROLL_WEIGHT × mean squared roll error (deg²) on the tuning half, from
    ``settle_s`` after the replay's start on (the replay itself always starts at the half's start).

    A diverged replay scores infinity.
    """
    r = replay(flight, AlfaSegment.TUNE, settings)
    if r.diverged or r.pitch_error is None or r.roll_error is None:
        return math.inf
    scored = r.compare_time_s > r.start_s + settle_s
    if scored.sum() < 2:
        raise ValueError(f"settle_s = {settle_s} s leaves fewer than 2 measurements of the tuning half to score")
    pitch = r.pitch_errors_deg[scored]
    roll = (r.simulated_roll_deg - r.measured_roll_deg)[scored]
    roll = (roll + 180.0) % 360.0 - 180.0
    return float(np.mean(pitch**2) + ROLL_WEIGHT * np.mean(roll**2))


def tune_alfa(
    flight: AlfaFlight,
    start: ReplaySettings,
    knobs: Sequence[str] | None = None,
    max_evaluations: int = 400,
    progress: Callable[[int, float], None] | None = None,
    settle_s: float = ALFA_SETTLE_S,
) -> TuningResult:
    """Minimise :func:`alfa_objective` over ``knobs`` (default: all of the start's pitch loop's,
    :func:`knob_bounds`) from ``start``, within their bounds."""
    bounds = knob_bounds(start)
    names = list(bounds if knobs is None else knobs)
    unknown = [n for n in names if n not in bounds]
    if unknown:
        raise ValueError(f"not a tuning knob of the {start.pitch_loop.value} pitch loop: {', '.join(unknown)}")
    lo = np.array([bounds[n][0] for n in names])
    hi = np.array([bounds[n][1] for n in names])
    x0 = np.clip(np.array([_get(start, n) for n in names]), lo, hi)
    # search in the unit cube (every knob on the same scale)
    u0 = (x0 - lo) / (hi - lo)
    count = 0

    def f(u: np.ndarray) -> float:
        nonlocal count
        count += 1
        x = lo + np.clip(u, 0.0, 1.0) * (hi - lo)
        value = alfa_objective(flight, _set(start, dict(zip(names, x.tolist()))), settle_s)
        if progress is not None:
            progress(count, value)
        return value

    before = f(u0)
    # two simplex runs, the second restarted around the first one's best (a plain simplex stalls early)
    u_best, f_best = nelder_mead(f, u0, f0=before, step=0.15, max_evaluations=(max_evaluations - 1) // 2)
    u_best, f_best = nelder_mead(f, u_best, f0=f_best, step=0.08, max_evaluations=max_evaluations - count)
    x_best = lo + np.clip(u_best, 0.0, 1.0) * (hi - lo)
    after_values = {n: float(v) for n, v in zip(names, x_best)}
    return TuningResult(
        settings=_set(start, after_values),
        objective_before=before,
        objective_after=f_best,
        evaluations=count,
        values_before={n: float(v) for n, v in zip(names, x0)},
        values_after=after_values,
    )


def nelder_mead(
    f: Callable[[np.ndarray], float],
    x0: np.ndarray,
    f0: float | None = None,
    step: float = 0.1,
    max_evaluations: int = 200,
    tol: float = 1e-4,
) -> tuple[np.ndarray, float]:
    """A plain Nelder–Mead simplex minimiser (standard coefficients); returns (x, f(x))."""
    n = x0.size
    simplex = [x0.astype(float)]
    for i in range(n):
        x = x0.astype(float).copy()
        x[i] += step
        simplex.append(x)
    values = [f0 if f0 is not None else f(simplex[0])] + [f(x) for x in simplex[1:]]
    evals = n + (0 if f0 is not None else 1)
    while evals < max_evaluations:
        order = np.argsort(values)
        simplex = [simplex[i] for i in order]
        values = [values[i] for i in order]
        if abs(values[-1] - values[0]) <= tol * max(1.0, abs(values[0])):
            break
        centroid = np.mean(simplex[:-1], axis=0)
        xr = centroid + (centroid - simplex[-1])
        fr = f(xr)
        evals += 1
        if fr < values[0]:
            xe = centroid + 2.0 * (centroid - simplex[-1])
            fe = f(xe)
            evals += 1
            simplex[-1], values[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < values[-2]:
            simplex[-1], values[-1] = xr, fr
        else:
            xc = centroid + 0.5 * (simplex[-1] - centroid)
            fc = f(xc)
            evals += 1
            if fc < values[-1]:
                simplex[-1], values[-1] = xc, fc
            else:
                for i in range(1, n + 1):
                    simplex[i] = simplex[0] + 0.5 * (simplex[i] - simplex[0])
                    values[i] = f(simplex[i])
                    evals += 1
    best = int(np.argmin(values))
    return simplex[best], float(values[best])


# ---------------------------------------------------------------------------------- Crazyflie


@dataclass(frozen=True)
class CrazyflieIdentification:
    """What :func:`identify_crazyflie` found on the tuning run (the replay's :class:`RotorFit`, and how well)."""

    fit: RotorFit
    thrust_rms_n: float
    """RMS of the total-thrust equation's residual."""
    rows: int


THRUST_EXPONENTS = tuple(np.round(np.arange(1.0, 3.0001, 0.01), 2))
"""The exponents n of thrust = k v^n the identification tries."""


def identify_crazyflie(
    run: NanoBenchRun, motor_tau_s: float, command_delay_s: float, motor_tau_down_s: float | None = None
) -> CrazyflieIdentification:
    """The rotor and airframe numbers of the tuning run's Crazyflie, by least squares on its flying rows.

    Inputs per row: the motors' state (the logged commands through the motor lag, acting
    ``command_delay_s`` late; ``motor_tau_down_s`` spinning down) times the logged battery voltage = the motor
    voltages v_i.
    The model's mass, inertia, rotor positions and yaw arm are taken as they are. Three
    steps, each on the signal that measures it best:

    1. **thrust** = k v^n per motor, from the accelerometer's specific force along body z
       (``m·(−f_z) = Σ k v_i^n``): n on a grid (:data:`THRUST_EXPONENTS`), k in closed form;
    2. **rotor drag**, from the horizontal specific force (``m f_x = −c u``, ``m f_y = −c v``
       with body velocities u, v; a constant per axis absorbs the accelerometer's bias);
    3. **the moments the rotors' thrust does not explain**, from the gyro's angular
       acceleration: ``I_xx ṗ − Σ −y_i T_i = y_c T − k_r v`` and ``I_yy q̇ − Σ x_i T_i =
       −x_c T + k_p u`` (T the total thrust): the centre of gravity's offset (x_c, y_c) and the
       blade-flapping coefficients. The thrust's moments are not re-scaled here: the model's
       inertia and arm with step 1's thrust already predict the angular acceleration at
       2–16 Hz, where the autopilot's corrections do not mask it (docs/validation.md).
    """
    airframe = NR.SimCrazyflie(NR.UNTUNED).airframe()
    t = run.time_s
    sel = run.flying()
    sel[:_EDGE_ROWS] = False  # the gradients' ends
    sel[-_EDGE_ROWS:] = False
    v = motor_voltages(run, motor_tau_s, command_delay_s, motor_tau_down_s)[sel]
    m = airframe.mass_kg
    ixx, iyy, _ = airframe.inertia_kgm2
    x, y = airframe.x_fwd_m, airframe.y_right_m
    # 1. thrust
    total = -m * run.specific_force_frd_mps2[sel, 2]
    best = None
    for n in THRUST_EXPONENTS:
        basis = (v**n).sum(axis=1)
        k = float(np.dot(basis, total) / np.dot(basis, basis))
        rms = float(np.sqrt(np.mean((k * basis - total) ** 2)))
        if best is None or rms < best[0]:
            best = (rms, float(n), k)
    thrust_rms, n, k = best
    thrust = rotor_thrusts(v, RotorFit(k, n, 0.0, 0.0, 0.0, (0.0, 0.0)))
    # 2. drag
    body_vel = ned_to_body(run.quat_wxyz, run.vel_ned_mps)[sel]
    rows = int(sel.sum())
    ones, zeros = np.ones(rows), np.zeros(rows)
    a = np.vstack([np.column_stack([-body_vel[:, 0], ones, zeros]), np.column_stack([-body_vel[:, 1], zeros, ones])])
    b = m * np.concatenate([run.specific_force_frd_mps2[sel, 0], run.specific_force_frd_mps2[sel, 1]])
    drag = float(np.linalg.lstsq(a, b, rcond=None)[0][0])
    # 3. the moments left
    accel = np.gradient(run.body_rates_radps, t, axis=0)[sel]
    total_model = thrust.sum(axis=1)
    roll_left = ixx * accel[:, 0] - (-(thrust * y).sum(axis=1))
    pitch_left = iyy * accel[:, 1] - (thrust * x).sum(axis=1)
    y_c, k_roll = np.linalg.lstsq(np.column_stack([total_model, -body_vel[:, 1]]), roll_left, rcond=None)[0]
    minus_x_c, k_pitch = np.linalg.lstsq(np.column_stack([total_model, body_vel[:, 0]]), pitch_left, rcond=None)[0]
    fit = RotorFit(
        thrust_coef_n=k,
        thrust_exponent=n,
        drag_n_per_mps=drag,
        flapping_roll_nm_per_mps=float(k_roll),
        flapping_pitch_nm_per_mps=float(k_pitch),
        cg_offset_frd_m=(float(-minus_x_c), float(y_c)),
    )
    return CrazyflieIdentification(fit=fit, thrust_rms_n=thrust_rms, rows=rows)


_EDGE_ROWS = 20


CRAZYFLIE_TAUS_S = (0.02, 0.03, 0.05, 0.08)
CRAZYFLIE_DELAYS_S = (0.0, 0.01, 0.02, 0.03)
CRAZYFLIE_MOMENT_WINDOWS_S = (0.0, 0.25, 0.5, 1.0, 2.0)
CRAZYFLIE_MOMENT_TIME_CONSTANTS_S = (0.1, 0.15, 0.2, 0.25, 0.35)
"""The time constants of the exponential moment estimate
(:attr:`~imflysim.validation.nanobench_replay.MomentEstimate.EXPONENTIAL`)."""
CRAZYFLIE_CONTROLLER_GRID = {"MPC_XY_P": (0.95, 1.5, 2.0), "MPC_XY_VEL_P_ACC": (1.8, 3.0, 4.5)}


@dataclass(frozen=True)
class CrazyflieTuning:
    settings: object
    identification: CrazyflieIdentification
    open_loop_table: tuple[tuple[float, float, float, float], ...]
    """(motor tau, command delay, mean 0.1 s and 0.5 s attitude errors) of every grid point."""
    window_table: tuple[tuple[NR.MomentEstimate, float, float], ...]
    """(moment estimate, its window or time constant, mean 0.5 s attitude error) of every grid point."""
    controller_table: tuple[tuple[tuple[tuple[str, float], ...], float], ...]
    """(controller parameters, mean position error of the closed loop) of every grid point."""


def _open_loop_errors(run: NanoBenchRun, settings) -> tuple[float, float]:
    r = NR.horizon_replay(run, NR.ReplayMode.OPEN_LOOP, settings)
    if r.diverged:
        return math.inf, math.inf
    by_horizon = {h.horizon_s: h.attitude_deg.mean for h in r.horizons}
    return by_horizon[min(NR.HORIZONS_S)], by_horizon[max(NR.HORIZONS_S)]


def tune_crazyflie(run: NanoBenchRun, base, progress: Callable[[str], None] | None = None) -> CrazyflieTuning:
    """Tune the Crazyflie on the tuning run only, in three grids, each on the signal that shows its knobs:

    1. motor lag and command delay, with the rotor numbers identified at each point
       (:func:`identify_crazyflie`), on the mean open-loop attitude error at the **0.1 s**
       horizon (where the motor's response shows; the 0.5 s error is printed too);
    2. the moment estimate and its window or time constant
       (:attr:`~imflysim.validation.nanobench_replay.CrazyflieSettings.moment_window_s`)
       on the mean open-loop 0.5 s attitude error;
    3. the outer-loop gains on the closed loop's mean position error over the whole flight.

    ``base`` supplies everything not tuned.
    """
    if run.name != TUNING_RUN:
        raise ValueError(f"the Crazyflie is tuned on {TUNING_RUN} only, not {run.name}")
    say = progress or (lambda text: None)
    table, best = [], None
    for tau in CRAZYFLIE_TAUS_S:
        for delay in CRAZYFLIE_DELAYS_S:
            ident = identify_crazyflie(run, tau, delay)
            s = replace(
                base,
                motor_tau_s=tau,
                command_delay_s=delay,
                rotor_fit=ident.fit,
                cg_offset_frd_m=ident.fit.cg_offset_frd_m,
                moment_window_s=0.0,
            )
            short, long = _open_loop_errors(run, s)
            table.append((tau, delay, short, long))
            say(f"tau {tau:.3f} s, delay {delay:.3f} s: {short:.3f} deg at 0.1 s, {long:.2f} deg at 0.5 s")
            if best is None or short < best[0]:
                best = (short, s, ident)
    _, settings, ident = best
    windows, best_window = [], None
    grid = [(NR.MomentEstimate.WINDOW, w) for w in CRAZYFLIE_MOMENT_WINDOWS_S]
    grid += [(NR.MomentEstimate.EXPONENTIAL, w) for w in CRAZYFLIE_MOMENT_TIME_CONSTANTS_S]
    for estimate, window in grid:
        s = replace(settings, moment_estimate=estimate, moment_window_s=window)
        long = _open_loop_errors(run, s)[1]
        windows.append((estimate, window, long))
        say(f"moment estimate {estimate.value} {window:.2f} s: {long:.2f} deg at 0.5 s")
        if best_window is None or long < best_window[0]:
            best_window = (long, s)
    settings = best_window[1]
    base_ctl = dict(settings.controller)
    ctl_table, best_ctl = [], None
    names = list(CRAZYFLIE_CONTROLLER_GRID)
    for a in CRAZYFLIE_CONTROLLER_GRID[names[0]]:
        for b in CRAZYFLIE_CONTROLLER_GRID[names[1]]:
            ctl = tuple(sorted((base_ctl | {names[0]: a, names[1]: b}).items()))
            f = NR.follow(run, replace(settings, controller=ctl))
            score = math.inf if f.diverged else f.position_error.mean
            ctl_table.append((ctl, score))
            say(f"{names[0]} {a}, {names[1]} {b}: closed-loop position error {score:.3f} m")
            if best_ctl is None or score < best_ctl[0]:
                best_ctl = (score, ctl)
    return CrazyflieTuning(
        settings=replace(settings, controller=best_ctl[1]),
        identification=ident,
        open_loop_table=tuple(table),
        window_table=tuple(windows),
        controller_table=tuple(ctl_table),
    )
