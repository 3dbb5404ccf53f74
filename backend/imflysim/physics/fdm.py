"""The JSBSim adapter: one ``FGFDMExec`` with SI state out and cached property nodes.

Everything JSBSim-specific (feet, knots, property names, load paths, trimming) is
here. The hot path is :attr:`JSBSimFDM.run` (the bare ``FGFDMExec.run``) and
:meth:`JSBSimFDM.read_raw`, which reads :data:`STATE_FIELDS` through cached property
nodes; callers scale the raw values with :data:`STATE_SCALE` in bulk.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import jsbsim
import numpy as np

from imflysim.errors import ModelError
from imflysim.frames import FT_TO_M, KT_TO_MPS, M_TO_FT
from imflysim.physics.environment import Environment
from imflysim.physics.models import ModelSpec

# (field, JSBSim property, scale to SI). The order is the state row layout.
_STATE_PROPERTIES: tuple[tuple[str, str | None, float], ...] = (
    ("lat_deg", "position/lat-geod-deg", 1.0),
    ("lon_deg", "position/long-gc-deg", 1.0),
    ("alt_amsl_m", "position/h-sl-ft", FT_TO_M),
    ("alt_agl_m", "position/h-agl-ft", FT_TO_M),
    ("vel_n_mps", "velocities/v-north-fps", FT_TO_M),
    ("vel_e_mps", "velocities/v-east-fps", FT_TO_M),
    ("vel_d_mps", "velocities/v-down-fps", FT_TO_M),
    ("roll_rad", "attitude/phi-rad", 1.0),
    ("pitch_rad", "attitude/theta-rad", 1.0),
    ("yaw_rad", "attitude/psi-rad", 1.0),
    ("p_radps", "velocities/p-rad_sec", 1.0),
    ("q_radps", "velocities/q-rad_sec", 1.0),
    ("r_radps", "velocities/r-rad_sec", 1.0),
    ("airspeed_mps", "velocities/vc-kts", KT_TO_MPS),
    ("tas_mps", "velocities/vt-fps", FT_TO_M),
    ("groundspeed_mps", "velocities/vg-fps", FT_TO_M),
    ("on_ground", "gear/wow", 1.0),
    ("ctrl0", None, 1.0),
    ("ctrl1", None, 1.0),
    ("ctrl2", None, 1.0),
    ("ctrl3", None, 1.0),
)
STATE_FIELDS: tuple[str, ...] = tuple(f for f, _, _ in _STATE_PROPERTIES)

_LBF_PER_SLUG_TO_MPS2 = FT_TO_M  # lbf / slug = ft/s²
PSF_TO_PA = 47.880259
RANKINE_TO_K = 5.0 / 9.0
SLUG_FT3_TO_KGPM3 = 515.3788
# What an IMU feels, read every physics frame (sensors.truth.JSBSIM_PROPERTIES): the total
# non-gravitational force (lbf; ÷ mass = specific force, ft/s²) and the inertial body rates.
_IMU_PROPERTIES: tuple[tuple[str, str], ...] = (
    ("fx", "forces/fbx-total-lbs"),
    ("fy", "forces/fby-total-lbs"),
    ("fz", "forces/fbz-total-lbs"),
    ("p", "velocities/pi-rad_sec"),
    ("q", "velocities/qi-rad_sec"),
    ("r", "velocities/ri-rad_sec"),
)
IMU_WIDTH = len(_IMU_PROPERTIES)
# Air data and mass, read once per snapshot: (field, property, scale to SI).
_AIR_PROPERTIES: tuple[tuple[str, str, float], ...] = (
    ("static_pressure_pa", "atmosphere/P-psf", PSF_TO_PA),
    ("temperature_k", "atmosphere/T-R", RANKINE_TO_K),
    ("air_density_kgpm3", "atmosphere/rho-slugs_ft3", SLUG_FT3_TO_KGPM3),
    ("mass_slugs", "inertia/mass-slugs", 1.0),
)
AIR_FIELDS: tuple[str, ...] = tuple(f for f, _, _ in _AIR_PROPERTIES)
AIR_SCALE = np.array([s for _, _, s in _AIR_PROPERTIES])


def imu_si(raw: np.ndarray, mass_slugs: np.ndarray) -> np.ndarray:
    """IMU truth rows ``(..., n, 6)`` read by :attr:`JSBSimFDM.imu_getters` → specific force (m/s², body
    FRD) and inertial body rates (rad/s); ``mass_slugs`` is the ``(n,)`` mass column of the air-data row."""
    out = np.array(raw, dtype=float)
    out[..., 0:3] *= (_LBF_PER_SLUG_TO_MPS2 / mass_slugs)[:, None]
    return out


STATE_SCALE = np.array([s for _, _, s in _STATE_PROPERTIES])
N_CONTROLS = 4
FIELD_INDEX = {name: i for i, name in enumerate(STATE_FIELDS)}

_quiet_lock = threading.Lock()


@contextlib.contextmanager
def _quiet_native_output():
    """Silence JSBSim's C++ banner and warnings (it writes to fds 1 and 2)."""
    with _quiet_lock:
        saved = [os.dup(1), os.dup(2)]
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in (*saved, devnull):
                os.close(fd)


jsbsim.FGJSBBase().debug_lvl = 0


@dataclass(frozen=True)
class InitialState:
    """Initial condition of one node, SI units (plain data)."""

    lat_deg: float
    lon_deg: float
    alt_agl_m: float
    heading_deg: float = 0.0
    airspeed_mps: float = 0.0
    """True airspeed along the body x axis at start (0 for a hovering multicopter)."""


@dataclass(frozen=True)
class FlightState:
    """A full rigid-body state to start from (a logged state, for replays), SI units.

    Attitude is 3-2-1 Euler of body FRD in NED; ``vel_ned_mps`` is the velocity over the
    ground; ``wind_ned_mps`` the air mass's velocity (where it blows to).
    """

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    vel_ned_mps: tuple[float, float, float]
    body_rates_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)


class JSBSimFDM:
    """One JSBSim flight dynamics model.

    Build it, then :meth:`initialize`; step with :attr:`run` (the bare bound
    ``FGFDMExec.run``); read state with :meth:`read_raw`.
    """

    def __init__(self, spec: ModelSpec, dt_s: float):
        self.spec = spec
        self.dt_s = dt_s
        try:
            with _quiet_native_output():
                fdm = jsbsim.FGFDMExec(None)
                fdm.set_debug_level(0)
                fdm.disable_output()
                ok = fdm.load_model_with_paths(
                    spec.name, str(spec.aircraft_path), str(spec.engine_path), str(spec.systems_path)
                )
        except Exception as exc:  # JSBSim raises plain RuntimeError/BaseError subclasses
            raise ModelError(f"JSBSim cannot load model {spec.name!r}: {exc}") from exc
        if not ok:
            raise ModelError(f"JSBSim cannot load model {spec.name!r} from {spec.aircraft_path}")
        fdm.disable_output()
        fdm.set_dt(dt_s)
        self.fdm = fdm
        pm = fdm.get_property_manager()
        self._pm = pm
        self.run = fdm.run
        control_props = list(spec.positions.values())[:N_CONTROLS]
        getters = []
        for name, prop, _ in _STATE_PROPERTIES:
            if prop is None:
                k = int(name[-1])
                prop = control_props[k] if k < len(control_props) else None
            if prop is None or not pm.hasNode(prop):
                getters.append(_zero)
            else:
                getters.append(pm.get_node(prop).get_double_value)
        self.state_getters = tuple(getters)
        """Bound getters of the state row, in :data:`STATE_FIELDS` order (JSBSim units)."""
        self.imu_getters = tuple(pm.get_node(prop, True).get_double_value for _, prop in _IMU_PROPERTIES)
        """Bound getters of the IMU truth (force lbf, inertial rates rad/s): read every frame when sensors fly."""
        self.air_getters = tuple(pm.get_node(prop, True).get_double_value for _, prop, _ in _AIR_PROPERTIES)
        """Bound getters of :data:`AIR_FIELDS` (JSBSim units; scale with :data:`AIR_SCALE`)."""
        self._actuator_setters = []
        for act in spec.actuators:
            node = pm.get_node(act.property, True) if not pm.hasNode(act.property) else pm.get_node(act.property)
            self._actuator_setters.append(node.set_double_value)
        self._actuator_limits = [(a.min, a.max) for a in spec.actuators]

    def initialize(self, initial: InitialState, environment: Environment, seed: int, trim: bool = True) -> bool:
        """Set initial conditions and environment, run ``run_ic``; optionally trim.

        Returns whether the trim succeeded (True when no trim was asked).
        """
        fdm = self.fdm
        environment.apply(fdm, seed)
        fdm["ic/lat-geod-deg"] = initial.lat_deg
        fdm["ic/long-gc-deg"] = initial.lon_deg
        fdm["ic/h-agl-ft"] = max(initial.alt_agl_m, 0.0) * M_TO_FT
        fdm["ic/psi-true-deg"] = initial.heading_deg
        airborne = initial.alt_agl_m > 0.5
        if self.spec.type == "fixed_wing":
            fdm["ic/vt-kts"] = initial.airspeed_mps / KT_TO_MPS
            if airborne:
                fdm["propulsion/set-running"] = -1  # all engines running
                if self._pm.hasNode("fcs/mixture-cmd-norm"):
                    fdm["fcs/mixture-cmd-norm"] = 1.0
        else:
            fdm["ic/vt-kts"] = 0.0
        with _quiet_native_output():
            ok_ic = fdm.run_ic()
        if ok_ic and not airborne and (gear_m := self.gear_height_m()) > max(initial.alt_agl_m, 0.0):
            # on the ground: the CG at the height of the lowest contact point, so the gear touches the ground
            # instead of starting buried in it (buried, the gear springs the vehicle up: at 250 Hz imfly_quad
            # bounced 0.4 m and came down beyond its descent limit)
            fdm["ic/h-agl-ft"] = gear_m * M_TO_FT
            with _quiet_native_output():
                ok_ic = fdm.run_ic()
        if not ok_ic:
            raise ModelError(f"JSBSim rejected the initial conditions of {self.spec.name!r}")
        trimmed = self.trim_flight() if trim and airborne else True
        wind = environment.wind_ned_at(max(initial.alt_agl_m, 0.0), 0.0, environment.gust_phase_s(seed))
        self._enter_wind(tuple(float(w) for w in wind), airborne)
        return trimmed

    def gear_height_m(self) -> float:
        """Height of the CG above the lowest contact point (structural frame, unloaded gear; valid after
        ``run_ic``, which places the CG); 0 without gear."""
        pm = self._pm
        count = int(self.fdm["gear/num-units"]) if pm.hasNode("gear/num-units") else 0
        depths = [
            self.fdm["inertia/cg-z-in"] - self.fdm[f"gear/unit[{k}]/z-position"]
            for k in range(count)
            if pm.hasNode(f"gear/unit[{k}]/z-position")
        ]
        return max(0.0, max(depths, default=0.0)) * 0.0254

    def _enter_wind(self, wind_ned_mps: tuple[float, float, float], airborne: bool) -> None:
        """Put the node in the mean wind without disturbing its (trimmed) air-relative state.

        The trim runs in still air; an airborne vehicle then gets the wind added to its
        ground velocity (attitude kept), so it starts in the same state relative to the air.
        """
        if not any(wind_ned_mps):
            return
        fdm = self.fdm
        wn, we, wd = (w * M_TO_FT for w in wind_ned_mps)
        if airborne:
            attitude = fdm["attitude/phi-rad"], fdm["attitude/theta-rad"], fdm["attitude/psi-rad"]
            fdm["ic/vn-fps"] = fdm["velocities/v-north-fps"] + wn
            fdm["ic/ve-fps"] = fdm["velocities/v-east-fps"] + we
            fdm["ic/vd-fps"] = fdm["velocities/v-down-fps"] + wd
            fdm["ic/phi-rad"], fdm["ic/theta-rad"], fdm["ic/psi-true-rad"] = attitude
            with _quiet_native_output():
                fdm.run_ic()
        self.set_wind_ned(wind_ned_mps)

    def set_state(self, state: FlightState) -> None:
        """Put the vehicle in ``state`` (re-running the initial condition; engines keep their rpm).

        Controls, FCS states and the environment stay as they are; the mean wind becomes
        ``state.wind_ned_mps``.
        """
        fdm = self.fdm
        fdm["ic/lat-geod-deg"] = state.lat_deg
        fdm["ic/long-gc-deg"] = state.lon_deg
        fdm["ic/h-sl-ft"] = state.alt_amsl_m * M_TO_FT
        fdm["ic/phi-rad"] = state.roll_rad
        fdm["ic/theta-rad"] = state.pitch_rad
        fdm["ic/psi-true-rad"] = state.yaw_rad % (2 * np.pi)
        # the wind first (it keeps the airspeed), then the ground velocity (it keeps the wind)
        wn, we, wd = (w * M_TO_FT for w in state.wind_ned_mps)
        fdm["ic/vw-north-fps"], fdm["ic/vw-east-fps"], fdm["ic/vw-down-fps"] = wn, we, wd
        vn, ve, vd = (v * M_TO_FT for v in state.vel_ned_mps)
        fdm["ic/vn-fps"], fdm["ic/ve-fps"], fdm["ic/vd-fps"] = vn, ve, vd
        p, q, r = state.body_rates_radps
        fdm["ic/p-rad_sec"], fdm["ic/q-rad_sec"], fdm["ic/r-rad_sec"] = p, q, r
        with _quiet_native_output():
            ok = fdm.run_ic()
        if not ok:
            raise ModelError(f"JSBSim rejected the state given to {self.spec.name!r}: {state}")
        self.set_wind_ned(state.wind_ned_mps)

    def actuators_at(self, positions: Sequence[float]) -> list[float]:
        """The actuator commands (PX4 order) that hold the control positions ``positions`` (the state row's
        ``ctrl0..3``, in :attr:`ModelSpec.positions` order): an actuator named there takes its position, the
        others keep their present command."""
        names = list(self.spec.positions)[:N_CONTROLS]
        out = []
        for act in self.spec.actuators:
            if act.name in names and names.index(act.name) < len(positions):
                out.append(float(positions[names.index(act.name)]))
            else:
                out.append(self.fdm[act.property] if self._pm.hasNode(act.property) else 0.0)
        return out

    def resume_flight(self, state: FlightState, actuators: Sequence[float], engines_running: bool) -> None:
        """Put the vehicle in ``state`` with its actuators at ``actuators`` (PX4 order) and, with
        ``engines_running``, its engines running at that command: a restarted shard's node takes up its
        flight (``sim/restore.py``). A propeller starts from 0 rpm in JSBSim and its rpm survives ``run_ic``,
        so it is spun up at the command for half a second (in ``state``, then ``state`` again), as the trim
        does; rotors modelled in the FCS start at their command with the initial condition."""
        self.set_actuators(actuators)
        fdm = self.fdm
        if engines_running and self.spec.type == "fixed_wing":  # (as :meth:`initialize` starts them)
            fdm["propulsion/set-running"] = -1
            if self._pm.hasNode("fcs/mixture-cmd-norm"):
                fdm["fcs/mixture-cmd-norm"] = 1.0
            self.set_state(state)
            with _quiet_native_output():
                for _ in range(int(round(0.5 / self.dt_s))):
                    fdm.run()
        self.set_state(state)

    def set_wind_ned(self, wind_ned_mps: tuple[float, float, float]) -> None:
        """Set the mean wind (NED velocity of the air mass, m/s) from now on."""
        wn, we, wd = (w * M_TO_FT for w in wind_ned_mps)
        self.fdm["atmosphere/wind-north-fps"] = wn
        self.fdm["atmosphere/wind-east-fps"] = we
        self.fdm["atmosphere/wind-down-fps"] = wd

    def air_velocity_ned_mps(self) -> tuple[float, float, float]:
        """The vehicle's velocity relative to the air mass, NED m/s (ground velocity − wind, as JSBSim flies it):
        the body-frame aerodynamic velocity rotated by the attitude."""
        fdm = self.fdm
        u, v, w = (fdm[f"velocities/{c}-aero-fps"] * FT_TO_M for c in ("u", "v", "w"))
        phi, theta, psi = fdm["attitude/phi-rad"], fdm["attitude/theta-rad"], fdm["attitude/psi-rad"]
        cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi))
        n = ct * cp * u + (sf * st * cp - cf * sp) * v + (cf * st * cp + sf * sp) * w
        e = ct * sp * u + (sf * st * sp + cf * cp) * v + (cf * st * sp - sf * cp) * w
        d = -st * u + sf * ct * v + cf * ct * w
        return float(n), float(e), float(d)

    def set_terrain_elevation(self, elevation_m: float) -> None:
        """The terrain's altitude AMSL under the vehicle from now on (its ground contact and AGL)."""
        self.fdm["position/terrain-elevation-asl-ft"] = elevation_m * M_TO_FT

    def set_turbulence(self, environment: Environment) -> None:
        """Apply ``environment``'s turbulence from now on (a weather change while running)."""
        environment.apply_turbulence(self.fdm)

    def trim_flight(self) -> bool:
        """Trim for steady flight: JSBSim's full trim for fixed wing, hover for multicopters."""
        if self.spec.type == "multicopter":
            u = self.hover_command()
            if self.spec.stock:  # stock models take a collective through their own FCS
                self.set_actuators([u, 0.0, 0.0, 0.0])
            else:
                self.set_actuators([u] * len(self._actuator_setters))
            # Re-run the initial condition so the FCS sees the command from frame 0.
            with _quiet_native_output():
                self.fdm.run_ic()
            return True
        fdm = self.fdm
        with _quiet_native_output():
            # JSBSim's trim cannot find a propeller's steady state from 0 rpm: spin the
            # propeller up for half a second, then restore the initial condition (the
            # rpm survives run_ic) and trim.
            if self._pm.hasNode("fcs/throttle-cmd-norm[0]"):
                fdm["fcs/throttle-cmd-norm[0]"] = 0.5
                for _ in range(int(round(0.5 / self.dt_s))):
                    fdm.run()
                fdm.run_ic()
            try:
                fdm["simulation/do_simple_trim"] = 1
                return True
            except Exception:  # JSBSim's TrimFailureError: keep the untrimmed state
                return False

    def hover_command(self) -> float:
        """Collective motor command that balances weight at the current air density.

        Our rotor model's thrust is linear in ρ·u (F = C_T ρ ω² D⁴ u), so the sea-level
        hover command from the model description scales with ρ₀/ρ.
        """
        base = self.spec.hover_throttle if self.spec.hover_throttle is not None else 0.5
        rho_ratio = self.fdm["atmosphere/rho-slugs_ft3"] / 0.0023769
        return min(1.0, base / max(rho_ratio, 1e-3))

    def set_actuators(self, values) -> None:
        """Command the actuators in PX4 output order (clipped to each channel's range)."""
        for setter, (lo, hi), v in zip(self._actuator_setters, self._actuator_limits, values):
            setter(lo if v < lo else hi if v > hi else float(v))

    def read_raw(self) -> list[float]:
        """The state row in JSBSim units (multiply by :data:`STATE_SCALE` for SI)."""
        return [g() for g in self.state_getters]

    def __getitem__(self, prop: str) -> float:
        return self.fdm[prop]

    def __setitem__(self, prop: str, value: float) -> None:
        self.fdm[prop] = value


def _zero() -> float:
    return 0.0
