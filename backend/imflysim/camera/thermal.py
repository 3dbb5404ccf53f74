"""What the infrared camera sees: temperatures of every material, band radiance, and the sensor model.

Temperatures (kelvin), from the scenario's place, date and time of day:

- **Air**: the ISA temperature at the altitude (JSBSim's atmosphere, the daily mean)
  plus a diurnal swing of ±:data:`DIURNAL_AMPLITUDE_K`, warmest at 15:00 solar time.
- **Sky**: Swinbank's (1963) clear-sky effective temperature ``0.0552·T_air^1.5`` gives the
  zenith emissivity ``ε_z = (T_sky/T_air)^4``; a slant path through a grey, plane-parallel
  atmosphere at elevation *e* has ``ε(e) = 1 − (1 − ε_z)^(1/sin e)`` (Beer–Lambert), so
  the sky is coldest at the zenith and at air temperature on the horizon.
- **Surfaces** (the ground, airframes) from a steady energy balance solved by Newton's
  method: absorbed sunlight (:mod:`imflysim.camera.sun`) = emitted − received long-wave
  (sky and ground) + convection to the air (+ conduction into the soil for the ground).
  The ground's sunlight is reduced by evaporation (vegetated land); an airframe gets a
  quarter of the direct beam on its skin (a sphere's projected over total area) and a
  flat-plate forced-convection coefficient at its airspeed (Incropera: laminar
  ``Nu = 0.664·Re^½·Pr^⅓``; multicopters sit in their rotors' downwash).
- **Motors and engines**: a first-order response (time constant :data:`MOTOR_TIME_CONSTANT_S`)
  to a steady rise ``ΔT·u²`` over the airframe at throttle *u* (losses grow with the
  current), kept per node by :class:`MotorHeat` from frame to frame.

Radiance is Planck's law integrated over the camera's band (W·m⁻²·sr⁻¹). The sensor
model (:func:`sense`): Gaussian optical blur, temporal noise of NETD (σ in radiance at a
300 K scene), the brightness temperature back through the band's Planck table, a 16-bit
radiometric image in centikelvin (0.01 K per count, FLIR's "TLinear" convention) and an
8-bit preview with automatic gain (0.5–99.5 % of the frame) in a white-hot or black-hot palette.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from imflysim.camera.sun import DIFFUSE_FRACTION, SunState
from imflysim.schema.camera import InfraredSpec, Palette

SIGMA_WPM2K4 = 5.670374419e-8
"""Stefan–Boltzmann constant."""
_H = 6.62607015e-34
_C = 2.99792458e8
_KB = 1.380649e-23

ISA_SEA_LEVEL_K = 288.15
ISA_LAPSE_K_PER_M = 0.0065
DIURNAL_AMPLITUDE_K = 5.0
"""Half the clear-sky day–night swing of the air temperature near the ground."""
WARMEST_SOLAR_HOUR = 15.0

GROUND_EMISSIVITY = 0.95
GROUND_ALBEDO = 0.25
"""The albedo the ground's reference temperature is solved for (grass, fields); darker is warmer by day."""
GROUND_EVAPORATIVE_FRACTION = 0.5
"""The part of the absorbed sunlight that evaporation carries away (vegetated land)."""
GROUND_CONVECTION_WPM2K = 10.0
SOIL_CONDUCTANCE_WPM2K = 10.0
"""Conduction into the soil, towards the daily mean air temperature a few decimetres down."""

AIRFRAME_EMISSIVITY = 0.9
AIRFRAME_ABSORPTIVITY = 0.5
ENGINE_EMISSIVITY = 0.85
PROPELLER_EMISSIVITY = 0.9
MOTOR_TIME_CONSTANT_S = 120.0
"""Heating time constant of a small motor or engine."""
MOTOR_RISE_AT_FULL_THROTTLE_K = {"electric": 70.0, "piston": 180.0, "turbine": 300.0, "rocket": 600.0, "none": 0.0}
"""Steady rise over the airframe at full throttle: a brushless outrunner's case, a piston engine's cylinders."""
ROTOR_DOWNWASH_MPS = 5.0
"""Air speed over a hovering multicopter's frame (induced velocity of an F450-class rotor disc)."""
LWIR_EXTINCTION_PER_M = 1.0e-4
"""Clear-air extinction in the long-wave window (a transmittance of 0.90 over a kilometre)."""
REFERENCE_SCENE_K = 300.0
"""NETD is quoted at this scene temperature."""

_AIR_CONDUCTIVITY = 0.026
_AIR_KINEMATIC_VISCOSITY = 1.5e-5
_PRANDTL = 0.71
_NATURAL_CONVECTION_WPM2K = 5.0


def air_temperature_k(alt_amsl_m: float | np.ndarray, solar_hour: float) -> float | np.ndarray:
    """ISA temperature at the altitude plus the diurnal swing."""
    diurnal = DIURNAL_AMPLITUDE_K * math.cos(2.0 * math.pi * (solar_hour - WARMEST_SOLAR_HOUR) / 24.0)
    return ISA_SEA_LEVEL_K - ISA_LAPSE_K_PER_M * np.asarray(alt_amsl_m) + diurnal


def sky_effective_k(air_k: float) -> float:
    """Swinbank's clear-sky effective temperature."""
    return 0.0552 * air_k**1.5


def sky_emissivity(elevation_rad: np.ndarray, zenith_emissivity: float) -> np.ndarray:
    """Emissivity of the clear sky along a ray at ``elevation_rad`` above the horizon."""
    s = np.maximum(np.sin(elevation_rad), 1e-3)
    return 1.0 - (1.0 - zenith_emissivity) ** (1.0 / s)


def convection_wpm2k(speed_mps: np.ndarray, length_m: np.ndarray) -> np.ndarray:
    """Forced convection over a flat plate of ``length_m`` at ``speed_mps`` (laminar), not below natural convection."""
    re = np.maximum(speed_mps, 0.0) * length_m / _AIR_KINEMATIC_VISCOSITY
    forced = 0.664 * np.sqrt(re) * _PRANDTL ** (1.0 / 3.0) * _AIR_CONDUCTIVITY / length_m
    return np.maximum(forced, _NATURAL_CONVECTION_WPM2K)


def surface_temperature_k(
    absorbed_wpm2, emissivity, sky_k, sky_view, ground_k, air_k, h_wpm2k, conductance_wpm2k=0.0, deep_k=None
):
    """Steady temperature of a surface: ``absorbed + ε σ (F_sky T_sky⁴ + F_gnd T_gnd⁴) + h T_air + k T_deep
    = ε σ T⁴ + (h + k) T``, solved by Newton's method (arrays broadcast)."""
    absorbed = np.asarray(absorbed_wpm2, dtype=float)
    deep = air_k if deep_k is None else deep_k
    received = emissivity * SIGMA_WPM2K4 * (sky_view * sky_k**4 + (1.0 - sky_view) * np.asarray(ground_k) ** 4)
    source = absorbed + received + h_wpm2k * air_k + conductance_wpm2k * deep
    t = np.broadcast_to(np.asarray(air_k, dtype=float), np.broadcast(absorbed, h_wpm2k, air_k).shape).copy()
    for _ in range(8):
        f = emissivity * SIGMA_WPM2K4 * t**4 + (h_wpm2k + conductance_wpm2k) * t - source
        t = t - f / (4.0 * emissivity * SIGMA_WPM2K4 * t**3 + h_wpm2k + conductance_wpm2k)
    return t


@dataclass(frozen=True)
class ThermalEnvironment:
    """The temperatures of the scene's surroundings at one instant (one camera's frame)."""

    air_ground_k: float
    """Air at the terrain."""
    sky_zenith_emissivity: float
    sky_effective_k: float
    ground_k: float
    """The ground at :data:`GROUND_ALBEDO`."""
    ground_k_per_albedo: float
    """How the ground's temperature changes with its albedo (negative by day)."""
    direct_normal_wpm2: float
    solar_hour: float


def thermal_environment(sun: SunState, terrain_alt_m: float, wind_speed_mps: float) -> ThermalEnvironment:
    air = float(air_temperature_k(terrain_alt_m, sun.local_solar_hour))
    mean_air = float(air_temperature_k(terrain_alt_m, WARMEST_SOLAR_HOUR - 6.0))  # the daily mean
    sky = sky_effective_k(air)
    h = GROUND_CONVECTION_WPM2K + 3.8 * wind_speed_mps  # McAdams' wind dependence
    shortwave = sun.horizontal_wpm2 * (1.0 - GROUND_EVAPORATIVE_FRACTION)

    def ground(albedo: float) -> float:
        t = air
        for _ in range(3):  # the ground sees only the sky; its own emission is in the balance
            t = float(
                surface_temperature_k(
                    (1.0 - albedo) * shortwave, GROUND_EMISSIVITY, sky, 1.0, t, air, h, SOIL_CONDUCTANCE_WPM2K, mean_air
                )
            )
        return t

    t_ref = ground(GROUND_ALBEDO)
    slope = (ground(GROUND_ALBEDO + 0.1) - t_ref) / 0.1
    return ThermalEnvironment(
        air_ground_k=air,
        sky_zenith_emissivity=(sky / air) ** 4,
        sky_effective_k=sky,
        ground_k=t_ref,
        ground_k_per_albedo=slope,
        direct_normal_wpm2=sun.direct_normal_wpm2,
        solar_hour=sun.local_solar_hour,
    )


def airframe_temperature_k(
    env: ThermalEnvironment, alt_amsl_m: np.ndarray, airspeed_mps: np.ndarray, length_m: np.ndarray
) -> np.ndarray:
    """Skin temperature of airframes at their altitudes and airspeeds (near ambient plus solar load)."""
    air = air_temperature_k(alt_amsl_m, env.solar_hour)
    absorbed = AIRFRAME_ABSORPTIVITY * env.direct_normal_wpm2 * (0.25 + 0.5 * DIFFUSE_FRACTION)
    h = convection_wpm2k(airspeed_mps, length_m)
    return surface_temperature_k(absorbed, AIRFRAME_EMISSIVITY, env.sky_effective_k, 0.5, env.ground_k, air, h)


class MotorHeat:
    """Each node's motor temperature rise over its airframe, advanced from frame to frame.

    Between two updates the throttle is taken as constant at the newer value and the
    first-order lag is solved exactly; the first update (or one after time went back, a
    reset) assumes the motor has run at that throttle since t = 0.
    """

    def __init__(self):
        self.time_s: float | None = None
        self.rise_k: np.ndarray = np.zeros((0, 4))
        self.node_ids: tuple[str, ...] = ()

    def update(
        self, time_s: float, node_ids: tuple[str, ...], throttle: np.ndarray, full_rise_k: np.ndarray
    ) -> np.ndarray:
        """``throttle`` (n, 4) per motor slot in 0..1, ``full_rise_k`` (n,) → the (n, 4) rise now, kelvin."""
        target = full_rise_k[:, None] * np.clip(throttle, 0.0, 1.0) ** 2
        if self.time_s is None or time_s < self.time_s or node_ids != self.node_ids:
            self.rise_k = target * (1.0 - math.exp(-max(time_s, 0.0) / MOTOR_TIME_CONSTANT_S))
        else:
            decay = math.exp(-(time_s - self.time_s) / MOTOR_TIME_CONSTANT_S)
            self.rise_k = target + (self.rise_k - target) * decay
        self.time_s, self.node_ids = time_s, node_ids
        return self.rise_k


# -- radiance -----------------------------------------------------------------------------------------
TABLE_MIN_K, TABLE_MAX_K, TABLE_STEP_K = 100.0, 1000.0, 0.25


@functools.lru_cache(maxsize=8)
def band_table(band_um: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """``(temperature_k, radiance)``: Planck's law integrated over ``band_um`` (W·m⁻²·sr⁻¹), on a fine grid."""
    temps = np.arange(TABLE_MIN_K, TABLE_MAX_K + TABLE_STEP_K / 2, TABLE_STEP_K)
    lam = np.linspace(band_um[0], band_um[1], 401) * 1e-6
    spectral = 2.0 * _H * _C**2 / lam[None, :] ** 5 / np.expm1(_H * _C / (lam[None, :] * _KB * temps[:, None]))
    radiance = np.asarray(np.trapezoid(spectral, lam, axis=1))
    temps.flags.writeable = radiance.flags.writeable = False
    return temps, radiance


def band_radiance(temperature_k, band_um: tuple[float, float]) -> np.ndarray:
    temps, radiance = band_table(band_um)
    return np.interp(temperature_k, temps, radiance)


def brightness_temperature_k(radiance, band_um: tuple[float, float]) -> np.ndarray:
    """The blackbody temperature whose band radiance is ``radiance`` (the inverse of :func:`band_radiance`)."""
    temps, table = band_table(band_um)
    return np.interp(radiance, table, temps)


def radiance_per_kelvin(temperature_k: float, band_um: tuple[float, float]) -> float:
    return float(band_radiance(temperature_k + 0.5, band_um) - band_radiance(temperature_k - 0.5, band_um))


# -- the sensor -----------------------------------------------------------------------------------------
def gaussian_blur(image: np.ndarray, sigma_px: float) -> np.ndarray:
    """Separable Gaussian blur, edges extended."""
    if sigma_px <= 0.05:
        return image
    radius = max(1, int(math.ceil(3.0 * sigma_px)))
    x = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (x / sigma_px) ** 2).astype(image.dtype)
    kernel /= kernel.sum()
    out = image
    for axis in (0, 1):
        padded = np.pad(out, [(radius, radius) if a == axis else (0, 0) for a in (0, 1)], mode="edge")
        acc = np.zeros_like(out)
        n = out.shape[axis]
        for k, w in enumerate(kernel):
            acc += w * (padded[k : k + n] if axis == 0 else padded[:, k : k + n])
        out = acc
    return out


@dataclass(frozen=True, eq=False)
class ThermalImage:
    radiometric_ck: np.ndarray
    """(H, W) uint16 brightness temperature in centikelvin (0.01 K per count)."""
    preview: np.ndarray
    """(H, W) uint8 in the camera's palette, automatic gain."""


def sense(radiance: np.ndarray, spec: InfraredSpec, rng: np.random.Generator) -> ThermalImage:
    """The sensor model: blur, NETD noise, brightness temperature, 16-bit radiometric image and 8-bit preview."""
    band = spec.band_um
    signal = gaussian_blur(np.asarray(radiance, dtype=np.float32), spec.blur_sigma_px)
    if spec.netd_mk > 0:
        sigma = spec.netd_mk * 1e-3 * radiance_per_kelvin(REFERENCE_SCENE_K, band)
        signal = signal + rng.standard_normal(signal.shape, dtype=np.float32) * np.float32(sigma)
    temperature = brightness_temperature_k(signal, band)
    radiometric = np.clip(np.rint(temperature * 100.0), 0, 65535).astype(np.uint16)
    lo, hi = np.percentile(temperature[::2, ::2], (0.5, 99.5))  # every fourth pixel is plenty for the gain
    span = max(hi - lo, 0.5)  # never stretch less than half a kelvin over the grey scale (noise)
    grey = np.clip((temperature - lo) / span * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if spec.palette is Palette.BLACK_HOT:
        grey = 255 - grey
    return ThermalImage(radiometric_ck=radiometric, preview=grey)
