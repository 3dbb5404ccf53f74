"""The Crazyflie's equations of motion on a logged run's inputs: what the rotor model says, and what it leaves.

The identification (:func:`imflysim.validation.tuning.identify_crazyflie`) and the open-loop
replay's moment estimate (:mod:`imflysim.validation.nanobench_replay`) both evaluate the
crazyflie21 model's rotor equations on the *logged* inputs, row by row, outside JSBSim:

- the motors' state: the logged PWM ratios through the first-order motor lag (held between
  rows, acting a command delay late), times the logged battery voltage = the motor voltages;
- the thrust per motor ``k v^n`` (:class:`RotorFit`), its moments about the centre of
  gravity (rotor positions, a CG offset, blade flapping linear in the body velocity);
- the **unexplained moments**: the measured angular acceleration (the gyro's derivative)
  times the inertia, minus the modelled roll and pitch moments.

Everything is SI, body FRD, PX4 motor order; the airframe's numbers come from the loaded
JSBSim model (:class:`Airframe`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imflysim.validation.nanobench import NanoBenchRun


@dataclass(frozen=True)
class RotorFit:
    """The rotor and airframe numbers identified on a logged run
    (:func:`imflysim.validation.tuning.identify_crazyflie`).

    The crazyflie21 model file carries the fit of the tuned motor lag and delay; a replay
    given another fit (the tuner's grid) writes it over the file's values.
    """

    thrust_coef_n: float
    """k in thrust = k v^n per motor (N, v in motor volts)."""
    thrust_exponent: float
    drag_n_per_mps: float
    flapping_roll_nm_per_mps: float
    """Roll moment −k_r·v (v the body's rightward velocity)."""
    flapping_pitch_nm_per_mps: float
    """Pitch moment +k_p·u (u the body's forward velocity)."""
    cg_offset_frd_m: tuple[float, float]
    """Where this vehicle's centre of gravity sits from the rotors' centre (forward, right)."""


@dataclass(frozen=True, eq=False)
class Airframe:
    """The crazyflie21 model's geometry and mass properties, as loaded (SI, body FRD, PX4 motor order)."""

    x_fwd_m: np.ndarray
    y_right_m: np.ndarray
    spin: np.ndarray
    """+1 for a counter-clockwise rotor seen from above (its reaction yaws the body right)."""
    yaw_arm_m: float
    mass_kg: float
    inertia_kgm2: tuple[float, float, float]


def ned_to_body(quat_wxyz: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """Vectors (n, 3) in NED expressed in the body frame of attitudes (n, 4) (body FRD → NED quaternions)."""
    w, x, y, z = quat_wxyz.T
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )  # (3, 3, n): body → NED
    return np.einsum("jin,nj->ni", r, v_ned)


def motor_states(run: NanoBenchRun, tau_s: float) -> np.ndarray:
    """(n, 4) the motors' first-order lag state at each log time, driven by the logged commands held between
    rows (from the first row, where the motors stand still)."""
    decay = np.exp(-np.diff(run.time_s) / tau_s)
    states = np.empty_like(run.motors)
    states[0] = 0.0
    for k in range(1, len(states)):
        states[k] = run.motors[k - 1] + (states[k - 1] - run.motors[k - 1]) * decay[k - 1]
    return states


def motor_state_at(run: NanoBenchRun, states: np.ndarray, t_s: np.ndarray | float, tau_s: float) -> np.ndarray:
    """The lag's state at time(s) ``t_s`` (between rows: the last row's command acting since its row)."""
    t = np.asarray(t_s, dtype=float)
    j = np.clip(np.searchsorted(run.time_s, t, side="right") - 1, 0, len(run.time_s) - 1)
    since = np.maximum(t - run.time_s[j], 0.0)
    decay = np.exp(-since / tau_s)[..., None]
    return run.motors[j] + (states[j] - run.motors[j]) * decay


def motor_voltages(run: NanoBenchRun, tau_s: float, delay_s: float) -> np.ndarray:
    """(n, 4) each motor's voltage at each row: the lagged PWM ratio (commands acting ``delay_s`` late) times the
    logged battery voltage."""
    u = motor_state_at(run, motor_states(run, tau_s), run.time_s - delay_s, tau_s)
    return np.maximum(run.vbat_v[:, None] * u, 0.0)


def rotor_thrusts(voltages: np.ndarray, fit: RotorFit) -> np.ndarray:
    """Thrust per motor (N) at the given motor voltages."""
    return fit.thrust_coef_n * voltages**fit.thrust_exponent


def unexplained_moments(
    run: NanoBenchRun, airframe: Airframe, fit: RotorFit, tau_s: float, delay_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """(n, 2) roll and pitch moments (N m) the model leaves unexplained at each row, and (n,) the total thrust.

    ``I ω̇`` (the gyro's central-difference derivative) minus the moments of the rotors'
    thrust about the centre of gravity and the blade flapping.
    """
    thrust = rotor_thrusts(motor_voltages(run, tau_s, delay_s), fit)
    total = thrust.sum(axis=1)
    body_vel = ned_to_body(run.quat_wxyz, run.vel_ned_mps)
    x_c, y_c = fit.cg_offset_frd_m
    roll = -(thrust * airframe.y_right_m).sum(axis=1) + y_c * total - fit.flapping_roll_nm_per_mps * body_vel[:, 1]
    pitch = (thrust * airframe.x_fwd_m).sum(axis=1) - x_c * total + fit.flapping_pitch_nm_per_mps * body_vel[:, 0]
    accel = np.gradient(run.body_rates_radps, run.time_s, axis=0)
    ixx, iyy, _ = airframe.inertia_kgm2
    return np.stack([ixx * accel[:, 0] - roll, iyy * accel[:, 1] - pitch], axis=1), total
