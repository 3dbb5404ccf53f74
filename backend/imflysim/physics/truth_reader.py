"""Ground truth of one JSBSim vehicle for its sensor models, read every physics frame.

A :class:`TruthReader` binds the property nodes that a node's sensors measure (the
state row of ``fdm.py`` plus the inertial body rates, the total body force and mass,
and the air data) and returns a one-row :class:`~imflysim.sensors.truth.GroundTruth`
in SI units. It serves the nodes whose sensors are read at the physics rate (PX4 in
the loop: one HIL_SENSOR per frame); JSBSim property names and feet stay here.
"""

from __future__ import annotations

import numpy as np

from imflysim import frames
from imflysim.frames import FT_TO_M
from imflysim.physics.fdm import FIELD_INDEX, STATE_SCALE, JSBSimFDM
from imflysim.sensors.truth import GroundTruth

PSF_TO_PA = 47.880259
RANKINE_TO_K = 5.0 / 9.0
SLUG_FT3_TO_KGPM3 = 515.3788

# (JSBSim property, scale to SI) read besides the state row, in this order
_EXTRA_PROPERTIES: tuple[tuple[str, float], ...] = (
    ("velocities/pi-rad_sec", 1.0),
    ("velocities/qi-rad_sec", 1.0),
    ("velocities/ri-rad_sec", 1.0),
    ("forces/fbx-total-lbs", 1.0),
    ("forces/fby-total-lbs", 1.0),
    ("forces/fbz-total-lbs", 1.0),
    ("inertia/mass-slugs", 1.0),
    ("atmosphere/P-psf", PSF_TO_PA),
    ("atmosphere/T-R", RANKINE_TO_K),
    ("atmosphere/rho-slugs_ft3", SLUG_FT3_TO_KGPM3),
)
_F = FIELD_INDEX


class TruthReader:
    """Reads one vehicle's :class:`GroundTruth` from its FDM."""

    def __init__(self, fdm: JSBSimFDM):
        self.fdm = fdm
        pm = fdm.fdm.get_property_manager()
        self._extra_getters = tuple(pm.get_node(prop, True).get_double_value for prop, _ in _EXTRA_PROPERTIES)
        self._extra_scale = np.array([s for _, s in _EXTRA_PROPERTIES])

    def read(self, time_s: float) -> tuple[GroundTruth, float]:
        """The vehicle's truth now (``time_s`` is the node's simulated time) and its indicated airspeed (m/s)."""
        st = np.asarray(self.fdm.read_raw()) * STATE_SCALE
        ex = np.array([g() for g in self._extra_getters]) * self._extra_scale
        mass = ex[6] if ex[6] > 0 else 1.0
        force = ex[3:6] * FT_TO_M / mass  # lbf / slug = ft/s²
        quat = np.array(
            frames.euler_to_quat(st[_F["roll_rad"]], st[_F["pitch_rad"]], st[_F["yaw_rad"]]), dtype=float
        ).reshape(1, 4)
        truth = GroundTruth(
            time_s=time_s,
            lat_deg=st[_F["lat_deg"] : _F["lat_deg"] + 1],
            lon_deg=st[_F["lon_deg"] : _F["lon_deg"] + 1],
            alt_amsl_m=st[_F["alt_amsl_m"] : _F["alt_amsl_m"] + 1],
            alt_agl_m=st[_F["alt_agl_m"] : _F["alt_agl_m"] + 1],
            vel_ned_mps=st[_F["vel_n_mps"] : _F["vel_d_mps"] + 1].reshape(1, 3),
            quat_wxyz=quat,
            rates_body_radps=ex[0:3].reshape(1, 3),
            specific_force_body_mps2=force.reshape(1, 3),
            true_airspeed_mps=st[_F["tas_mps"] : _F["tas_mps"] + 1],
            static_pressure_pa=ex[7:8],
            temperature_k=ex[8:9],
            air_density_kgpm3=ex[9:10],
        )
        return truth, float(st[_F["airspeed_mps"]])
