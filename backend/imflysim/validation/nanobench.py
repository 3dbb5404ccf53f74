"""The NanoBench flights: a Crazyflie 2.1 under Vicon motion capture.

NanoBench (Ullah and Baca, 2026; syediu/nanobench-iros2026, BSD-3-Clause): one CSV per
run at 100 Hz, with Vicon ground truth, the on-board logs (IMU, the four motor PWM
commands, the position setpoints) and the battery voltage. :func:`load_run` reads the
columns the replays need into a :class:`NanoBenchRun` in our conventions:

- Vicon's world frame is z-up; it becomes NED as north = x, east = −y, down = −z (a
  rotation, so handedness is kept). The Crazyflie's body frame is FLU; FRD is x, −y, −z.
  Attitude is taken from the Vicon quaternion (scalar last). The ``roll``, ``pitch``,
  ``yaw`` columns are **radians** (the upstream README says degrees; they equal the
  quaternion's angles in radians, ``tests/test_validation_nanobench.py``); they are not used.
- Body rates are the on-board gyro (``imu_gyro_*``, rad/s, body FLU → FRD); the specific
  force is the on-board accelerometer (``imu_acc_*``, in g, body FLU → FRD, m/s²): what the
  rotors and the air push with, per unit mass (about −9.8 m/s² along z in hover).
- Motors: ``motor_motor_m1..m4`` (PWM, 0..65535) become PWM ratios in PX4 output order:
  motor1 = M1 (front-right), motor2 = M3 (rear-left), motor3 = M4 (front-left),
  motor4 = M2 (rear-right). They are the firmware's ``motor.m1..m4`` log variables, the ratios
  the motors were driven with **after** its battery compensation (crazyflie-firmware
  ``motors.c``: ``motor_ratios``, set after ``motorsCompensateBatteryVoltage``), so the motor
  voltage is the battery voltage times the logged ratio.
- Setpoints: ``sp_ctrltarget_x/y/z`` (m) and ``_yaw`` (deg, about z-up).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imflysim.validation.logs import read_columns

TUNING_RUN = "B2_circle_slow_rep1"
"""The run the Crazyflie model and controller are tuned on."""
REPORTED_RUN = "B3_figure8_fast_rep1"
"""The run the figures are reported on (not used for tuning)."""

PWM_FULL = 65535.0
G_MPS2 = 9.80665
"""The accelerometer's unit (g)."""
MOTOR_COLUMNS = ("motor_motor_m1", "motor_motor_m3", "motor_motor_m4", "motor_motor_m2")
"""The Crazyflie's motors in PX4 output order (motor1..motor4)."""
COLUMNS = (
    "t",
    "px",
    "py",
    "pz",
    "qx",
    "qy",
    "qz",
    "qw",
    "vx",
    "vy",
    "vz",
    "imu_gyro_x",
    "imu_gyro_y",
    "imu_gyro_z",
    "imu_acc_x",
    "imu_acc_y",
    "imu_acc_z",
    *MOTOR_COLUMNS,
    "sp_ctrltarget_x",
    "sp_ctrltarget_y",
    "sp_ctrltarget_z",
    "sp_ctrltarget_yaw",
    "pwr_pm_vbat",
)
"""The columns read (a vendored copy keeps exactly these, plus ``roll``/``pitch`` for the unit check)."""


@dataclass(frozen=True, eq=False)
class NanoBenchRun:
    """One NanoBench run in SI units, NED/FRD, time in seconds from the first row."""

    name: str
    source: Path
    time_s: np.ndarray
    pos_ned_m: np.ndarray
    """(n, 3) Vicon position."""
    quat_wxyz: np.ndarray
    """(n, 4) Vicon attitude, body FRD → NED."""
    vel_ned_mps: np.ndarray
    body_rates_radps: np.ndarray
    """(n, 3) gyro p, q, r (FRD)."""
    specific_force_frd_mps2: np.ndarray
    """(n, 3) accelerometer (FRD): the non-gravitational force per unit mass."""
    motors: np.ndarray
    """(n, 4) PWM ratios 0..1, PX4 order."""
    setpoint_ned_m: np.ndarray
    setpoint_yaw_rad: np.ndarray
    vbat_v: np.ndarray

    @property
    def rate_hz(self) -> float:
        return (len(self.time_s) - 1) / float(self.time_s[-1] - self.time_s[0])

    def flying(self, min_height_m: float = 0.3) -> np.ndarray:
        """Rows with the motors running and the vehicle above ``min_height_m``."""
        return (self.motors.min(axis=1) > 0.0) & (-self.pos_ned_m[:, 2] > min_height_m)

    def euler_rad(self) -> np.ndarray:
        """(n, 3) roll, pitch, yaw (3-2-1) of the Vicon attitude."""
        return quat_to_euler(self.quat_wxyz)


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def euler_to_quat(roll, pitch, yaw) -> np.ndarray:
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def rotation_angle_deg(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """The angle of the rotation between two attitudes (geodesic distance), degrees."""
    dot = np.abs(np.sum(q1 * q2, axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def load_run(path: Path) -> NanoBenchRun:
    """Read one NanoBench CSV (``<name>.csv``)."""
    path = Path(path)
    c = read_columns(path, COLUMNS, time_column="t")
    t = c["t"] - c["t"][0]
    # Vicon quaternion (xyzw, body FLU → world z-up) → wxyz of body FRD → NED: flip y and z on both sides
    quat = np.stack([c["qw"], c["qx"], -c["qy"], -c["qz"]], axis=1)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return NanoBenchRun(
        name=path.stem,
        source=path,
        time_s=t,
        pos_ned_m=np.stack([c["px"], -c["py"], -c["pz"]], axis=1),
        quat_wxyz=quat,
        vel_ned_mps=np.stack([c["vx"], -c["vy"], -c["vz"]], axis=1),
        body_rates_radps=np.stack([c["imu_gyro_x"], -c["imu_gyro_y"], -c["imu_gyro_z"]], axis=1),
        specific_force_frd_mps2=G_MPS2 * np.stack([c["imu_acc_x"], -c["imu_acc_y"], -c["imu_acc_z"]], axis=1),
        motors=np.stack([c[m] for m in MOTOR_COLUMNS], axis=1) / PWM_FULL,
        setpoint_ned_m=np.stack([c["sp_ctrltarget_x"], -c["sp_ctrltarget_y"], -c["sp_ctrltarget_z"]], axis=1),
        setpoint_yaw_rad=-np.radians(c["sp_ctrltarget_yaw"]),
        vbat_v=c["pwr_pm_vbat"],
    )


def run_path(directory: Path, name: str) -> Path:
    return Path(directory) / f"{name}.csv"
