"""Ground truth of a group of vehicles at one instant: what every sensor model measures.

One row per vehicle, SI units, the frames of docs/conventions.md. A shard builds a
:class:`GroundTruth` from its JSBSim state rows and hands it to each sensor model's
``step``; the models never see JSBSim. :data:`JSBSIM_PROPERTIES` says which JSBSim
property feeds each field (phase B adds them to ``physics/fdm.py``'s ``_STATE_PROPERTIES``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

JSBSIM_PROPERTIES: dict[str, tuple[str, ...]] = {
    "lat_deg": ("position/lat-geod-deg",),
    "lon_deg": ("position/long-gc-deg",),
    "alt_amsl_m": ("position/h-sl-ft",),
    "alt_agl_m": ("position/h-agl-ft",),
    "vel_ned_mps": ("velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps"),
    "quat_wxyz": ("attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad"),
    # Gyros measure the rate relative to inertial space: JSBSim's p/q/r are relative to the
    # rotating Earth; pi/qi/ri add the Earth's rotation (7.3e-5 rad/s, 15 °/h).
    "rates_body_radps": ("velocities/pi-rad_sec", "velocities/qi-rad_sec", "velocities/ri-rad_sec"),
    # Specific force at the centre of gravity: the total non-gravitational force over mass
    # (lbf / slug = ft/s²). At rest on the ground or in a hover it is (0, 0, −g) in FRD.
    # accelerations/a-pilot-{x,y,z}-ft_sec2 is the same at the pilot's eye point.
    "specific_force_body_mps2": (
        "forces/fbx-total-lbs",
        "forces/fby-total-lbs",
        "forces/fbz-total-lbs",
        "inertia/mass-slugs",
    ),
    "true_airspeed_mps": ("velocities/vt-fps",),
    "static_pressure_pa": ("atmosphere/P-psf",),
    "temperature_k": ("atmosphere/T-R",),
    "air_density_kgpm3": ("atmosphere/rho-slugs_ft3",),
}
"""JSBSim properties behind each :class:`GroundTruth` field (feet, slugs, psf and Rankine
are converted in ``physics/``: 0.3048 m/ft, 47.880259 Pa/psf, 5/9 K/°R, 515.3788 kg/m³ per
slug/ft³; the quaternion comes from the Euler angles through ``frames.euler_to_quat``)."""


@dataclass(frozen=True)
class GroundTruth:
    """The true state of ``n`` vehicles at ``time_s`` (arrays with one row per vehicle)."""

    time_s: float
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    alt_agl_m: np.ndarray
    vel_ned_mps: np.ndarray
    """(n, 3) velocity over ground, north-east-down."""
    quat_wxyz: np.ndarray
    """(n, 4) attitude: rotates body (FRD) vectors into NED."""
    rates_body_radps: np.ndarray
    """(n, 3) inertial angular rate in the body frame."""
    specific_force_body_mps2: np.ndarray
    """(n, 3) non-gravitational acceleration in the body frame (what an accelerometer feels)."""
    true_airspeed_mps: np.ndarray
    static_pressure_pa: np.ndarray
    temperature_k: np.ndarray
    air_density_kgpm3: np.ndarray

    @property
    def count(self) -> int:
        return len(self.lat_deg)

    def check(self) -> None:
        """Raise ValueError naming the first field whose shape does not fit ``count`` rows."""
        n = self.count
        for name, cols in (
            ("lat_deg", 0),
            ("lon_deg", 0),
            ("alt_amsl_m", 0),
            ("alt_agl_m", 0),
            ("vel_ned_mps", 3),
            ("quat_wxyz", 4),
            ("rates_body_radps", 3),
            ("specific_force_body_mps2", 3),
            ("true_airspeed_mps", 0),
            ("static_pressure_pa", 0),
            ("temperature_k", 0),
            ("air_density_kgpm3", 0),
        ):
            want = (n, cols) if cols else (n,)
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"GroundTruth.{name} has shape {got}, expected {want}")
