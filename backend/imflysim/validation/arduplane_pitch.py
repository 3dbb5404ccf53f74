"""ArduPlane's pitch loop, as the ALFA aircraft flew it: what turned the commanded pitch into elevator.

The ALFA T-28 flew ArduPlane of 2018 (3.9), whose pitch loop is ``AP_PitchController`` of
``libraries/APM_Control`` (read in ArduPilot/ardupilot; written here from its structure, not
its code), called by ``stabilize_pitch`` at the 50 Hz main-loop rate:

- angle error = commanded pitch (with TRIM_PITCH_CD, the replay's ``pitch_offset_deg``) − pitch;
- desired rate (deg/s) = angle error / PTCH2SRV_TCONST + the turn offset
  ``cos θ · |g / max(V, ARSPD_FBW_MIN) · tan φ · sin φ| · PTCH2SRV_RLL`` (φ limited to 80°);
- rate error = (desired rate − gyro q) × scaler, the scaler = SCALING_SPEED / airspeed
  (limited as ArduPlane limits it);
- integrator += rate error · max(I, 0.15 when FF = 0) · TCONST · dt · scaler, only above half of
  ARSPD_FBW_MIN, not further into a saturated output, limited to ± IMAX/100 degrees;
- output (degrees of a ±45° "servo", + = nose up) = desired rate · (max((P − I·TCONST)·TCONST − D, 0)
  + FF) · scaler + D · rate error + integrator, faded out linearly beyond LIM_ROLL_CD + 5° of bank;
- the servo follows the output through a first-order lag (``servo_tau_s``; a hobby servo's
  transit, not an ArduPlane parameter).

Its gains are the ALFA replay's tuning parameters (ArduPlane's defaults as the start, its own
ranges as bounds, :data:`imflysim.validation.tuning.ALFA_KNOBS`). Output in JSBSim's sign
(elevator +1 = nose down), on the T-28's ``validation/elevator-cmd-norm``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

GRAVITY_MPS2 = 9.80665
SERVO_THROW_DEG = 45.0
"""ArduPlane's servo scale: ±4500 centidegrees is the full throw."""
UPDATE_HZ = 50.0
"""ArduPlane 3.9's main loop (SCHED_LOOP_RATE): the rate the pitch loop runs and its output is held."""


@dataclass(frozen=True)
class ArduPlanePitchGains:
    """ArduPlane's pitch-loop parameters (its names in the comments, its defaults as the defaults)."""

    tconst_s: float = 0.5  # PTCH2SRV_TCONST
    p: float = 1.0  # PTCH2SRV_P
    d: float = 0.04  # PTCH2SRV_D
    i: float = 0.3  # PTCH2SRV_I
    ff: float = 0.0  # PTCH2SRV_FF
    roll_ff: float = 1.0  # PTCH2SRV_RLL
    imax_cd: float = 3000.0  # PTCH2SRV_IMAX
    scaling_speed_mps: float = 15.0  # SCALING_SPEED
    airspeed_min_mps: float = 9.0  # ARSPD_FBW_MIN
    airspeed_max_mps: float = 22.0  # ARSPD_FBW_MAX
    roll_limit_deg: float = 45.0  # LIM_ROLL_CD / 100
    servo_tau_s: float = 0.05
    """The elevator servo's first-order time constant (a hobby servo: 0.1–0.15 s per 60° of transit)."""

    def __post_init__(self):
        problems = [
            f"{name} = {value} must be {rule}"
            for name, value, ok, rule in (
                ("tconst_s", self.tconst_s, self.tconst_s >= 0.1, ">= 0.1 s (ArduPlane's floor)"),
                ("p", self.p, self.p >= 0.0, ">= 0"),
                ("d", self.d, self.d >= 0.0, ">= 0"),
                ("i", self.i, self.i >= 0.0, ">= 0"),
                ("ff", self.ff, self.ff >= 0.0, ">= 0"),
                ("imax_cd", self.imax_cd, 0.0 <= self.imax_cd <= 4500.0, "within 0..4500"),
                ("scaling_speed_mps", self.scaling_speed_mps, self.scaling_speed_mps > 0.0, "> 0"),
                ("servo_tau_s", self.servo_tau_s, self.servo_tau_s >= 0.0, ">= 0"),
            )
            if not (ok and math.isfinite(value))
        ]
        if problems:
            raise ValueError("ArduPlane pitch gains: " + "; ".join(problems))


def speed_scaler(gains: ArduPlanePitchGains, airspeed_mps: float) -> float:
    """ArduPlane's control-gain scaler: SCALING_SPEED / airspeed, limited to cover the configured airspeeds."""
    raw = gains.scaling_speed_mps / airspeed_mps if airspeed_mps > 1e-4 else 2.0
    low = min(0.5, 0.5 * gains.airspeed_min_mps / gains.scaling_speed_mps)
    high = max(2.0, 1.5 * gains.airspeed_max_mps / gains.scaling_speed_mps)
    return min(max(raw, low), high)


class ArduPlanePitchLoop:
    """One aircraft's pitch loop: call :meth:`step` every physics frame; it updates at :data:`UPDATE_HZ`."""

    def __init__(self, gains: ArduPlanePitchGains, trim_elevator_norm: float, physics_dt_s: float):
        self.gains = gains
        self.physics_dt_s = physics_dt_s
        limit_deg = gains.imax_cd / 100.0
        self.integrator_deg = min(max(-trim_elevator_norm * SERVO_THROW_DEG, -limit_deg), limit_deg)
        """The rate integrator (degrees of servo, + = nose up), started at the trimmed elevator, as in flight."""
        self.last_out_deg = self.integrator_deg
        self.command_norm = trim_elevator_norm
        """The loop's output held between updates (JSBSim sign, +1 = nose down)."""
        self.servo_norm = trim_elevator_norm
        """The servo's position (JSBSim sign)."""
        self.time_s = 0.0
        self.next_update_s = 0.0

    def step(
        self, pitch_cmd_rad: float, pitch_rad: float, roll_rad: float, q_radps: float, airspeed_mps: float
    ) -> float:
        """Advance one physics frame; returns the elevator servo's position (JSBSim sign)."""
        if self.time_s >= self.next_update_s - 1e-9:
            self.command_norm = self._update(pitch_cmd_rad, pitch_rad, roll_rad, q_radps, airspeed_mps)
            self.next_update_s += 1.0 / UPDATE_HZ
        tau = self.gains.servo_tau_s
        dt = self.physics_dt_s
        blend = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
        self.servo_norm += (self.command_norm - self.servo_norm) * blend
        self.time_s += dt
        return self.servo_norm

    def _update(self, pitch_cmd_rad, pitch_rad, roll_rad, q_radps, airspeed_mps) -> float:
        g = self.gains
        dt = 1.0 / UPDATE_HZ
        scaler = speed_scaler(g, airspeed_mps)
        bank = min(max(roll_rad, -math.radians(80.0)), math.radians(80.0))
        turn_speed = max(airspeed_mps, g.airspeed_min_mps, 1.0)
        if abs(pitch_rad) > math.radians(70.0):
            rate_offset = 0.0
        else:
            rate_offset = (
                math.cos(pitch_rad)
                * abs(math.degrees(GRAVITY_MPS2 / turn_speed * math.tan(bank) * math.sin(bank)))
                * g.roll_ff
            )
        desired_rate = math.degrees(pitch_cmd_rad - pitch_rad) / g.tconst_s + rate_offset
        rate_error = (desired_rate - math.degrees(q_radps)) * scaler
        k_i = max(g.i, 0.15) if g.ff == 0.0 else g.i
        if g.i > 0.0:
            if airspeed_mps > 0.5 * g.airspeed_min_mps:
                delta = rate_error * k_i * g.tconst_s * dt * scaler
                if self.last_out_deg < -SERVO_THROW_DEG:
                    delta = max(delta, 0.0)
                elif self.last_out_deg > SERVO_THROW_DEG:
                    delta = min(delta, 0.0)
                self.integrator_deg += delta
        else:
            self.integrator_deg = 0.0
        limit_deg = g.imax_cd / 100.0
        self.integrator_deg = min(max(self.integrator_deg, -limit_deg), limit_deg)
        kp_ff = max((g.p - g.i * g.tconst_s) * g.tconst_s - g.d, 0.0)
        out = desired_rate * (kp_ff + g.ff) * scaler + rate_error * g.d + self.integrator_deg
        roll_deg = abs(math.degrees(roll_rad))
        if roll_deg > 90.0:
            roll_deg = 180.0 - roll_deg
        if roll_deg > g.roll_limit_deg + 5.0 and g.roll_limit_deg < 85.0 and abs(math.degrees(pitch_rad)) < 70.0:
            out *= 1.0 - (roll_deg - (g.roll_limit_deg + 5.0)) / (90.0 - g.roll_limit_deg)
        self.last_out_deg = out  # before the limit: what the next update's anti-windup looks at
        out = min(max(out, -SERVO_THROW_DEG), SERVO_THROW_DEG)
        return -out / SERVO_THROW_DEG
