"""The environment a node flies in: atmosphere, wind, turbulence and terrain.

The atmosphere is JSBSim's standard atmosphere. Wind is a mean wind (speed at a
reference height and the direction it blows *from*, meteorological convention) that
grows with height by a power or log law, plus discrete "1 − cos" gusts along it, plus
JSBSim's turbulence model; terrain is flat at the field elevation. A wind that varies
(a profile, gusts) is set into each node's JSBSim atmosphere once per snapshot for the
node's height above the terrain (:meth:`Environment.wind_ned_at`). Each node's
turbulence generator and gust phase come from its seed, so runs are repeatable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imflysim.frames import M_TO_FT

TURBULENCE_TYPES = {"none": 0, "standard": 1, "culp": 2, "milspec": 3, "tustin": 4}
"""JSBSim's ``atmosphere/turb-type`` values."""

SEVERITY_LEVELS = {"none": 0, "light": 3, "moderate": 4, "severe": 6}
"""MIL-F-8785C probability-of-exceedance index for the milspec/tustin models."""


@dataclass(frozen=True)
class Environment:
    """Plain-data environment of one node (picklable, SI units)."""

    terrain_elevation_m: float = 0.0
    wind_speed_mps: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: str = "none"
    turbulence_severity: str = "light"
    wind_profile: str = "uniform"
    """``uniform``, ``power_law`` or ``log`` (schema ``WindProfile``)."""
    wind_reference_height_m: float = 10.0
    wind_profile_exponent: float = 1.0 / 7.0
    wind_roughness_m: float = 0.03
    gust_amplitude_mps: float = 0.0
    gust_duration_s: float = 3.0
    gust_interval_s: float = 20.0

    @property
    def varies(self) -> bool:
        """Whether the wind depends on height or time (then it is set every snapshot)."""
        return self.wind_speed_mps > 0 and (self.wind_profile != "uniform" or self.gust_amplitude_mps > 0)

    def wind_ned_mps(self) -> tuple[float, float, float]:
        """Mean wind at the reference height as the NED velocity of the air mass (where it blows *towards*)."""
        to = math.radians(self.wind_from_deg + 180.0)
        return (self.wind_speed_mps * math.cos(to), self.wind_speed_mps * math.sin(to), 0.0)

    def profile_factor(self, agl_m):
        """Mean wind speed at ``agl_m`` over the speed at the reference height (vectorised)."""
        h = np.maximum(np.asarray(agl_m, dtype=float), 0.0)
        if self.wind_profile == "power_law":
            return (np.maximum(h, 0.5) / self.wind_reference_height_m) ** self.wind_profile_exponent
        if self.wind_profile == "log":
            z0 = self.wind_roughness_m
            return np.log(np.maximum(h, z0) / z0) / math.log(self.wind_reference_height_m / z0)
        return np.ones_like(h)

    def gust_mps(self, time_s: float, phase_s):
        """The "1 − cos" gust speed along the mean wind at ``time_s`` for nodes at ``phase_s`` (vectorised)."""
        if self.gust_amplitude_mps <= 0:
            return np.zeros_like(np.asarray(phase_s, dtype=float))
        into = (time_s + np.asarray(phase_s, dtype=float)) % self.gust_interval_s
        shape = 0.5 * (1.0 - np.cos(2.0 * math.pi * into / self.gust_duration_s))
        return np.where(into < self.gust_duration_s, self.gust_amplitude_mps * shape, 0.0)

    def wind_ned_at(self, agl_m, time_s: float, phase_s) -> np.ndarray:
        """(n, 3) NED wind at heights ``agl_m`` and ``time_s``: the profile's mean wind plus the gusts."""
        speed = self.wind_speed_mps * self.profile_factor(agl_m) + self.gust_mps(time_s, phase_s)
        to = math.radians(self.wind_from_deg + 180.0)
        return np.stack([speed * math.cos(to), speed * math.sin(to), np.zeros_like(speed)], axis=-1)

    def gust_phase_s(self, seed: int) -> float:
        """Where in the gust interval a node's gusts start (from its seed: independent of its group)."""
        return (int(seed) % 100_003) / 100_003 * self.gust_interval_s

    def apply(self, fdm, seed: int) -> None:
        """Write this environment into a loaded JSBSim ``FGFDMExec`` before ``run_ic``."""
        fdm["simulation/randomseed"] = int(seed) % 2_147_483_647
        fdm["ic/terrain-elevation-ft"] = self.terrain_elevation_m * M_TO_FT
        # The mean wind is entered after trimming (JSBSimFDM.initialize), since run_ic
        # and JSBSim's trim reset the atmosphere's wind to the initial condition's.
        self.apply_turbulence(fdm)

    def apply_turbulence(self, fdm) -> None:
        """Write the turbulence model and its severity into a JSBSim ``FGFDMExec``."""
        kind = TURBULENCE_TYPES[self.turbulence]
        fdm["atmosphere/turb-type"] = kind
        if kind in (TURBULENCE_TYPES["milspec"], TURBULENCE_TYPES["tustin"]):
            # the reference wind at 20 ft AGL is the scenario's mean wind
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = self.wind_speed_mps * M_TO_FT
            fdm["atmosphere/turbulence/milspec/severity"] = SEVERITY_LEVELS[self.turbulence_severity]
        elif kind != 0:
            fdm["atmosphere/turb-gain"] = {"none": 0.0, "light": 0.3, "moderate": 0.6, "severe": 1.0}[
                self.turbulence_severity
            ]
            fdm["atmosphere/turb-rate"] = 1.0
