"""Replaying NanoBench on the simulated Crazyflie: motor commands open loop, setpoints closed loop.

Two replays of one run, both scored by *horizon errors*: from many logged states (every
:data:`START_EVERY_S` of the flying part) the simulated Crazyflie flies for each horizon in
:data:`HORIZONS_S` and its attitude (the angle of the rotation between the simulated and
the Vicon attitude) and position (distance) are compared with the log there.

- **Open loop** (:attr:`ReplayMode.OPEN_LOOP`): the logged PWM commands of the four
  motors drive the rotor model directly (the battery voltage as logged).
- **Closed loop** (:attr:`ReplayMode.CLOSED_LOOP`): the logged position setpoints go
  through *our* multicopter controller (the PX4-style outer loops of
  ``autopilot/multicopter.py`` in Offboard mode, and imfly_quad's inner loops inside
  JSBSim), reached through the autopilot handle as any offboard client would.

:func:`follow` is the closed loop over the whole flying part (the trajectory a user sees).
A replay *diverges* when the state goes non-finite or the vehicle goes through the floor
(or, closed loop, ends further than :data:`DIVERGED_POSITION_M` from the log).
The model is tuned on :data:`~imflysim.validation.nanobench.TUNING_RUN` only.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from imflysim.autopilot.fleet import Fleet
from imflysim.autopilot.group import Member
from imflysim.autopilot.interface import FlightMode, OffboardSetpoint
from imflysim.frames import LocalFrame
from imflysim.physics.environment import Environment
from imflysim.physics.fdm import FIELD_INDEX, STATE_SCALE, FlightState, InitialState, JSBSimFDM
from imflysim.physics.mass_properties import force_location_frd_m, mass_properties
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.validation.nanobench import NanoBenchRun, euler_to_quat, quat_to_euler, rotation_angle_deg
from imflysim.validation.stats import ErrorStats

MODEL = "crazyflie21"
DT_S = 1.0 / 500.0
"""Physics step: the Crazyflie's attitude loop runs at 500 Hz on board, its rotors answer in tens of ms."""
OUTER_STEPS = 5
"""Physics steps per outer-loop step (100 Hz, the log's and the on-board position loop's rate)."""
HORIZONS_S = (0.1, 0.5)
START_EVERY_S = 0.1
ORIGIN = (0.0, 0.0)
LOCAL = LocalFrame(ORIGIN[0], ORIGIN[1], 0.0)
"""The motion-capture frame on the globe: Vicon north/east about ORIGIN (the one local frame, frames.py)."""
"""Where the Vicon origin is put on the globe (lat, lon; the floor at 0 m AMSL)."""
DIVERGED_POSITION_M = 1.0

# the crazyflie21 model's inputs (aircraft/crazyflie21/crazyflie21.xml), written as a logged run asks
VBAT_PROPERTY = "rotors/vbat-V"
MOTOR_TAU_PROPERTY = "rotors/motor-tau-s"
THRUST_SCALE_PROPERTIES = tuple(f"rotors/motor{i + 1}/thrust-scale" for i in range(4))
MOTOR_STATE_PROPERTIES = tuple(f"fcs/motor-pos-norm[{i}]" for i in range(4))
CURVE_PROPERTIES = ("rotors/vmotor2thrust0-N", "rotors/vmotor2thrust1-N_per_V", "rotors/vmotor2thrust2-N_per_V2",
                    "rotors/vmotor2thrust3-N_per_V3")
THRUST_FORCES = tuple(f"motor{i + 1}-thrust" for i in range(4))
QUAD_X_SPIN = (1.0, 1.0, -1.0, -1.0)
"""PX4 quad-X: motors 1 and 2 turn counter-clockwise seen from above (their reaction yaws the body right),
3 and 4 clockwise."""


class ReplayMode(str, enum.Enum):
    OPEN_LOOP = "open-loop"
    """Logged motor commands, open loop."""
    CLOSED_LOOP = "closed-loop"
    """Logged position setpoints through our multicopter controller."""


@dataclass(frozen=True)
class CrazyflieSettings:
    """The Crazyflie as a replay flies it: rotor model and (closed loop) controller parameters.

    ``thrust_scales`` multiply Bitcraze's thrust curve per motor (PX4 order);
    ``command_delay_s`` is how much later the logged motor commands act than their log
    time (radio log versus Vicon clock); ``controller`` holds PX4 parameters.
    """

    thrust_scales: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    motor_tau_s: float = 0.05
    command_delay_s: float = 0.0
    controller: tuple[tuple[str, float], ...] = ()


RATE_GAINS_FROM_F450 = (
    ("MC_ROLLRATE_P", 0.04), ("MC_ROLLRATE_I", 0.05), ("MC_ROLLRATE_D", 0.0008),
    ("MC_PITCHRATE_P", 0.04), ("MC_PITCHRATE_I", 0.05), ("MC_PITCHRATE_D", 0.0008),
    ("MC_YAWRATE_P", 0.05), ("MC_YAWRATE_I", 0.02),
)
"""PX4's rate gains (made for an F450, as imfly_quad) divided by the Crazyflie's larger angular acceleration per
unit of normalised torque (about 680 against 190 rad/s², so ÷ 3.6, rounded): a starting point, not tuned."""

UNTUNED = CrazyflieSettings(controller=tuple(sorted(RATE_GAINS_FROM_F450 + (("MPC_THR_HOVER", 0.8),))))
"""Bitcraze's curve as it is, the estimated motor lag, and the derived rate gains; MPC_THR_HOVER at PX4's maximum
(0.8: the Crazyflie needs about 0.84 on a sagging cell, the velocity loop's integrator makes up the rest)."""
TUNED = CrazyflieSettings(
    thrust_scales=(0.5936, 0.6275, 0.5630, 0.6622), motor_tau_s=0.05, command_delay_s=0.0,
    controller=tuple(sorted(UNTUNED.controller + (("MPC_XY_P", 2.0), ("MPC_XY_VEL_P_ACC", 4.5)))))
"""Tuned on the tuning run only (``imflysim validate nanobench --tune``; the values as it prints them).
docs/validation.md says what changed and by how much."""


@dataclass(frozen=True)
class HorizonErrors:
    horizon_s: float
    attitude_deg: ErrorStats
    """Over the start points: the rotation angle between simulated and measured attitude."""
    position_m: ErrorStats


@dataclass(frozen=True, eq=False)
class HorizonReplay:
    run: str
    mode: ReplayMode
    starts_s: np.ndarray
    horizons: tuple[HorizonErrors, ...]
    attitude_deg: dict[float, np.ndarray]
    position_m: dict[float, np.ndarray]
    diverged: str = ""


@dataclass(frozen=True, eq=False)
class FollowReplay:
    """The closed loop over the whole flying part."""

    run: str
    time_s: np.ndarray
    sim_pos_ned_m: np.ndarray
    log_pos_ned_m: np.ndarray
    setpoint_ned_m: np.ndarray
    position_error: ErrorStats
    attitude_error: ErrorStats
    diverged: str = ""
    extra: dict[str, float] = field(default_factory=dict)


class SimCrazyflie:
    """One simulated Crazyflie, restartable from logged states."""

    def __init__(self, settings: CrazyflieSettings):
        self.settings = settings
        self.fdm = JSBSimFDM(resolve_model(MODEL, DEFAULT_AIRCRAFT_DIR), DT_S)
        self.fdm.initialize(InitialState(ORIGIN[0], ORIGIN[1], 1.0), Environment(), seed=0, trim=False)
        self.fdm[MOTOR_TAU_PROPERTY] = settings.motor_tau_s
        for prop, s in zip(THRUST_SCALE_PROPERTIES, settings.thrust_scales):
            self.fdm[prop] = s
        pm = self.fdm.fdm.get_property_manager()
        self.set_vbat = pm.get_node(VBAT_PROPERTY).set_double_value
        self.motor_state = [pm.get_node(p).set_double_value for p in MOTOR_STATE_PROPERTIES]

    def state_of(self, run: NanoBenchRun, i: int) -> FlightState:
        n, e, d = run.pos_ned_m[i]
        lat, lon, _ = LOCAL.geodetic(n, e, 0.0)
        roll, pitch, yaw = quat_to_euler(run.quat_wxyz[i])
        return FlightState(float(lat), float(lon), float(-d), float(roll), float(pitch), float(yaw),
                           tuple(float(v) for v in run.vel_ned_mps[i]),
                           tuple(float(v) for v in run.body_rates_radps[i]))

    def start(self, run: NanoBenchRun, i: int, motors: np.ndarray) -> None:
        self.fdm.set_state(self.state_of(run, i))
        self.set_vbat(float(run.vbat_v[i]))
        self.fdm.set_actuators(motors.tolist())
        for setter, u in zip(self.motor_state, motors.tolist()):
            setter(u)  # the motors already turn at the logged command

    def row(self) -> np.ndarray:
        return np.array(self.fdm.read_raw()) * STATE_SCALE

    def constants(self) -> dict:
        """What the identification needs of the model: thrust curve, rotor positions and spins, mass, inertia."""
        mp = mass_properties(self.fdm)
        where = np.array([force_location_frd_m(self.fdm, name) for name in THRUST_FORCES])
        return {"curve": tuple(self.fdm[p] for p in CURVE_PROPERTIES), "x_fwd": where[:, 0], "y_right": where[:, 1],
                "spin": np.array(QUAD_X_SPIN), "mass_kg": mp.mass_kg, "inertia": mp.inertia_kgm2}


def ned_to_body(quat_wxyz: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """Vectors (n, 3) in NED expressed in the body frame of attitudes (n, 4) (body FRD → NED quaternions)."""
    w, x, y, z = quat_wxyz.T
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])  # (3, 3, n): body → NED
    return np.einsum("jin,nj->ni", r, v_ned)


def _pose(row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n, e, _ = LOCAL.ned(row[FIELD_INDEX["lat_deg"]], row[FIELD_INDEX["lon_deg"]], 0.0)
    pos = np.array([float(n), float(e), -row[FIELD_INDEX["alt_amsl_m"]]])
    q = euler_to_quat(row[FIELD_INDEX["roll_rad"]], row[FIELD_INDEX["pitch_rad"]], row[FIELD_INDEX["yaw_rad"]])
    return pos, q


def start_indices(run: NanoBenchRun, horizon_s: float = max(HORIZONS_S)) -> np.ndarray:
    """Start rows every START_EVERY_S of the flying part, each followed by ``horizon_s`` of flight."""
    fly = run.flying()
    t = run.time_s
    idx = np.nonzero(fly)[0]
    if idx.size == 0:
        return idx
    first, last = idx[0], idx[-1]
    ok = [i for i in range(first, last + 1)
          if fly[i] and t[i] + horizon_s <= t[last] and fly[np.searchsorted(t, t[i] + horizon_s)]]
    starts, next_t = [], -math.inf
    for i in ok:
        if t[i] >= next_t - 1e-9:
            starts.append(i)
            next_t = t[i] + START_EVERY_S
    return np.array(starts, dtype=int)


def _hold(run: NanoBenchRun, values: np.ndarray, t_s: float) -> np.ndarray:
    i = int(np.searchsorted(run.time_s, t_s, side="right")) - 1
    return values[min(max(i, 0), len(values) - 1)]


def horizon_replay(run: NanoBenchRun, mode: ReplayMode, settings: CrazyflieSettings = TUNED,
                   progress: Callable[[float], None] | None = None, max_starts: int | None = None) -> HorizonReplay:
    """The horizon errors of one run and replay mode (the first ``max_starts`` start points if given)."""
    starts = start_indices(run)[:max_starts]
    if starts.size < 2:
        raise ValueError(f"{run.name}: fewer than 2 start points in the flying part")
    craft = SimCrazyflie(settings)
    frames = {h: int(round(h / DT_S)) for h in HORIZONS_S}
    last = max(frames.values())
    att = {h: [] for h in HORIZONS_S}
    pos = {h: [] for h in HORIZONS_S}
    diverged = ""
    delay = settings.command_delay_s
    for i in starts.tolist():
        t0 = float(run.time_s[i])
        craft.start(run, i, _hold(run, run.motors, t0 - delay))
        ctl = _Controller(craft, run, t0, settings) if mode is ReplayMode.CLOSED_LOOP else None
        for k in range(1, last + 1):
            t = t0 + k * DT_S
            craft.set_vbat(float(_hold(run, run.vbat_v, t)))
            if ctl is None:
                craft.fdm.set_actuators(_hold(run, run.motors, t - delay).tolist())
            craft.fdm.run()
            if ctl is not None and k % OUTER_STEPS == 0:
                ctl.step(t)
            for h, n in frames.items():
                if k == n:
                    row = craft.row()
                    if not np.isfinite(row).all():
                        diverged = f"{run.name}: the flight dynamics diverged (non-finite state) from t = {t0:.2f} s"
                        break
                    p, q = _pose(row)
                    j = int(np.searchsorted(run.time_s, t - 1e-9))
                    j = min(j, len(run.time_s) - 1)
                    att[h].append(float(rotation_angle_deg(q, run.quat_wxyz[j])))
                    pos[h].append(float(np.linalg.norm(p - run.pos_ned_m[j])))
            if diverged:
                break
        if diverged:
            break
        if progress is not None:
            progress(max(HORIZONS_S))
    horizons = tuple(HorizonErrors(h, ErrorStats.of(att[h], "deg"), ErrorStats.of(pos[h], "m"))
                     for h in HORIZONS_S if len(att[h]) >= 2)
    return HorizonReplay(run=run.name, mode=mode, starts_s=run.time_s[starts[:len(att[HORIZONS_S[0]])]],
                         horizons=horizons, attitude_deg={h: np.array(v) for h, v in att.items()},
                         position_m={h: np.array(v) for h, v in pos.items()}, diverged=diverged)


class _Controller:
    """Our multicopter autopilot flying the logged setpoints in Offboard, from the logged state at ``t0``."""

    def __init__(self, craft: SimCrazyflie, run: NanoBenchRun, t0: float, settings: CrazyflieSettings):
        self.craft, self.run = craft, run
        spec = craft.fdm.spec
        self.fleet = Fleet([Member(0, "crazyflie", spec, craft.fdm, True)], 1, (ORIGIN[0], ORIGIN[1], 0.0))
        self.status = np.zeros(1, dtype=np.int8)
        self.t_log0 = t0
        self.fleet.update(craft.row()[None, :], self.status, 0.0, 0.0)
        handle = self.fleet.handle(0)
        for name, value in settings.controller:
            ok, _, reason = handle.param_set(name, value)
            if not ok:
                raise ValueError(f"controller parameter {name}: {reason}")
        self.handle = handle
        self._send(t0)
        self._send(t0)
        result = handle.set_mode(FlightMode.OFFBOARD)
        if not result.ok:
            raise RuntimeError(f"Offboard refused: {result}")
        self.fleet.update(craft.row()[None, :], self.status, 0.0, 0.0)

    def _send(self, t_log: float) -> None:
        n, e, d = _hold(self.run, self.run.setpoint_ned_m, t_log)
        lat, lon, _ = LOCAL.geodetic(n, e, 0.0)
        yaw = float(_hold(self.run, self.run.setpoint_yaw_rad, t_log))
        setpoint = OffboardSetpoint(global_position=(float(lat), float(lon), float(-d)), yaw_rad=yaw)
        self.handle.offboard_setpoint(setpoint)

    def step(self, t_log: float) -> None:
        self._send(t_log)
        self.fleet.update(self.craft.row()[None, :], self.status, t_log - self.t_log0, OUTER_STEPS * DT_S)


def follow(run: NanoBenchRun, settings: CrazyflieSettings = TUNED,
           progress: Callable[[float], None] | None = None, max_duration_s: float | None = None) -> FollowReplay:
    """Closed loop over the whole flying part (its first ``max_duration_s`` if given), from its first logged state."""
    fly = np.nonzero(run.flying())[0]
    if fly.size < 2:
        raise ValueError(f"{run.name}: no flying part")
    i0, i1 = int(fly[0]), int(fly[-1])
    craft = SimCrazyflie(settings)
    t0, t1 = float(run.time_s[i0]), float(run.time_s[i1])
    if max_duration_s is not None:
        t1 = min(t1, t0 + max_duration_s)
    craft.start(run, i0, run.motors[i0])
    ctl = _Controller(craft, run, t0, settings)
    n_outer = int((t1 - t0) / (OUTER_STEPS * DT_S))
    ts, sim_p, sim_q = [], [], []
    diverged = ""
    for s in range(1, n_outer + 1):
        for _ in range(OUTER_STEPS):
            craft.fdm.run()
        t = t0 + s * OUTER_STEPS * DT_S
        craft.set_vbat(float(_hold(run, run.vbat_v, t)))
        row = craft.row()
        if not np.isfinite(row).all():
            diverged = f"{run.name}: the flight dynamics diverged (non-finite state) at t = {t:.2f} s"
            break
        if row[FIELD_INDEX["alt_agl_m"]] < 0.0:
            diverged = f"{run.name}: the simulated Crazyflie went through the floor at t = {t:.2f} s"
            break
        ctl.step(t)
        p, q = _pose(row)
        ts.append(t)
        sim_p.append(p)
        sim_q.append(q)
        if progress is not None and s % 100 == 0:
            progress(100 * OUTER_STEPS * DT_S)
    ts_a = np.array(ts)
    j = np.clip(np.searchsorted(run.time_s, ts_a - 1e-9), 0, len(run.time_s) - 1)
    sim_p_a, sim_q_a = np.array(sim_p), np.array(sim_q)
    pos_err = np.linalg.norm(sim_p_a - run.pos_ned_m[j], axis=1)
    att_err = rotation_angle_deg(sim_q_a, run.quat_wxyz[j])
    if not diverged and pos_err.size and pos_err[-1] > DIVERGED_POSITION_M:
        diverged = f"{run.name}: the closed loop ended {pos_err[-1]:.2f} m from the logged position"
    track = np.linalg.norm(sim_p_a - run.setpoint_ned_m[j], axis=1)
    return FollowReplay(run=run.name, time_s=ts_a, sim_pos_ned_m=sim_p_a, log_pos_ned_m=run.pos_ned_m[j],
                        setpoint_ned_m=run.setpoint_ned_m[j], position_error=ErrorStats.of(pos_err, "m"),
                        attitude_error=ErrorStats.of(att_err, "deg"), diverged=diverged,
                        extra={"sim_setpoint_rms_m": float(np.sqrt(np.mean(track ** 2))),
                               "log_setpoint_rms_m": float(np.sqrt(np.mean(
                                   np.linalg.norm(run.pos_ned_m[j] - run.setpoint_ned_m[j], axis=1) ** 2)))})
