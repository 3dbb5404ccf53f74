"""Replaying the ALFA flight on the simulated Carbon Z T-28 and scoring its pitch.

The replay is the paper's validation (its Figs. 7–8) on a flight nobody here flew: the
logged commanded pitch and roll (~19 Hz, held between messages as the autopilot held
them) drive the simulated aircraft's attitude loops (imfly_fw's inner loops, inside
JSBSim), and the logged commanded airspeed drives a speed loop (throttle PI with the
trim throttle as feed-forward) or, since the fourth round, the logged throttle drives the motor
(:class:`ThrottleSource`); the aircraft starts from the logged state at the
segment's first attitude measurement (position, attitude, body rates, ground velocity)
in the logged wind estimate (its mean over the segment, as a constant mean wind). The
simulated pitch is compared with the **measured** pitch at the instants it was measured
(the attitude messages' stamps, ~2.5 Hz): error = simulation − measurement.

Segments (:class:`AlfaSegment`): the normal flight before the engine cut splits in two
halves; the model and the loops are tuned on ``tune`` only and reported on ``test``
(held out). ``glide`` is the engine-cut glide (throttle zero), a second check on its sink
rate and pitch. A replay *diverges* when the state goes non-finite, the aircraft reaches
the ground, or a compared attitude differs from the measurement by more than
:data:`DIVERGED_ERROR_DEG`.
"""

from __future__ import annotations

import enum
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from imflysim.autopilot.fixedwing import INNER_LOOP_GAINS
from imflysim.autopilot.params import ParamStore
from imflysim.physics.environment import Environment
from imflysim.physics.fdm import FIELD_INDEX, STATE_SCALE, FlightState, InitialState, JSBSimFDM
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.validation.alfa import AlfaFlight
from imflysim.validation.arduplane_pitch import ArduPlanePitchGains, ArduPlanePitchLoop
from imflysim.validation.stats import ErrorStats

MODEL = "carbonz_t28"
DT_S = 1.0 / 120.0
"""Physics step (the simulator's default rate)."""
TRACE_HZ = 30.0
"""Rate of the recorded simulated trace (plots)."""
DIVERGED_ERROR_DEG = 45.0
"""A compared attitude further than this from the measurement: the replay lost the aircraft."""
RAD = math.pi / 180
WIND_UPDATE_S = 0.1
"""How often a replay in the logged wind (:attr:`WindModel.LOGGED`) updates it (the estimate is logged at ~2 Hz)."""


class WindModel(str, enum.Enum):
    MEAN = "mean"
    """The logged wind estimate's mean over the segment, constant."""
    LOGGED = "logged"
    """The logged wind estimate as it was logged (~2 Hz, interpolated), from the segment's start on."""


AIRFRAME_PROPERTIES: dict[str, str] = {
    "CMQ": "aero/t28/cmq",
    "CMA_SCALE": "aero/t28/cma-scale",
    "CMDE": "aero/t28/cmde",
    "CMADOT": "aero/t28/cmadot",
    "CLADOT": "aero/t28/cladot",
    "CD0_DELTA": "aero/t28/cd0-delta",
    "CDI_DELTA": "aero/t28/cdi-delta",
    "THRUST_SCALE": "propulsion/t28/thrust-scale",
}
"""The T-28's longitudinal coefficients a replay may set (pitch damping Cmq, a factor on the static stability
Cm(alpha), elevator power Cmde per rad, the downwash lag; since the fifth round the energy balance's drag-polar
corrections ΔCD0, Δk and the propeller's thrust factor, :mod:`~imflysim.validation.alfa_energy`): name → the
model's property (``carbonz_t28.xml`` declares them)."""


def _model_defaults() -> dict[str, float]:
    spec = resolve_model(MODEL, DEFAULT_AIRCRAFT_DIR)
    root = ET.parse(spec.aircraft_path / MODEL / f"{MODEL}.xml").getroot()
    declared = {e.text.strip(): float(e.get("value", "nan")) for e in root.iter("property") if e.get("value")}
    return {name: declared[prop] for name, prop in AIRFRAME_PROPERTIES.items()}


AIRFRAME_DEFAULTS: dict[str, float] = _model_defaults()
"""The coefficients' values in the model file (its estimates)."""


class ThrottleSource(str, enum.Enum):
    SPEED_LOOP = "speed-loop"
    """A throttle PI on the commanded airspeed around the trimmed throttle (the replay's own speed loop)."""
    LOGGED = "logged"
    """The throttle ArduPilot logged (``vfr_hud``, ~2.5 Hz, held between messages) through the ESC law
    (:attr:`ReplaySettings.esc_exponent`); the speed loop's P and I act on top of it (0 leaves it alone)."""


class PitchLoop(str, enum.Enum):
    IMFLY_FW = "imfly_fw"
    """imfly_fw's PX4-style pitch loop (inside JSBSim), with the settings' PX4 parameters."""
    ARDUPLANE = "arduplane"
    """ArduPlane's pitch loop (:mod:`imflysim.validation.arduplane_pitch`), what the real aircraft flew."""


class AlfaSegment(str, enum.Enum):
    TUNE = "tune"
    """First half of the normal flight (before the engine cut): the only data tuning sees."""
    TEST = "test"
    """Second half of the normal flight: held out, the reported figures."""
    GLIDE = "glide"
    """From the engine cut to the end of the log: throttle zero."""


@dataclass(frozen=True)
class TimeSpan:
    start_s: float
    end_s: float

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


def segment_span(flight: AlfaFlight, segment: AlfaSegment) -> TimeSpan:
    """The log times a segment covers."""
    half = 0.5 * flight.engine_cut_s
    if segment is AlfaSegment.TUNE:
        return TimeSpan(0.0, half)
    if segment is AlfaSegment.TEST:
        return TimeSpan(half, flight.engine_cut_s)
    return TimeSpan(flight.engine_cut_s, flight.end_s)


@dataclass(frozen=True)
class ReplaySettings:
    """What the replay flies with: the inner loops' PX4 parameters and the speed loop.

    ``loop_params`` are PX4 names (FW_P_TC, FW_PR_P, …) as imfly_fw's inner loops take
    them; anything not named keeps PX4's default. The speed loop is
    ``throttle = trim + speed_p·e + speed_i·∫e`` with ``e`` the airspeed error (m/s) and
    ``trim`` the model's trimmed throttle at the initial airspeed.
    """

    loop_params: tuple[tuple[str, float], ...] = ()
    speed_p_per_mps: float = 0.05
    speed_i_per_m: float = 0.02
    airspeed_trim_mps: float = 16.0
    """FW_AIRSPD_TRIM: the loops' airspeed-scaler reference (the flight's commanded cruise)."""
    pitch_offset_deg: float = 0.0
    """Added to every commanded pitch (ArduPlane's TRIM_PITCH_CD, which its log's commands leave out)."""
    wind: WindModel = WindModel.LOGGED
    """The wind the replay flies in (the logged estimate as logged: chosen on the first half, docs/validation.md)."""
    pitch_loop: PitchLoop = PitchLoop.IMFLY_FW
    """Which loop turns the commanded pitch into elevator (the roll loop is imfly_fw's either way)."""
    arduplane: ArduPlanePitchGains = ArduPlanePitchGains()
    """The ArduPlane pitch loop's gains (used with :attr:`PitchLoop.ARDUPLANE`)."""
    airframe: tuple[tuple[str, float], ...] = ()
    """The T-28's coefficients set for the replay (:data:`AIRFRAME_PROPERTIES`); the others keep the model's."""
    throttle: ThrottleSource = ThrottleSource.SPEED_LOOP
    """What sets the throttle in powered flight (the glide's is zero either way)."""
    esc_exponent: float = 2.0
    """The ESC law of :attr:`ThrottleSource.LOGGED`: the model's motor power fraction (JSBSim's electric engine:
    shaft power = throttle × its maximum) = logged throttle ** esc_exponent. An ESC sets the motor's voltage in
    proportion to the throttle, and the propeller's power grows faster than linearly with its speed
    (docs/validation.md, fourth round: 2 chosen on the tuning half)."""

    def __post_init__(self):
        store = ParamStore("fixed_wing", MODEL)
        problems = [store.check(name, value) for name, value in self.loop_params]
        problems += [
            f"{name}: not a T-28 coefficient a replay sets (one of {', '.join(AIRFRAME_PROPERTIES)})"
            for name, _ in self.airframe
            if name not in AIRFRAME_PROPERTIES
        ]
        problems += [f"{name}: {value} is not finite" for name, value in self.airframe if not math.isfinite(value)]
        if not (math.isfinite(self.esc_exponent) and 0.5 <= self.esc_exponent <= 4.0):
            problems.append(f"esc_exponent: {self.esc_exponent} must be within 0.5..4 (power = throttle ** it)")
        problems = [p for p in problems if p]
        if problems:
            raise ValueError("; ".join(problems))

    def param(self, name: str) -> float:
        return dict(self.loop_params).get(name, _PX4_DEFAULTS[name])

    def coefficient(self, name: str) -> float:
        return dict(self.airframe).get(name, AIRFRAME_DEFAULTS[name])

    def with_params(self, **values: float) -> ReplaySettings:
        merged = dict(self.loop_params) | values
        return replace(self, loop_params=tuple(sorted(merged.items())))


_PX4_DEFAULTS = ParamStore("fixed_wing", MODEL).defaults

UNTUNED = ReplaySettings()
"""PX4's defaults (and a generic speed loop): the starting point of the tuning."""

SECOND_ROUND = replace(
    UNTUNED.with_params(
        FW_R_TC=0.8169, FW_P_TC=0.7794, FW_RR_P=0.005, FW_RR_FF=0.5845, FW_PR_P=0.2861, FW_PR_FF=0.1, FW_PR_I=0.9956
    ),
    speed_p_per_mps=0.3,
    pitch_offset_deg=0.8846,
)
"""The second round's tuning (imfly_fw's pitch loop, the model's coefficients, the whole first half scored), kept
for the comparison in docs/validation.md."""

THIRD_ROUND = replace(
    UNTUNED.with_params(FW_R_TC=0.5852, FW_RR_P=0.06467, FW_RR_FF=0.3981),
    speed_p_per_mps=0.08684,
    pitch_offset_deg=0.8605,
    pitch_loop=PitchLoop.ARDUPLANE,
    arduplane=ArduPlanePitchGains(
        tconst_s=0.7728, p=0.6547, d=0.1024, i=0.4088, ff=0.0, roll_ff=0.8508, servo_tau_s=0.0337
    ),
    airframe=(("CMA_SCALE", 0.5), ("CMDE", -1.185), ("CMQ", -12.14)),
)
"""The third round's tuning (the speed loop on the commanded airspeed; tuned on the first half of the normal flight
only, its first 10 s unscored, 500 evaluations): ArduPlane's pitch loop (the aircraft's own), imfly_fw's roll loop,
the T-28's pitch damping, static stability and elevator power. Kept for the comparison in docs/validation.md."""

FOURTH_ROUND = replace(
    UNTUNED.with_params(FW_R_TC=0.5576, FW_RR_P=0.005904, FW_RR_FF=0.3909),
    speed_p_per_mps=0.0,
    speed_i_per_m=0.0,
    pitch_offset_deg=0.4867,
    pitch_loop=PitchLoop.ARDUPLANE,
    arduplane=ArduPlanePitchGains(
        tconst_s=0.6724, p=0.6824, d=0.05513, i=0.4082, ff=0.0, roll_ff=0.9069, servo_tau_s=0.06468
    ),
    airframe=(("CMA_SCALE", 1.985), ("CMDE", -1.175), ("CMQ", -11.3)),
    throttle=ThrottleSource.LOGGED,
    esc_exponent=1.793,
)
"""The fourth round's tuning (``imflysim validate alfa --tune``: from :data:`THIRD_ROUND`'s values, 400 evaluations,
the values as it prints them): the motor on the logged throttle through the ESC law (no speed loop), the T-28 with
its tail's downwash lag (in the model file); tuned on the first half of the normal flight only, its first 10 s
unscored. Kept for the comparison in docs/validation.md."""


TUNED = replace(
    UNTUNED.with_params(FW_R_TC=0.5772, FW_RR_P=0.005, FW_RR_FF=0.4036),
    speed_p_per_mps=0.0,
    speed_i_per_m=0.0,
    pitch_offset_deg=0.4083,
    pitch_loop=PitchLoop.ARDUPLANE,
    arduplane=ArduPlanePitchGains(
        tconst_s=0.7551, p=0.7119, d=0.06015, i=0.391, ff=0.0, roll_ff=0.9642, servo_tau_s=0.09048
    ),
    airframe=(
        ("CD0_DELTA", 0.0),
        ("CDI_DELTA", 0.0),
        ("CMA_SCALE", 2.097),
        ("CMDE", -1.1),
        ("CMQ", -11.38),
        ("THRUST_SCALE", 0.8569),
    ),
    throttle=ThrottleSource.LOGGED,
    esc_exponent=1.793,
)
"""The fifth round's tuning (``imflysim validate alfa --tune``): the energy balance fitted on the tuning half's logged
quantities (:mod:`~imflysim.validation.alfa_energy`: the propeller's thrust × 0.857, the model's polar kept), then the
pitch side re-tuned from :data:`FOURTH_ROUND`'s values on that model (400 evaluations, the ESC law and the speed loop
left to the energy balance; the values as it prints them); tuned on the first half of the normal flight only, its
first 10 s unscored. docs/validation.md says what changed and by how much."""


@dataclass(frozen=True, eq=False)
class AlfaReplay:
    """One replay: the simulated trace, the compared samples and their statistics."""

    segment: AlfaSegment
    span: TimeSpan
    start_s: float
    """The first attitude measurement in the span: the replay's initial state."""
    trace_time_s: np.ndarray
    trace: dict[str, np.ndarray]
    """Simulated ``pitch_deg``, ``roll_deg``, ``airspeed_mps``, ``alt_amsl_m``, ``climb_mps``, ``throttle``,
    ``elevator`` (normalised position, +1 = nose down), ground velocity ``vel_n_mps``, ``vel_e_mps`` at
    :data:`TRACE_HZ`."""
    compare_time_s: np.ndarray
    measured_pitch_deg: np.ndarray
    simulated_pitch_deg: np.ndarray
    measured_roll_deg: np.ndarray
    simulated_roll_deg: np.ndarray
    pitch_error: ErrorStats | None
    roll_error: ErrorStats | None
    diverged: str = ""
    """Why the replay diverged ("" if it did not)."""
    glide: dict[str, float] = field(default_factory=dict)
    """Engine-cut glide only: mean sink rates (m/s, positive down) of simulation and log."""

    @property
    def pitch_errors_deg(self) -> np.ndarray:
        return self.simulated_pitch_deg - self.measured_pitch_deg


def initial_state(flight: AlfaFlight, t_s: float, wind_ned_mps: tuple[float, float, float]) -> FlightState:
    """The logged state at ``t_s`` (an attitude stamp): attitude and rates measured there, the rest interpolated."""
    k = int(np.searchsorted(flight.attitude_time_s, t_s))
    vel = tuple(float(np.interp(t_s, flight.vel_ned_mps.time_s, flight.vel_ned_mps.values[:, j])) for j in range(3))
    return FlightState(
        lat_deg=float(flight.lat_deg.interp(t_s)),
        lon_deg=float(flight.lon_deg.interp(t_s)),
        alt_amsl_m=float(flight.alt_amsl_m.interp(t_s)),
        roll_rad=float(flight.roll_rad[k]),
        pitch_rad=float(flight.pitch_rad[k]),
        yaw_rad=float(flight.yaw_rad[k]),
        vel_ned_mps=vel,
        body_rates_radps=tuple(float(x) for x in flight.body_rates_radps[k]),
        wind_ned_mps=wind_ned_mps,
    )


def replay(
    flight: AlfaFlight,
    segment: AlfaSegment,
    settings: ReplaySettings = TUNED,
    span: TimeSpan | None = None,
    progress: Callable[[float], None] | None = None,
) -> AlfaReplay:
    """Fly the segment (or ``span`` within the log) and compare the simulated pitch with the measured one.

    ``progress`` is called with the simulated seconds done since its last call.
    """
    span = span or segment_span(flight, segment)
    stamps = flight.attitude_time_s
    inside = (stamps >= span.start_s) & (stamps <= span.end_s)
    if inside.sum() < 3:
        raise ValueError(f"the span {span.start_s:.2f}..{span.end_s:.2f} s holds fewer than 3 attitude measurements")
    start = float(stamps[inside][0])
    w = flight.wind_ned_mps
    in_wind = (w.time_s >= span.start_s) & (w.time_s <= span.end_s)
    wind = w.values[in_wind].mean(axis=0) if in_wind.any() else w.hold(start)
    wind_ned = (float(wind[0]), float(wind[1]), float(wind[2]))
    if settings.wind is WindModel.LOGGED:
        wind_ned = tuple(float(np.interp(start, w.time_s, w.values[:, j])) for j in range(3))
    state0 = initial_state(flight, start, wind_ned)
    glide = segment is AlfaSegment.GLIDE

    fdm = _build(flight, state0, settings.airframe)
    trim_elevator_norm = fdm["fcs/elevator-cmd-norm"]
    _write_loops(fdm, settings, armed=not glide)
    arduplane = None
    if settings.pitch_loop is PitchLoop.ARDUPLANE:
        arduplane = ArduPlanePitchLoop(settings.arduplane, trim_elevator_norm, DT_S)
        fdm["validation/elevator-override"] = 1.0
    throttle_trim = fdm["fcs/throttle-cmd-norm[0]"]
    fdm.set_state(state0)

    n_frames = int(math.floor((span.end_s - start) / DT_S)) + 1
    frame_t = start + DT_S * np.arange(n_frames)
    pitch_cmd = (flight.pitch_cmd_rad.hold(frame_t) + settings.pitch_offset_deg * RAD).tolist()
    roll_cmd = flight.roll_cmd_rad.hold(frame_t).tolist()
    speed_cmd = flight.airspeed_cmd_mps.hold(frame_t).tolist()
    if settings.throttle is ThrottleSource.LOGGED:
        throttle_ff = (np.clip(flight.throttle.hold(frame_t), 0.0, 1.0) ** settings.esc_exponent).tolist()
    else:
        throttle_ff = [throttle_trim] * n_frames
    pm = fdm.fdm.get_property_manager()
    set_pitch = pm.get_node("ap/pitch-sp-rad").set_double_value
    set_roll = pm.get_node("ap/roll-sp-rad").set_double_value
    set_thr = pm.get_node("ap/throttle-sp-norm").set_double_value
    getters = fdm.state_getters
    g_pitch, g_roll = getters[FIELD_INDEX["pitch_rad"]], getters[FIELD_INDEX["roll_rad"]]
    g_cas = getters[FIELD_INDEX["airspeed_mps"]]
    g_q = getters[FIELD_INDEX["q_radps"]]
    set_elevator = pm.get_node("validation/elevator-cmd-norm").set_double_value
    cas_scale = float(STATE_SCALE[FIELD_INDEX["airspeed_mps"]])
    pitch = np.empty(n_frames)
    roll = np.empty(n_frames)
    trace_every = max(1, int(round(1.0 / (TRACE_HZ * DT_S))))
    trace_rows = []
    kp, ki = settings.speed_p_per_mps, settings.speed_i_per_m
    integral = 0.0
    run = fdm.run
    diverged = ""
    report_every = int(round(1.0 / DT_S))
    wind_every = int(round(WIND_UPDATE_S / DT_S)) if settings.wind is WindModel.LOGGED else 0
    for k in range(n_frames):
        if wind_every and k and k % wind_every == 0:
            fdm.set_wind_ned(tuple(float(np.interp(frame_t[k], w.time_s, w.values[:, j])) for j in range(3)))
        if k:
            set_pitch(pitch_cmd[k])
            set_roll(roll_cmd[k])
            if not glide:
                err = speed_cmd[k] - g_cas() * cas_scale
                integral = min(max(integral + err * DT_S, -0.4 / max(ki, 1e-9)), 0.4 / max(ki, 1e-9))
                set_thr(min(max(throttle_ff[k] + kp * err + ki * integral, 0.0), 1.0))
            if arduplane is not None:
                set_elevator(arduplane.step(pitch_cmd[k], g_pitch(), g_roll(), g_q(), g_cas() * cas_scale))
            run()
        else:
            set_pitch(pitch_cmd[0])
            set_roll(roll_cmd[0])
            set_thr(throttle_ff[0] if not glide else 0.0)
            if arduplane is not None:
                set_elevator(trim_elevator_norm)
        pitch[k] = g_pitch()
        roll[k] = g_roll()
        if k % trace_every == 0:
            row = np.array(fdm.read_raw()) * STATE_SCALE
            trace_rows.append((frame_t[k], row))
            if not np.isfinite(row).all():
                diverged = f"the flight dynamics diverged (non-finite state) at t = {frame_t[k]:.2f} s"
                break
            if row[FIELD_INDEX["alt_agl_m"]] < 0.0 or row[FIELD_INDEX["on_ground"]] > 0.5:
                diverged = f"the simulated aircraft reached the ground at t = {frame_t[k]:.2f} s"
                break
        if progress is not None and k and k % report_every == 0:
            progress(report_every * DT_S)
    done = k + 1
    if progress is not None:
        progress((done - 1) % report_every * DT_S)
    frame_t, pitch, roll = frame_t[:done], pitch[:done], roll[:done]

    # the start sample is the initial state, not a result
    compared = inside & (stamps > start) & (stamps <= frame_t[-1])
    cmp_t = stamps[compared]
    meas_p = np.degrees(flight.pitch_rad[compared])
    meas_r = np.degrees(flight.roll_rad[compared])
    sim_p = np.degrees(np.interp(cmp_t, frame_t, pitch))
    sim_r = np.degrees(np.interp(cmp_t, frame_t, np.unwrap(roll)))
    if not diverged and cmp_t.size:
        worst_p = float(np.max(np.abs(sim_p - meas_p)))
        worst_r = float(np.max(np.abs(_wrap_deg(sim_r - meas_r))))
        if max(worst_p, worst_r) > DIVERGED_ERROR_DEG:
            diverged = (
                f"the simulated attitude left the measured one by more than {DIVERGED_ERROR_DEG:.0f}° "
                f"(pitch {worst_p:.1f}°, roll {worst_r:.1f}°)"
            )
    trace_t = np.array([t for t, _ in trace_rows])
    rows = np.array([r for _, r in trace_rows])
    trace = {
        "pitch_deg": np.degrees(rows[:, FIELD_INDEX["pitch_rad"]]),
        "roll_deg": np.degrees(rows[:, FIELD_INDEX["roll_rad"]]),
        "airspeed_mps": rows[:, FIELD_INDEX["airspeed_mps"]],
        "alt_amsl_m": rows[:, FIELD_INDEX["alt_amsl_m"]],
        "climb_mps": -rows[:, FIELD_INDEX["vel_d_mps"]],
        "throttle": rows[:, FIELD_INDEX["ctrl3"]],
        "elevator": rows[:, FIELD_INDEX["ctrl1"]],
        "vel_n_mps": rows[:, FIELD_INDEX["vel_n_mps"]],
        "vel_e_mps": rows[:, FIELD_INDEX["vel_e_mps"]],
    }
    glide_stats: dict[str, float] = {}
    if glide and trace_t.size > 1:
        hud_t = flight.climb_mps.time_s
        sel = (hud_t >= start) & (hud_t <= trace_t[-1])
        glide_stats = {
            "sim_sink_mps": float(-np.mean(np.interp(hud_t[sel], trace_t, trace["climb_mps"]))),
            "log_sink_mps": float(-np.mean(flight.climb_mps.values[sel])),
            "sim_alt_loss_m": float(trace["alt_amsl_m"][0] - trace["alt_amsl_m"][-1]),
            "log_alt_loss_m": float(flight.alt_amsl_m.interp(trace_t[0]) - flight.alt_amsl_m.interp(trace_t[-1])),
            "duration_s": float(trace_t[-1] - trace_t[0]),
        }
    enough = cmp_t.size >= 2
    return AlfaReplay(
        segment=segment,
        span=span,
        start_s=start,
        trace_time_s=trace_t,
        trace=trace,
        compare_time_s=cmp_t,
        measured_pitch_deg=meas_p,
        simulated_pitch_deg=sim_p,
        measured_roll_deg=meas_r,
        simulated_roll_deg=sim_r,
        pitch_error=ErrorStats.of(sim_p - meas_p) if enough else None,
        roll_error=ErrorStats.of(_wrap_deg(sim_r - meas_r)) if enough else None,
        diverged=diverged,
        glide=glide_stats,
    )


def _wrap_deg(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def _build(flight: AlfaFlight, state0: FlightState, airframe: tuple[tuple[str, float], ...]) -> JSBSimFDM:
    """The T-28 (with the replay's coefficients) trimmed in still air at the initial airspeed and height (for its
    trim throttle and elevator)."""
    fdm = JSBSimFDM(resolve_model(MODEL, DEFAULT_AIRCRAFT_DIR), DT_S)
    for name, value in airframe:
        fdm[AIRFRAME_PROPERTIES[name]] = value
    airspeed = float(np.hypot(*np.subtract(state0.vel_ned_mps[:2], state0.wind_ned_mps[:2])))
    env = Environment(terrain_elevation_m=flight.home_alt_amsl_m)
    fdm.initialize(
        InitialState(
            state0.lat_deg,
            state0.lon_deg,
            state0.alt_amsl_m - flight.home_alt_amsl_m,
            math.degrees(state0.yaw_rad),
            airspeed,
        ),
        env,
        seed=0,
        trim=True,
    )
    return fdm


def _write_loops(fdm: JSBSimFDM, settings: ReplaySettings, armed: bool) -> None:
    """Engage imfly_fw's inner loops with the settings' gains (what FixedWingGroup writes in a scenario)."""
    for prop, name, scale in INNER_LOOP_GAINS:
        value = settings.airspeed_trim_mps if name == "FW_AIRSPD_TRIM" else settings.param(name)
        fdm[prop] = value * scale
    fdm["ap/fw/i-trigger"] = 0.0
    fdm["ap/armed"] = 1.0 if armed else 0.0
    fdm["ap/enable"] = 1.0
