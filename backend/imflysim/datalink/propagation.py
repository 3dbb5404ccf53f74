"""Link budget pieces: path loss, antenna gain, knife-edge diffraction, thermal noise.

All functions are vectorised over numpy arrays (one element per link) and return dB.
- Free space (Friis): ``20·log10(4πd/λ)``.
- Log-distance: free space to ``d0``, then ``10·n·log10(d/d0)`` (Rappaport, *Wireless
  Communications*, 2nd ed., §4.9.1).
- Two-ray ground reflection: the direct ray and the ray reflected off flat ground at the
  mirrored height, summed as fields with reflection coefficient −1 (grazing incidence):
  ``PL = −20·log10(λ/4π · |1/d₁ − e^{−jkΔ}/d₂|)``, Rappaport §4.6. Far out it falls as
  ``d⁴`` (``40·log10 d − 20·log10(h_t h_r)``), close in it oscillates about free space.
- Antenna gain: ``omni`` (constant), ``dipole`` (vertical half-wave dipole,
  ``[cos(π/2·sin ε)/cos ε]²`` at elevation ε, floored at −20 dB: an aircraft's own body
  fills the null), ``sector`` (3GPP TR 36.814 Table A.2.1.1-2:
  ``−min(12(φ/φ₃dB)² + 12(θ/θ₃dB)², A_m)`` off boresight).
- Knife edge (ITU-R P.526-15 eq. 31): ``J(ν) = 6.9 + 20·log10(√((ν−0.1)²+1) + ν − 0.1)``
  for ν > −0.78, else 0; ``ν = h·√(2d/(λ d₁ d₂))`` for an obstacle ``h`` above the ray.
- Thermal noise: ``−174 dBm/Hz + 10·log10(B) + NF`` (kT at 290 K).
"""

from __future__ import annotations

import math

import numpy as np

from imflysim.schema.datalink import AntennaPattern, AntennaSpec, PropagationModel, PropagationSpec

SPEED_OF_LIGHT_MPS = 299_792_458.0
THERMAL_NOISE_DBM_PER_HZ = -174.0
_DIPOLE_FLOOR_DB = -20.0
_MIN_DISTANCE_M = 0.1


def wavelength_m(frequency_hz):
    return SPEED_OF_LIGHT_MPS / np.asarray(frequency_hz, dtype=float)


def free_space_loss_db(distance_m: np.ndarray, frequency_hz) -> np.ndarray:
    """Friis; ``frequency_hz`` one value or one per link (so for every function here)."""
    d = np.maximum(distance_m, _MIN_DISTANCE_M)
    return 20.0 * np.log10(d) + 20.0 * np.log10(4.0 * math.pi / wavelength_m(frequency_hz))


def log_distance_loss_db(
    distance_m: np.ndarray, frequency_hz, exponent: float, reference_distance_m: float
) -> np.ndarray:
    d = np.maximum(distance_m, _MIN_DISTANCE_M)
    d0 = reference_distance_m
    at_d0 = 20.0 * np.log10(4.0 * math.pi * d0 / wavelength_m(frequency_hz))
    beyond = at_d0 + 10.0 * exponent * np.log10(np.maximum(d, d0) / d0)
    if d.size == 0 or d.min() >= d0:
        return beyond
    return np.where(d < d0, free_space_loss_db(d, frequency_hz), beyond)


def two_ray_loss_db(
    horizontal_m: np.ndarray, height_a_m: np.ndarray, height_b_m: np.ndarray, frequency_hz
) -> np.ndarray:
    """Two-ray path loss between antennas ``height_*`` above flat ground, ``horizontal_m`` apart."""
    lam = wavelength_m(frequency_hz)
    ha = np.maximum(height_a_m, 0.0)
    hb = np.maximum(height_b_m, 0.0)
    direct = np.maximum(np.hypot(horizontal_m, ha - hb), _MIN_DISTANCE_M)
    reflected = np.maximum(np.hypot(horizontal_m, ha + hb), _MIN_DISTANCE_M)
    phase = 2.0 * math.pi * (reflected - direct) / lam
    # |1/d1 − e^{−jφ}/d2|² = 1/d1² + 1/d2² − 2cos(φ)/(d1 d2)
    magnitude2 = 1.0 / direct**2 + 1.0 / reflected**2 - 2.0 * np.cos(phase) / (direct * reflected)
    magnitude2 = np.maximum(magnitude2, 1e-6 / direct**2)  # a deep null is 60 dB, not −∞
    return -10.0 * np.log10((lam / (4.0 * math.pi)) ** 2 * magnitude2)


def path_loss_db(
    spec: PropagationSpec,
    frequency_hz,
    distance_m: np.ndarray,
    horizontal_m: np.ndarray,
    height_a_m: np.ndarray,
    height_b_m: np.ndarray,
) -> np.ndarray:
    """Median path loss of links by ``spec``'s model (shadowing is added by the caller)."""
    if spec.model == PropagationModel.FREE_SPACE:
        return free_space_loss_db(distance_m, frequency_hz)
    if spec.model == PropagationModel.LOG_DISTANCE:
        return log_distance_loss_db(distance_m, frequency_hz, spec.exponent, spec.reference_distance_m)
    return two_ray_loss_db(horizontal_m, height_a_m, height_b_m, frequency_hz)


def pattern_db(
    spec: AntennaSpec,
    north_m: np.ndarray,
    east_m: np.ndarray,
    down_m: np.ndarray,
    horizontal_m: np.ndarray,
    distance_m: np.ndarray,
) -> np.ndarray:
    """Gain relative to the peak (dB, ≤ 0) towards the NED directions ``(north, east, down)``,
    whose horizontal and total lengths are given."""
    if spec.pattern == AntennaPattern.OMNI:
        return np.zeros(np.shape(north_m))
    d = np.maximum(distance_m, 1e-9)
    if spec.pattern == AntennaPattern.DIPOLE:
        # [cos(π/2·sin ε) / cos ε]² with sin ε = −down/d, cos ε = horizontal/d; floored at −20 dB
        relative = np.cos((0.5 * math.pi) * (np.asarray(down_m) / d)) / np.maximum(np.asarray(horizontal_m) / d, 1e-9)
        return 20.0 * np.log10(np.maximum(relative, 10.0 ** (_DIPOLE_FLOOR_DB / 20.0)))
    azimuth = np.degrees(np.arctan2(east_m, north_m))
    off_azimuth = (azimuth - spec.azimuth_deg + 180.0) % 360.0 - 180.0
    off_elevation = np.degrees(np.arctan2(-np.asarray(down_m, dtype=float), horizontal_m)) - spec.elevation_deg
    width = spec.beamwidth_deg
    attenuation = 12.0 * (off_azimuth / width) ** 2 + 12.0 * (off_elevation / width) ** 2
    return -np.minimum(attenuation, spec.front_to_back_db)


def antenna_gain_dbi(spec: AntennaSpec, north_m: np.ndarray, east_m: np.ndarray, down_m: np.ndarray) -> np.ndarray:
    """Gain of an antenna towards the NED directions ``(north, east, down)`` (not normalised)."""
    horizontal = np.hypot(north_m, east_m)
    distance = np.hypot(horizontal, down_m)
    return spec.gain_dbi + pattern_db(spec, north_m, east_m, down_m, horizontal, distance)


def knife_edge_loss_db(nu: np.ndarray) -> np.ndarray:
    """Single knife-edge diffraction loss J(ν), ITU-R P.526-15 eq. 31 (0 for ν ≤ −0.78)."""
    nu = np.asarray(nu, dtype=float)
    x = np.maximum(nu, -0.78) - 0.1
    return np.where(nu > -0.78, 6.9 + 20.0 * np.log10(np.sqrt(x * x + 1.0) + x), 0.0)


def fresnel_nu(obstacle_m: np.ndarray, d1_m: np.ndarray, d2_m: np.ndarray, frequency_hz) -> np.ndarray:
    """Fresnel–Kirchhoff parameter of an obstacle ``obstacle_m`` above the ray (negative: below)."""
    d1 = np.maximum(d1_m, _MIN_DISTANCE_M)
    d2 = np.maximum(d2_m, _MIN_DISTANCE_M)
    return obstacle_m * np.sqrt(2.0 * (d1 + d2) / (wavelength_m(frequency_hz) * d1 * d2))


def thermal_noise_dbm(bandwidth_hz: float, noise_figure_db: float) -> float:
    return THERMAL_NOISE_DBM_PER_HZ + 10.0 * math.log10(bandwidth_hz) + noise_figure_db


_LN10_OVER_10 = math.log(10.0) / 10.0


def dbm_to_mw(dbm):
    return np.exp(np.asarray(dbm, dtype=float) * _LN10_OVER_10)


def mw_to_dbm(mw):
    return 10.0 * np.log10(np.maximum(mw, 1e-30))
