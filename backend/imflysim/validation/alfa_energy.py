"""The ALFA flight's energy balance from the log: the T-28's drag polar and its propeller's thrust.

The fifth round's question (docs/validation.md): the replay flies the wrong speed (its energy height drifts), and at
the same lift a wrong speed is a wrong angle of attack and so a wrong pitch. This module identifies the drag and
the thrust **from the logged quantities, not from the pitch**, on the tuning half only. Along the flight path, for
the aircraft relative to the air mass,

    thrust − drag = m (dV/dt + g sin γ)   ⇔   d/dt (h + V²/2g) = (T − D) V / (m g),

with V the true airspeed (the measured calibrated airspeed × √(ρ0/ρ)), h the logged altitude, γ the climb angle.
Integrated along the span (no derivative of a noisy signal is taken), the logged energy height's change from the
span's start is, at every instant t, a linear function of three unknowns:

    m g (E(t) − E(t0)) = a ∫ T_model(throttle, V) V dt − CD0 ∫ q S V dt − k ∫ q S CL² V dt   (from t0 to t),

- ``T_model``: the model's propeller (``Engines/carbonz_t28_prop.xml``'s C_T(J), C_P(J), its diameter) in steady
  state at the motor's shaft power = ``throttle^n`` × the motor file's maximum (the ESC law of
  :attr:`~imflysim.validation.alfa_replay.ReplaySettings.esc_exponent`), the logged ``vfr_hud`` throttle held;
  ``a`` scales it (the propeller fit and the motor's power are estimates: docs/validation.md);
- ``CD0 + k CL²``: the drag polar; ``CL = m g cos γ / (q S cos φ)`` (the lift of a coordinated turn at the logged
  bank φ), q = ½ ρ0 V_cas².

:func:`fit_energy` solves that by least squares; :func:`model_polar` reads the model's own CD0 and k from its CD and
CL tables, :func:`model_mass_and_wing` its mass and wing area. Nothing here reads the pitch or the held-out half
(``python -m imflysim.validation.alfa_energy`` prints the fit).
"""

from __future__ import annotations

import enum
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imflysim.frames import STANDARD_GRAVITY_MPS2
from imflysim.physics.models import DEFAULT_AIRCRAFT_DIR, resolve_model
from imflysim.validation.alfa import AlfaFlight, Series
from imflysim.validation.alfa_replay import MODEL

GRAVITY_MPS2 = STANDARD_GRAVITY_MPS2
RHO0_KGPM3 = 1.225
"""ISA sea-level density (the calibrated airspeed's reference)."""
IN_TO_M = 0.0254
GRID_DT_S = 0.1
"""The common time grid the logged signals are interpolated onto."""
POLAR_FIT_ALPHA_RAD = (-0.10, 0.17)
"""The α range where the model's CL is linear and its CD a parabola in CL (below its CLmax at 11.2°)."""


def _model_dir() -> Path:
    return resolve_model(MODEL, DEFAULT_AIRCRAFT_DIR).aircraft_path / MODEL


def _table(root: ET.Element, function_name: str) -> np.ndarray:
    for fn in root.iter("function"):
        if fn.get("name") == function_name:
            data = fn.find(".//tableData")
            if data is not None and data.text:
                return np.array([float(x) for x in data.text.split()]).reshape(-1, 2)
    raise ValueError(f"{MODEL}.xml has no table in function {function_name!r}")


def _model_root() -> ET.Element:
    return ET.parse(_model_dir() / f"{MODEL}.xml").getroot()


def model_polar() -> tuple[float, float]:
    """The model file's (CD0, k) of CD = CD0 + k·CL²: least squares over its CL and CD tables' rows in the linear
    range (:data:`POLAR_FIT_ALPHA_RAD`), CL interpolated at the CD table's angles."""
    root = _model_root()
    lift = _table(root, "aero/force/Lift_alpha")
    drag = _table(root, "aero/force/Drag_alpha")
    alpha = drag[:, 0]
    inside = (alpha >= POLAR_FIT_ALPHA_RAD[0]) & (alpha <= POLAR_FIT_ALPHA_RAD[1])
    cl = np.interp(alpha[inside], lift[:, 0], lift[:, 1])
    design = np.stack([np.ones(cl.size), cl**2], axis=1)
    (cd0, k), *_ = np.linalg.lstsq(design, drag[inside, 1], rcond=None)
    return float(cd0), float(k)


def model_mass_and_wing() -> tuple[float, float]:
    """The model file's mass (kg) and wing area (m²)."""
    root = _model_root()
    mass = root.find("mass_balance/emptywt")
    area = root.find("metrics/wingarea")
    if mass is None or area is None or mass.get("unit") != "KG" or area.get("unit") != "M2":
        raise ValueError(f"{MODEL}.xml: emptywt (KG) or wingarea (M2) not found")
    return float(mass.text or "nan"), float(area.text or "nan")


@dataclass(frozen=True, eq=False)
class Propeller:
    """The model's fixed-pitch propeller and motor: C_T(J), C_P(J) tables, diameter, the motor's maximum power."""

    diameter_m: float
    advance_ratio: np.ndarray
    thrust_coefficient: np.ndarray
    power_coefficient: np.ndarray
    max_power_w: float

    @classmethod
    def from_model(cls) -> Propeller:
        engines = _model_dir() / "Engines"
        prop = ET.parse(engines / f"{MODEL}_prop.xml").getroot()
        motor = ET.parse(engines / f"{MODEL}_motor.xml").getroot()

        def table(name: str) -> np.ndarray:
            for t in prop.iter("table"):
                if t.get("name") == name:
                    data = t.find("tableData")
                    if data is not None and data.text:
                        return np.array([float(x) for x in data.text.split()]).reshape(-1, 2)
            raise ValueError(f"{MODEL}_prop.xml has no table {name}")

        diameter = prop.find("diameter")
        power = motor.find("power")
        if diameter is None or diameter.get("unit") != "IN" or power is None or power.get("unit") != "WATTS":
            raise ValueError(f"{MODEL}_prop.xml diameter (IN) or {MODEL}_motor.xml power (WATTS) not found")
        ct, cp = table("C_THRUST"), table("C_POWER")
        return cls(
            diameter_m=float(diameter.text or "nan") * IN_TO_M,
            advance_ratio=ct[:, 0],
            thrust_coefficient=ct[:, 1],
            power_coefficient=np.interp(ct[:, 0], cp[:, 0], cp[:, 1]),
            max_power_w=float(power.text or "nan"),
        )

    def steady_thrust_n(self, power_w, airspeed_mps, rho_kgpm3) -> np.ndarray:
        """Thrust (N) where the propeller absorbs the shaft power: C_P(J)·ρ·n³·D⁵ = P, J = V/(nD), T = C_T(J)·ρ·n²·D⁴.

        Solved by bisection in the advance ratio (the power the propeller absorbs at a fixed airspeed falls as J
        rises in the tables' range); zero power gives the windmilling propeller's zero-torque point (C_P = 0)."""
        power = np.maximum(np.asarray(power_w, dtype=float), 0.0)
        v = np.maximum(np.asarray(airspeed_mps, dtype=float), 0.1)
        rho = np.asarray(rho_kgpm3, dtype=float)
        d = self.diameter_m
        j_tab, ct_tab, cp_tab = self.advance_ratio, self.thrust_coefficient, self.power_coefficient
        # P(J) = C_P(J) ρ (V/(J D))³ D⁵ is decreasing in J where C_P > 0: bisect J in (a small J, the zero-power J)
        lo = np.full(np.broadcast(power, v, rho).shape, 1e-3)
        hi = np.full_like(lo, _zero_crossing(j_tab, cp_tab))

        def absorbed(j):
            return np.interp(j, j_tab, cp_tab) * rho * (v / (j * d)) ** 3 * d**5

        for _ in range(60):
            mid = 0.5 * (lo + hi)
            too_much = absorbed(mid) > power
            lo = np.where(too_much, mid, lo)
            hi = np.where(too_much, hi, mid)
        j = 0.5 * (lo + hi)
        n = v / (j * d)
        return np.interp(j, j_tab, ct_tab) * rho * n**2 * d**4


def _zero_crossing(x: np.ndarray, y: np.ndarray) -> float:
    k = int(np.nonzero((y[:-1] > 0) & (y[1:] <= 0))[0][0])
    return float(x[k] + (x[k + 1] - x[k]) * y[k] / (y[k] - y[k + 1]))


def isa_density_kgpm3(alt_amsl_m) -> np.ndarray:
    """ISA troposphere density at an altitude (m AMSL)."""
    return RHO0_KGPM3 * (1.0 - 2.25577e-5 * np.asarray(alt_amsl_m, dtype=float)) ** 4.2559


def _changed_until(s: Series, end_s: float) -> Series:
    """The samples up to ``end_s`` where a held signal changed (the first kept): its real updates, for
    interpolation (nothing logged after ``end_s`` is read)."""
    keep = np.concatenate([[True], np.diff(s.values) != 0]) & (s.time_s <= end_s)
    return Series(s.time_s[keep], s.values[keep])


@dataclass(frozen=True, eq=False)
class EnergyLog:
    """The logged quantities of the energy balance on a uniform grid (:data:`GRID_DT_S`)."""

    time_s: np.ndarray
    cas_mps: np.ndarray
    tas_mps: np.ndarray
    rho_kgpm3: np.ndarray
    alt_amsl_m: np.ndarray
    climb_angle_rad: np.ndarray
    """γ = asin(climb / V_tas), the climb from the logged altitude's slope."""
    roll_rad: np.ndarray
    throttle: np.ndarray
    """The logged throttle, held between messages (as the replay holds it)."""

    @property
    def energy_height_m(self) -> np.ndarray:
        return self.alt_amsl_m + self.tas_mps**2 / (2 * GRAVITY_MPS2)

    def qbar_pa(self) -> np.ndarray:
        return 0.5 * RHO0_KGPM3 * self.cas_mps**2


def energy_log(flight: AlfaFlight, start_s: float, end_s: float) -> EnergyLog:
    """The log's energy-balance quantities on a grid from ``start_s`` to ``end_s`` (read from what was logged up
    to ``end_s``, held beyond the last sample)."""
    t = np.arange(start_s, end_s + 1e-9, GRID_DT_S)
    cas = _changed_until(flight.airspeed_mps, end_s).interp(t)
    alt = _changed_until(flight.alt_amsl_m, end_s).interp(t)
    rho = isa_density_kgpm3(alt)
    tas = cas * np.sqrt(RHO0_KGPM3 / rho)
    climb = np.gradient(alt, t)
    until = flight.attitude_time_s <= end_s
    return EnergyLog(
        time_s=t,
        cas_mps=cas,
        tas_mps=tas,
        rho_kgpm3=rho,
        alt_amsl_m=alt,
        climb_angle_rad=np.arcsin(np.clip(climb / np.maximum(tas, 1.0), -1.0, 1.0)),
        roll_rad=np.interp(t, flight.attitude_time_s[until], flight.roll_rad[until]),
        throttle=np.clip(flight.throttle.hold(t), 0.0, 1.0),
    )


class EnergyParameter(str, enum.Enum):
    THRUST_SCALE = "thrust_scale"
    """a: the thrust / the model's propeller's thrust at the same shaft power and airspeed."""
    CD0 = "cd0"
    INDUCED_K = "induced_k"
    """k of CD = CD0 + k CL² (1/(π e A))."""


@dataclass(frozen=True)
class EnergyFit:
    """The energy balance fitted over one span: the free parameters by least squares, the others the model's."""

    free: tuple[EnergyParameter, ...]
    thrust_scale: float
    cd0: float
    induced_k: float
    model_cd0: float
    model_induced_k: float
    esc_exponent: float
    residual_rms_m: float
    """RMS of the logged energy height the fitted balance leaves (m)."""
    model_residual_rms_m: float
    """The same with the model's own polar and propeller (a = 1)."""
    model_drift_m: float
    """The model's predicted − the logged energy height, its mean over the span's last :data:`DRIFT_ENDS_S` minus
    its mean over the first (m)."""
    fitted_drift_m: float
    mean_cl: float
    mean_cas_mps: float
    mean_throttle: float
    mean_thrust_n: float
    """The fitted thrust's mean (N)."""
    mean_drag_n: float
    """The fitted drag's mean (N)."""

    def airframe(self) -> dict[str, float]:
        """The replay's coefficients (:data:`~imflysim.validation.alfa_replay.AIRFRAME_PROPERTIES`) of this fit."""
        return {
            "THRUST_SCALE": self.thrust_scale,
            "CD0_DELTA": self.cd0 - self.model_cd0,
            "CDI_DELTA": self.induced_k - self.model_induced_k,
        }


DRIFT_ENDS_S = 5.0


def _drift(difference: np.ndarray, t: np.ndarray) -> float:
    first, last = t <= t[0] + DRIFT_ENDS_S, t >= t[-1] - DRIFT_ENDS_S
    return float(difference[last].mean() - difference[first].mean())


def fit_energy(
    flight: AlfaFlight,
    start_s: float,
    end_s: float,
    esc_exponent: float,
    free: tuple[EnergyParameter, ...] = (EnergyParameter.THRUST_SCALE,),
) -> EnergyFit:
    """Least squares of the energy balance's integral over [start_s, end_s]: the logged energy height's change
    from ``start_s`` against ∫ (a T_model − q S (CD0 + k CL²)) V dt / (m g) at every grid point (plus a constant,
    the start sample's own error), for the ``free`` parameters; the others keep the model's values."""
    if not free or len(set(free)) != len(free):
        raise ValueError(f"free must name each of a, CD0, k at most once, and one at least: {free}")
    mass, wing = model_mass_and_wing()
    propeller = Propeller.from_model()
    model_cd0, model_k = model_polar()
    log = energy_log(flight, start_s, end_s)
    q = log.qbar_pa()
    weight = mass * GRAVITY_MPS2
    cl = weight * np.cos(log.climb_angle_rad) / (q * wing * np.cos(log.roll_rad))
    v = log.tas_mps
    thrust = propeller.steady_thrust_n(log.throttle**esc_exponent * propeller.max_power_w, v, log.rho_kgpm3)
    t = log.time_s

    def cumulative(rate: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])

    columns = {
        EnergyParameter.THRUST_SCALE: cumulative(thrust * v / weight),
        EnergyParameter.CD0: -cumulative(q * wing * v / weight),
        EnergyParameter.INDUCED_K: -cumulative(q * wing * cl**2 * v / weight),
    }
    values = {EnergyParameter.THRUST_SCALE: 1.0, EnergyParameter.CD0: model_cd0, EnergyParameter.INDUCED_K: model_k}
    energy = log.energy_height_m - log.energy_height_m[0]
    model_path = sum(values[p] * columns[p] for p in EnergyParameter)
    target = energy - sum(values[p] * columns[p] for p in EnergyParameter if p not in free)
    design = np.stack([columns[p] for p in free] + [np.ones(t.size)], axis=1)
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    values |= dict(zip(free, coef[:-1].tolist()))
    fitted_path = sum(values[p] * columns[p] for p in EnergyParameter)
    offset = float(coef[-1])
    drag = q * wing * (values[EnergyParameter.CD0] + values[EnergyParameter.INDUCED_K] * cl**2)
    return EnergyFit(
        free=tuple(free),
        thrust_scale=values[EnergyParameter.THRUST_SCALE],
        cd0=values[EnergyParameter.CD0],
        induced_k=values[EnergyParameter.INDUCED_K],
        model_cd0=model_cd0,
        model_induced_k=model_k,
        esc_exponent=esc_exponent,
        residual_rms_m=float(np.sqrt(np.mean((energy - fitted_path - offset) ** 2))),
        model_residual_rms_m=float(np.sqrt(np.mean((energy - model_path - np.mean(energy - model_path)) ** 2))),
        model_drift_m=_drift(model_path - energy, t),
        fitted_drift_m=_drift(fitted_path - energy, t),
        mean_cl=float(cl.mean()),
        mean_cas_mps=float(log.cas_mps.mean()),
        mean_throttle=float(log.throttle.mean()),
        mean_thrust_n=float(values[EnergyParameter.THRUST_SCALE] * thrust.mean()),
        mean_drag_n=float(drag.mean()),
    )


def lines(fit: EnergyFit) -> list[str]:
    names = ", ".join(p.value for p in fit.free)
    return [
        f"free: {names}; ESC exponent {fit.esc_exponent:.3f}; mean CAS {fit.mean_cas_mps:.2f} m/s, mean CL "
        f"{fit.mean_cl:.3f}, mean throttle {fit.mean_throttle:.3f}",
        f"thrust scale a = {fit.thrust_scale:.3f} (the model's propeller: 1); CD0 = {fit.cd0:.4f} (the model's "
        f"{fit.model_cd0:.4f}); k = {fit.induced_k:.4f} (the model's {fit.model_induced_k:.4f}); mean thrust "
        f"{fit.mean_thrust_n:.2f} N, mean drag {fit.mean_drag_n:.2f} N",
        f"energy height: RMS left {fit.residual_rms_m:.2f} m (the model's {fit.model_residual_rms_m:.2f} m); "
        f"drift over the span {fit.fitted_drift_m:+.1f} m (the model's {fit.model_drift_m:+.1f} m)",
    ]


FIT_VARIANTS: tuple[tuple[EnergyParameter, ...], ...] = (
    (EnergyParameter.THRUST_SCALE,),
    (EnergyParameter.CD0,),
    (EnergyParameter.THRUST_SCALE, EnergyParameter.CD0),
    (EnergyParameter.THRUST_SCALE, EnergyParameter.CD0, EnergyParameter.INDUCED_K),
)
"""The fits :func:`main` prints (each over the tuning half and over each of its halves: a fit the data carries is
the same in both)."""


def main() -> int:
    from imflysim.validation import alfa_replay
    from imflysim.validation.alfa import load_alfa
    from imflysim.validation.tool import ALFA_DIR

    flight = load_alfa(ALFA_DIR)
    half = alfa_replay.segment_span(flight, alfa_replay.AlfaSegment.TUNE)
    mass, wing = model_mass_and_wing()
    cd0, k = model_polar()
    print(f"model: mass {mass:.2f} kg, wing {wing:.3f} m² ({mass / wing:.2f} kg/m²); polar CD0 {cd0:.4f}, k {k:.4f}")
    n = alfa_replay.TUNED.esc_exponent
    middle = 0.5 * (half.start_s + half.end_s)
    for free in FIT_VARIANTS:
        fit = fit_energy(flight, half.start_s, half.end_s, n, free)
        print(f"tuning half ({half.start_s:.2f}–{half.end_s:.2f} s):")
        for line in lines(fit):
            print("  " + line)
        parts = [fit_energy(flight, a, b, n, free) for a, b in ((half.start_s, middle), (middle, half.end_s))]
        print(
            "  its two halves: "
            + " | ".join(f"a {p.thrust_scale:.3f}, CD0 {p.cd0:.4f}, k {p.induced_k:.4f}" for p in parts)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
