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
from dataclasses import dataclass, replace

import numpy as np

from imflysim.validation.alfa import AlfaFlight
from imflysim.validation.alfa_replay import AlfaSegment, ReplaySettings, replay

SPEED_P, SPEED_I = "speed_p_per_mps", "speed_i_per_m"
PITCH_OFFSET = "pitch_offset_deg"
_SETTINGS_FIELDS = (SPEED_P, SPEED_I, PITCH_OFFSET)
"""Knobs that are fields of ReplaySettings rather than PX4 parameters."""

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
}
"""What the ALFA tuning may change, and within which bounds."""


@dataclass(frozen=True)
class TuningResult:
    settings: ReplaySettings
    objective_before: float
    objective_after: float
    evaluations: int
    values_before: dict[str, float]
    values_after: dict[str, float]


def _get(settings: ReplaySettings, name: str) -> float:
    return getattr(settings, name) if name in _SETTINGS_FIELDS else settings.param(name)


def _set(settings: ReplaySettings, values: dict[str, float]) -> ReplaySettings:
    loop = {k: v for k, v in values.items() if k not in _SETTINGS_FIELDS}
    fields = {k: v for k, v in values.items() if k in _SETTINGS_FIELDS}
    return replace(settings.with_params(**loop), **fields)


ROLL_WEIGHT = 0.25
"""Weight of the roll error in the objective: the roll loop shapes the pitch in turns, so it must track too."""


def alfa_objective(flight: AlfaFlight, settings: ReplaySettings) -> float:
    """Mean squared pitch error + ROLL_WEIGHT × mean squared roll error (deg²) on the tuning half.

    A diverged replay scores infinity.
    """
    r = replay(flight, AlfaSegment.TUNE, settings)
    if r.diverged or r.pitch_error is None or r.roll_error is None:
        return math.inf
    return r.pitch_error.rms ** 2 + ROLL_WEIGHT * r.roll_error.rms ** 2


def tune_alfa(flight: AlfaFlight, start: ReplaySettings, knobs: Sequence[str] = tuple(ALFA_KNOBS),
              max_evaluations: int = 400, progress: Callable[[int, float], None] | None = None) -> TuningResult:
    """Minimise :func:`alfa_objective` over ``knobs`` (bounded by :data:`ALFA_KNOBS`) from ``start``."""
    names = list(knobs)
    lo = np.array([ALFA_KNOBS[n][0] for n in names])
    hi = np.array([ALFA_KNOBS[n][1] for n in names])
    x0 = np.clip(np.array([_get(start, n) for n in names]), lo, hi)
    # search in the unit cube (every knob on the same scale)
    u0 = (x0 - lo) / (hi - lo)
    count = 0

    def f(u: np.ndarray) -> float:
        nonlocal count
        count += 1
        x = lo + np.clip(u, 0.0, 1.0) * (hi - lo)
        value = alfa_objective(flight, _set(start, dict(zip(names, x.tolist()))))
        if progress is not None:
            progress(count, value)
        return value

    before = f(u0)
    # two simplex runs, the second restarted around the first one's best (a plain simplex stalls early)
    u_best, f_best = nelder_mead(f, u0, f0=before, step=0.15, max_evaluations=(max_evaluations - 1) // 2)
    u_best, f_best = nelder_mead(f, u_best, f0=f_best, step=0.08, max_evaluations=max_evaluations - count)
    x_best = lo + np.clip(u_best, 0.0, 1.0) * (hi - lo)
    after_values = {n: float(v) for n, v in zip(names, x_best)}
    return TuningResult(settings=_set(start, after_values), objective_before=before, objective_after=f_best,
                        evaluations=count, values_before={n: float(v) for n, v in zip(names, x0)},
                        values_after=after_values)


def nelder_mead(f: Callable[[np.ndarray], float], x0: np.ndarray, f0: float | None = None, step: float = 0.1,
                max_evaluations: int = 200, tol: float = 1e-4) -> tuple[np.ndarray, float]:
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
    """Per-motor thrust factors and blade-flapping coefficients identified on the tuning run."""

    thrust_scales: tuple[float, float, float, float]
    flapping_roll_nm_per_mps: float
    flapping_pitch_nm_per_mps: float
    yaw_torque_m: float
    """Effective thrust-to-yaw-torque arm fitted to the yaw acceleration. Reported, not used: it comes out an order
    of magnitude below Bitcraze's measured 0.0070 m and explains little (the yaw response to PWM differences is not
    that of a steady rotor), and a model with it cannot hold its heading in closed loop."""
    rows: int


def identify_crazyflie(run, motor_tau_s: float, command_delay_s: float) -> CrazyflieIdentification:
    """Least squares on the tuning run's flying rows (equations of motion with the logged inputs).

    Unknowns: four thrust factors on Bitcraze's curve, the roll and pitch flapping
    coefficients, the yaw-torque arm. Equations per row: vertical force balance
    ``Σ s_i T_i = m (g − a_down) / (cos φ cos θ)``, roll ``Σ −y_i s_i T_i − k_r v = I_xx ṗ``,
    pitch ``Σ x_i s_i T_i + k_p u = I_yy q̇`` (u, v body velocities), and yaw
    ``κ Σ d_i s_i T_i = I_zz ṙ`` solved after the factors. ``T_i`` is the curve at the
    logged PWM and battery voltage after the motor lag and the command delay; the
    derivatives are central differences of the logged (Vicon, gyro) signals.
    """
    from imflysim.validation import nanobench_replay as NR

    props = _crazyflie_constants()
    t = run.time_s
    sel = run.flying()
    dt = float(np.median(np.diff(t)))
    shift = int(round(command_delay_s / dt))
    u = np.empty_like(run.motors)
    alpha = dt / (motor_tau_s + dt)
    u[0] = run.motors[0]
    for k in range(1, len(t)):
        u[k] = u[k - 1] + alpha * (run.motors[k] - u[k - 1])
    if shift:
        u = np.vstack([np.repeat(u[:1], shift, axis=0), u[:-shift]])
    v = run.vbat_v[:, None] * u
    c0, c1, c2, c3 = props["curve"]
    thrust = np.maximum(0.0, c0 + c1 * v + c2 * v * v + c3 * v ** 3)
    x, y, d = props["x_fwd"], props["y_right"], props["spin"]
    arm = float(np.max(np.abs(x)))
    m, g = props["mass_kg"], 9.80665
    ixx, iyy, izz = props["inertia"]
    euler = run.euler_rad()
    a_down = np.gradient(run.vel_ned_mps[:, 2], t)
    rates_dot = np.gradient(run.body_rates_radps, t, axis=0)
    body_vel = NR.ned_to_body(run.quat_wxyz, run.vel_ned_mps)
    n = int(sel.sum())
    zeros = np.zeros((n, 1))
    force = np.hstack([thrust[sel], zeros, zeros])
    roll = np.hstack([-(thrust * y)[sel], -body_vel[sel, 1:2], zeros]) / arm
    pitch = np.hstack([(thrust * x)[sel], zeros, body_vel[sel, 0:1]]) / arm
    a = np.vstack([force, roll, pitch])
    b = np.concatenate([(m * (g - a_down) / (np.cos(euler[:, 0]) * np.cos(euler[:, 1])))[sel],
                        ixx * rates_dot[sel, 0] / arm, iyy * rates_dot[sel, 1] / arm])
    sol = np.linalg.lstsq(a, b, rcond=None)[0]
    scales = sol[:4]
    yaw_thrust = (thrust * scales * d).sum(axis=1)[sel]
    kappa = float(np.dot(yaw_thrust, izz * rates_dot[sel, 2]) / np.dot(yaw_thrust, yaw_thrust))
    return CrazyflieIdentification(tuple(float(s) for s in scales), float(sol[4]), float(sol[5]), kappa, n)


def _crazyflie_constants() -> dict:
    """Geometry, mass, inertia and thrust curve of the crazyflie21 model (read from the loaded JSBSim model)."""
    from imflysim.validation import nanobench_replay as NR

    craft = NR.SimCrazyflie(NR.UNTUNED)
    return craft.constants()


CRAZYFLIE_TAUS_S = (0.02, 0.03, 0.05, 0.08)
CRAZYFLIE_DELAYS_S = (0.0, 0.01, 0.02, 0.03)
CRAZYFLIE_CONTROLLER_GRID = {"MPC_XY_P": (0.95, 1.5, 2.0), "MPC_XY_VEL_P_ACC": (1.8, 3.0, 4.5)}


@dataclass(frozen=True)
class CrazyflieTuning:
    settings: object
    identification: CrazyflieIdentification
    open_loop_table: tuple[tuple[float, float, float], ...]
    """(motor tau, command delay, mean 0.5 s attitude error) of every grid point."""
    controller_table: tuple[tuple[tuple[tuple[str, float], ...], float], ...]
    """(controller parameters, mean position error of the closed loop) of every grid point."""


def tune_crazyflie(run, base, progress: Callable[[str], None] | None = None) -> CrazyflieTuning:
    """Tune the Crazyflie on the tuning run only: motor lag and command delay by grid, with the
    thrust factors identified at each grid point (:func:`identify_crazyflie`),
    on the mean open-loop 0.5 s attitude error; then the outer-loop gains by grid on the closed loop's
    mean position error over the whole flight. ``base`` supplies everything not tuned."""
    from imflysim.validation import nanobench_replay as NR
    from imflysim.validation.nanobench import TUNING_RUN

    if run.name != TUNING_RUN:
        raise ValueError(f"the Crazyflie is tuned on {TUNING_RUN} only, not {run.name}")
    table, best = [], None
    for tau in CRAZYFLIE_TAUS_S:
        for delay in CRAZYFLIE_DELAYS_S:
            ident = identify_crazyflie(run, tau, delay)
            s = replace(base, thrust_scales=ident.thrust_scales, motor_tau_s=tau, command_delay_s=delay)
            r = NR.horizon_replay(run, NR.ReplayMode.OPEN_LOOP, s)
            err = next(h.attitude_deg.mean for h in r.horizons if h.horizon_s == max(NR.HORIZONS_S))
            table.append((tau, delay, err))
            if progress is not None:
                progress(f"tau {tau:.3f} s, delay {delay:.3f} s: {err:.2f} deg at 0.5 s")
            if best is None or err < best[0]:
                best = (err, s, ident)
    _, settings, ident = best
    base_ctl = dict(settings.controller)
    ctl_table, best_ctl = [], None
    names = list(CRAZYFLIE_CONTROLLER_GRID)
    for a in CRAZYFLIE_CONTROLLER_GRID[names[0]]:
        for b in CRAZYFLIE_CONTROLLER_GRID[names[1]]:
            ctl = tuple(sorted((base_ctl | {names[0]: a, names[1]: b}).items()))
            f = NR.follow(run, replace(settings, controller=ctl))
            score = math.inf if f.diverged else f.position_error.mean
            ctl_table.append((ctl, score))
            if progress is not None:
                progress(f"{names[0]} {a}, {names[1]} {b}: closed-loop position error {score:.3f} m")
            if best_ctl is None or score < best_ctl[0]:
                best_ctl = (score, ctl)
    return CrazyflieTuning(settings=replace(settings, controller=best_ctl[1]), identification=ident,
                           open_loop_table=tuple(table), controller_table=tuple(ctl_table))
